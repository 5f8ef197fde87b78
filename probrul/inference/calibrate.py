"""Calibration of a bearing's damage state against its measured vibration (Section III-B).

    record --(every cadence_s)--> snapshots --summaries--> observations y_t
    DamageStateModel (eq. 14) --particles--> width, depth, stage
        --5-DOF batch (eqs. 6-13), T ensemble members each (eq. 16), + noise v (eq. 15)-->
        simulated summaries --Gaussian, var = sd^2 + gamma^2--> weights --> SIR (Algorithm 1)

The likelihood is the ``vibration_<t>`` observation site (``pyro.factor``) of the damage model
(``ObservedDamageModel``): the filter reads it from a Pyro trace of that site.

Each update simulates n_particles x T snapshots in one numba batch. The measurement noise v of
eq. 15 is white, with the RMS of each channel over the first ``baseline_snapshots`` selected
snapshots (the healthy start); the summaries' own noise ``sd`` is their spread over the same
snapshots, floored at ``summary_sd_floor``. Both are read from the data, never tuned by hand.

``likelihood="correlation"`` swaps in Algorithm 1's weight (correlation of raw signals) for
comparison; it needs no noise model but barely tells damage states apart (see
``probrul.models.likelihood``).

``model`` picks a model variant of ``probrul.models.extensions`` ("base" is the paper's); an
extension's static sites (slip ratio, resonance, change point) become particle states,
regularized like the rates; ``site_walk`` lets them walk (``ExtendedDamageModel``).
``model_variance="pooled"`` and ``summary_sd_method="robust"`` are the noise model that model criticism uses with many summaries (``probrul.models.likelihood``;
"robust" floors each summary in its own unit, ``summary_floors``);
``warmup_temper`` < 1 tempers the likelihood over the noise baseline (power ``warmup_temper`` at
the first snapshot, rising to 1 at the last baseline one): the first snapshots then narrow the
cloud gradually instead of collapsing it onto a few ancestors before the data carry the static
parameters of an extension; snapshots after the baseline, which criticism scores, are untouched.
``response = "linear"`` (a learned rig only): every particle's defect response is that of the
rig's reference spall (``probrul.inference.rig``: ``REFERENCE_SPALL_UM`` deep, as wide as the
record's defect waveform asks, the excitation its defect path was identified against), less its
defect-free twin, times the particle's defect area
``width x depth`` over the reference's. The defect stays a crack and grows at the crack rates
(``DamageStateModel(stage_switch=False)``): the stage would change nothing but the rates, by
spall rates the data never saw before the switch. It trades the 5-DOF's size dependence of the waveform for a monotone amplitude (see
``probrul.inference.criticism``), and simulates the reference once per ensemble member instead of
once per particle; a variant that changes the kinematics (``slip``) plays it at each particle's
cage speed (``probrul.models.extensions.time_scaled``), through a defect path identified against
the excitation at the slip the record's own lines show (``probrul.inference.line_spectrum.located_slip``;
at the kinematic speed, the path would carry the model's comb, not the record's bands).
``held_sites``: extension sites neither jittered by that kernel nor walked: a prior placed
outside the filter holds them (``probrul.inference.criticism``'s located slip).
``size_log_sd_floor``: the floor of the Liu-West kernel's spread for the defect's width and
depth (``min_log_sd`` keeps the other sites'). Under eq. 14 the size itself carries almost no
process noise (m scales the step, not the size: 0.3 % a step at 3 %/step growth), so a cloud
that narrowed while the defect was invisible cannot widen again when the data rise faster than
its rates allow, and the filter loses the track for good: on independent clear cases at 100
particles, one or two filters of three ended thousands of nats low, failing 12-17 checks the
others passed. A floored spread of the size is the artificial process noise of a regularized
particle filter (Musso, Oudjane & Le Gland 2001), given only where the filter needs it.
``noise_g`` gives the measurement noise when it is known (a simulated record's, a sensor's
datasheet) instead of reading it from a baseline that may already carry defect signal.
``record_set`` keeps every particle's and member's summaries of that set at every snapshot, as
the filter saw them before weighting (the one-step-ahead predictive that
``probrul.inference.criticism`` checks), in ``Calibration.extra["recorded"]``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from probrul.bearings import damage_caps_um
from probrul.config.calibration import CalibrationConfig
from probrul.data.record import BearingRecord
from probrul.errors import ConfigError, DataError
from probrul.inference.line_spectrum import located_slip
from probrul.inference.rig import PATH_LEAD_SAMPLES, REFERENCE_SPALL_UM, learn_rig, path_for_race
from probrul.inference.smc import FilterResult, StepSummary, run_filter
from probrul.models.damage import SPALL, DamageStateModel, ObservedDamageModel
from probrul.models.dynamics import simulate_batch
from probrul.models.extensions import ExtendedDamageModel, get_variant
from probrul.models.likelihood import (
    SummaryNoise,
    correlation_log_weight,
    ensemble_overrides,
    gaussian_log_likelihood,
    student_t_log_likelihood,
    robust_summary_sd,
    snapshot_summaries,
    summary_floors,
    summary_names,
)

REGULARIZED_SITES = ("width_um", "depth_um", "width_rate", "depth_rate")
SIZE_SITES = ("width_um", "depth_um")


@dataclass(frozen=True)
class Calibration:
    """A finished calibration: the filter history plus what it was compared with.

    ``observed`` (T, S) are the measured summaries at ``snapshot_index`` (T,) of the record;
    ``result.predicted`` (T, N, S) the ensemble-mean simulated summaries of each particle.
    """

    result: FilterResult
    observed: np.ndarray
    summary_names: tuple[str, ...]
    snapshot_index: np.ndarray
    noise_g: tuple[float, float]
    summary_sd: np.ndarray
    config: CalibrationConfig
    bearing: str
    seconds_per_update: float
    extra: dict = field(default_factory=dict)


def select_snapshots(record: BearingRecord, cadence_s: float, max_snapshots: int | None = None) -> np.ndarray:
    """Indices of the snapshots one ``cadence_s`` apart (the first, then the next at or after
    each multiple of the cadence); PRONOSTIA at 60 s keeps every sixth snapshot."""
    t = np.asarray(record.t_s, dtype=float)
    targets = np.arange(t[0], t[-1] + 1e-9, cadence_s)
    idx = np.unique(np.searchsorted(t, targets - 1e-6))
    idx = idx[idx < len(t)]
    if max_snapshots is not None:
        idx = idx[:max_snapshots]
    return idx


def calibration_likelihood(record: BearingRecord, idata, config: CalibrationConfig) -> "SimulatorLikelihood":
    """The likelihood a calibration weighed with, rebuilt from its netCDF ``idata`` (its noise and
    summary sd) and the ``record`` and ``config`` it ran on: on a learned rig, the rig learned
    again from the same healthy snapshots (the same, deterministically). Its ``simulate`` then
    simulates what the calibration did: its path, response and measured background."""
    attrs = idata.posterior.attrs
    noise_g = (float(attrs["noise_g_h"]), float(attrs["noise_g_v"]))
    summary_sd = np.asarray(idata.constant_data["summary_sd"].values)
    rig = None
    if config.rig == "learned":
        idx = select_snapshots(record, config.cadence_s, config.max_snapshots)
        rig = learn_rig(record, float(record.t_s[idx[config.baseline_snapshots - 1]]))
    return SimulatorLikelihood(record, config, noise_g, summary_sd, rig=rig)


class SimulatorLikelihood:
    """``log_likelihood(state, y_t, t)``: eqs. 15-16 through the simulator, the value of the
    ``vibration_<t>`` observation site of ``ObservedDamageModel`` that ``run_filter`` weighs with.

    Returns the (N,) log-likelihood and the (N, S) ensemble-mean summaries it predicted.
    ``recorded`` collects, per call, the (N, T, C) summaries of ``config.record_set``.
    """

    def __init__(self, record: BearingRecord, config: CalibrationConfig, noise_g, summary_sd, raw_v=None, rig=None):
        self.record = record
        self.config = config
        variant = get_variant(config.model)
        race = variant.race(config.location)
        if rig is not None:
            # A slipping variant's path is identified against the comb the record shows
            # (``path_for_race``); its particles' slips then spread about that one.
            slip = (located_slip(record) or 0.0) if variant.kinematic and rig.path.defect_excess is not None else 0.0
            if race != "outer" or slip != rig.path.defect_slip_ratio:
                rig = replace(rig, path=path_for_race(record, rig.path, race, slip_ratio=slip))
        self.variant = variant if rig is None else variant.on_rig(rig.path)
        self.recorded: list[np.ndarray] = []
        self.noise_g = noise_g
        self.noise = SummaryNoise(sd=np.asarray(summary_sd))
        self.members = ensemble_overrides(
            record.geometry, config.ensemble, spread=config.ensemble_spread, seed=config.seed
        )
        self.raw_v = raw_v
        self.n_samples = record.h.shape[1]
        # A learned path runs from rest, and a 5-DOF response that starts mid-swing is a step to
        # it: a path that lifts 8 kHz by four decades rings at that step (13 times the band's
        # energy, on an independent case). The run is longer by PATH_LEAD_SAMPLES, which the
        # path's output then drops.
        self.n_run = self.n_samples + (PATH_LEAD_SAMPLES if rig is not None else 0)
        self.seconds = []
        self.rig = rig
        self._response = None
        if rig is not None:
            # The defect-free twin of each ensemble member: the 5-DOF's own healthy vibration,
            # which the measured background already holds, is subtracted from every run.
            self.reference = simulate_batch(
                record.geometry, rpm=record.rpm, load_n=record.load_n, location="none",
                n_samples=self.n_run, fs_hz=record.fs_hz, sensor="pedestal",
                mech_overrides=self.members,
            )

    def simulate(self, state, t: int) -> np.ndarray:
        """(N, T, 2, n_samples) noisy simulated snapshots of every particle and ensemble member."""
        cfg = self.config
        width = state["width_um"].detach().numpy().astype(float) * 1e-6
        depth = state["depth_um"].detach().numpy().astype(float) * 1e-6
        spall = state["stage"].detach().numpy() == SPALL
        n, T = width.shape[0], cfg.ensemble
        # Extension sites, one row per simulated (particle, member).
        rows = {site: np.repeat(state[site].detach().numpy().astype(float), T)
                for site in (*self.variant.sites, *self.variant.state_sites)}
        learned = {} if self.rig is None else {"sensor": "pedestal", "reference": self.reference}
        if cfg.response == "linear":
            ref_w, ref_d = self.reference_spall_um
            learned["gain"] = np.repeat(width * depth / (ref_w * ref_d * 1e-12), T)
            width, depth = np.full(n, ref_w * 1e-6), np.full(n, ref_d * 1e-6)
            spall = np.ones(n, dtype=bool)
            learned["response"] = self._reference_response()
        x = self.variant.simulate(
            self.record.geometry,
            rows,
            location=self.config.location,
            rng=np.random.default_rng([cfg.seed, t, 1]),
            fs_hz=self.record.fs_hz,
            rpm=self.record.rpm,
            load_n=self.record.load_n,
            stage=np.repeat(spall, T),
            width_m=np.repeat(width, T),
            depth_m=np.repeat(depth, T),
            n_samples=self.n_run,
            mech_overrides={k: np.tile(v, n) for k, v in self.members.items()},
            **learned,
        )
        # Measurement noise, from a stream fixed by (seed, snapshot) so a resumed run draws the
        # same numbers: white (eq. 15) on the paper's rig, measured healthy snapshots on a learned one.
        rng = np.random.default_rng([cfg.seed, t])
        if self.rig is None:
            x = x.reshape(n, T, 2, self.n_samples)
            noise = rng.standard_normal(x.shape)
            noise *= np.asarray(self.noise_g)[None, None, :, None]
            x += noise
            return x
        x = x[..., self.n_run - self.n_samples:].reshape(n, T, 2, self.n_samples)
        return self.rig.background((n, T), rng, onto=x)

    @property
    def reference_spall_um(self) -> tuple[float, float]:
        """(width, depth) um of the linear response's reference spall: the width the learned rig
        matched to the record's defect waveform, else ``REFERENCE_SPALL_UM``'s."""
        width = getattr(self.rig.path, "defect_width_um", None) if self.rig is not None else None
        return (REFERENCE_SPALL_UM[0] if width is None else width, REFERENCE_SPALL_UM[1])

    def _reference_response(self) -> np.ndarray:
        """(T, 2, n_samples) the reference spall's response less the defect-free twin, per
        member: the same for every particle and snapshot (a slipping variant plays it faster or
        slower), so it is simulated once."""
        if self._response is None:
            ref_w, ref_d = (u * 1e-6 for u in self.reference_spall_um)
            T = self.config.ensemble
            x = simulate_batch(
                self.record.geometry, rpm=self.record.rpm, load_n=self.record.load_n,
                location=self.variant.race(self.config.location), n_samples=self.n_run,
                fs_hz=self.record.fs_hz, sensor="pedestal", stage="spall",
                width_m=np.full(T, ref_w), depth_m=np.full(T, ref_d), mech_overrides=self.members,
            )
            self._response = x - self.reference
        return self._response

    def __call__(self, state, observed, t):
        start = time.perf_counter()
        x = self.simulate(state, t)
        rec = self.record
        kw = dict(fs_hz=rec.fs_hz, rpm=rec.rpm, geometry=rec.geometry)
        names = summary_names(self.config.summary_set)
        record_set = self.config.record_set
        if record_set is not None:
            recorded = snapshot_summaries(x[:, :, 0], x[:, :, 1], summary_set=record_set, **kw)
            self.recorded.append(recorded)
            have = summary_names(record_set)
        if record_set is not None and set(names) <= set(have):
            sims = recorded[..., [have.index(n) for n in names]]
        else:
            sims = snapshot_summaries(x[:, :, 0], x[:, :, 1], summary_set=self.config.summary_set, **kw)
        if self.config.likelihood == "correlation":
            ll = correlation_log_weight(x[:, :, 1], self.raw_v[t])
        else:
            pooled = self.config.model_variance == "pooled"
            if self.config.likelihood_dof is None:
                ll = gaussian_log_likelihood(sims, observed, self.noise, pooled=pooled)
            else:
                ll = student_t_log_likelihood(sims, observed, self.noise, dof=self.config.likelihood_dof, pooled=pooled)
        ll = ll * warmup_power(self.config, t)
        self.seconds.append(time.perf_counter() - start)
        return torch.as_tensor(ll, dtype=torch.float64), torch.as_tensor(sims.mean(axis=1))


def damage_model_kwargs(config: CalibrationConfig, geometry) -> dict:
    """The keyword arguments of :class:`DamageStateModel` a calibration with ``config`` of a
    bearing of ``geometry`` runs with (its noise, rate walk, jumps and damage caps)."""
    # A defect on a ball fails at a smaller width than one on a race.
    max_width_um, max_depth_um = damage_caps_um(geometry, get_variant(config.model).race(config.location))
    return dict(
        noise_scale=config.noise_scale,
        rate_walk=config.rate_walk,
        jump_rate=config.jump_rate,
        max_width_um=max_width_um,
        max_depth_um=max_depth_um,
        ball_diameter_um=geometry.ball_diameter * 1e6,
        stage_switch=config.response != "linear",
    )


def warmup_power(config: CalibrationConfig, t: int) -> float:
    """Power on the likelihood of snapshot t: ``warmup_temper`` at t = 0 rising geometrically
    to 1 at the last baseline snapshot, 1 after it (and always, for the default 1)."""
    b = config.baseline_snapshots
    if config.warmup_temper >= 1 or t >= b - 1:
        return 1.0
    return float(config.warmup_temper ** ((b - 1 - t) / (b - 1)))


def calibrate(
    record: BearingRecord,
    config: CalibrationConfig = CalibrationConfig(),
    *,
    priors: dict | None = None,
    checkpoint_path: str | Path | None = None,
    progress: bool = True,
) -> Calibration:
    """Track ``record``'s damage state with the SIR filter; see the module docstring.

    Args:
        record: a measured (or ``probrul simulate --life``) bearing.
        config: cadence, particles, ensemble, seed, summaries, likelihood.
        priors: overrides of the damage model's priors (Python or TOML form).
        checkpoint_path: checkpoint after every update; an existing one resumes the run.
        progress: show a progress bar.

    Raises:
        ConfigError: ``record_set`` with a checkpoint (a resumed run would miss snapshots).
        DataError: too few snapshots for the noise baseline.
        CalibrationError: every weight collapsed (the message names the snapshot).
    """
    if config.record_set is not None and checkpoint_path is not None:
        raise ConfigError("record_set keeps every snapshot in memory; run it without a checkpoint_path")
    idx = select_snapshots(record, config.cadence_s, config.max_snapshots)
    if len(idx) < config.baseline_snapshots + 1:
        raise DataError(
            f"{record.bearing}: {len(idx)} snapshots at a {config.cadence_s:g} s cadence; the "
            f"noise baseline needs more than {config.baseline_snapshots} (lower --cadence-s)"
        )
    h = record.h[idx].astype(float)
    v = record.v[idx].astype(float)
    names = summary_names(config.summary_set)
    observed = snapshot_summaries(h, v, fs_hz=record.fs_hz, rpm=record.rpm, geometry=record.geometry, summary_set=config.summary_set)
    base = slice(0, config.baseline_snapshots)
    if config.noise_g is None:
        noise_g = (float(np.sqrt(np.mean(h[base] ** 2))), float(np.sqrt(np.mean(v[base] ** 2))))
    else:
        noise_g = tuple(float(g) for g in config.noise_g)
    if config.summary_sd_method == "robust":
        summary_sd = robust_summary_sd(observed[base], summary_floors(names, config.summary_sd_floor))
    else:
        summary_sd = np.maximum(observed[base].std(axis=0, ddof=1), config.summary_sd_floor)

    times_min = record.t_s[idx] / 60.0
    damage_kwargs = damage_model_kwargs(config, record.geometry)
    # The rig is learned from the raw snapshots of the noise baseline, every one of them, not
    # only those at the cadence: the PSD of a mode wants many averages.
    rig = learn_rig(record, float(record.t_s[idx[config.baseline_snapshots - 1]])) if config.rig == "learned" else None
    variant = get_variant(config.model) if rig is None else get_variant(config.model).on_rig(rig.path)
    if not variant.effects:
        states = DamageStateModel(priors, **damage_kwargs)
    else:
        # A change of the growth rate during the noise baseline could not be told from the
        # initial rate: the change-time prior spans the snapshots after it.
        horizon = (float(times_min[config.baseline_snapshots]), float(times_min[-1]))
        states = ExtendedDamageModel(
            variant, times_min, priors, site_walk=config.site_walk, held=config.held_sites, filtering=True,
            horizon_min=horizon, **damage_kwargs,
        )
    likelihood = SimulatorLikelihood(record, config, noise_g, summary_sd, raw_v=v, rig=rig)
    # The filter weighs with the model's Pyro observation site, which calls the likelihood.
    model = ObservedDamageModel(states, likelihood)
    bar = _progress_bar(len(idx), record.bearing) if progress else None
    regularized = REGULARIZED_SITES + tuple(s for s in variant.regularized if s not in config.held_sites)

    def on_step(step: StepSummary) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix(t_min=f"{step.time_min:.0f}", ess=f"{step.ess:.0f}")

    try:
        result = run_filter(
            model,
            list(observed),
            times_min,
            num_particles=config.particles,
            seed=config.seed,
            ess_threshold=config.ess_threshold,
            checkpoint_path=checkpoint_path,
            callback=on_step,
            regularize=regularized,
            shrinkage=config.shrinkage,
            min_log_sd=_log_sd_floors(regularized, config),
        )
    finally:
        if bar is not None:
            bar.close()
    per_update = float(np.median(likelihood.seconds)) if likelihood.seconds else float("nan")
    return Calibration(
        result=result,
        observed=observed,
        summary_names=names,
        snapshot_index=idx,
        noise_g=noise_g,
        summary_sd=summary_sd,
        config=config,
        bearing=record.bearing,
        seconds_per_update=per_update,
        extra={
            "model_dims": model.dims,
            "model_coords": model.coords,
            "state_bounds": states.state_bounds,
            "diagnosed_sites": regularized,
            "model": config.model,
            "rig": likelihood.rig,  # with the path the model's race and slip were simulated through
            **(
                {"recorded": np.stack(likelihood.recorded), "record_names": summary_names(config.record_set)}
                if config.record_set is not None
                else {}
            ),
        },
    )


def calibration_inference_data(cal: Calibration):
    """ArviZ InferenceData of a calibration, with the run's settings in its attributes.

    Layout of ``probrul.inference.posterior.to_inference_data``, with the particle diagnostics
    over the filter's jittered sites and the model's caps, plus ``constant_data``:
    ``snapshot_index`` (time_min,), the selected snapshots of the record, and ``summary_sd``
    (summary,), the summaries' noise sd. They are not in ``observed_data``, which holds the
    measured summaries alone, so that ``az.plot_ppc`` pairs it with the posterior predictive.
    """
    import xarray as xr

    from probrul.inference.posterior import SEMANTICS, to_inference_data

    idata = to_inference_data(
        cal.result,
        observed=cal.observed,
        summary_names=cal.summary_names,
        dims=cal.extra["model_dims"],
        coords=cal.extra["model_coords"],
        seed=cal.config.seed,
        bounds=cal.extra.get("state_bounds"),
        diagnosed_sites=cal.extra.get("diagnosed_sites"),
    )
    attrs = {f"config_{k}": ("none" if v is None else v) for k, v in asdict(cal.config).items()}
    attrs.update(
        bearing=cal.bearing,
        noise_g_h=cal.noise_g[0],
        noise_g_v=cal.noise_g[1],
        seconds_per_update=cal.seconds_per_update,
        log_evidence=cal.result.log_evidence,
    )
    constant = xr.Dataset(
        {"snapshot_index": ("time_min", np.asarray(cal.snapshot_index)),
         "summary_sd": ("summary", np.asarray(cal.summary_sd, dtype=np.float64))},
        coords={"time_min": cal.result.times_min, "summary": list(cal.summary_names)},
    )
    constant.attrs["semantics"] = SEMANTICS["constant_data"]
    for name in constant.data_vars:
        constant[name].attrs["semantics"] = SEMANTICS["constant_data"]
    idata.add_groups(constant_data=constant)
    if cal.extra.get("rig") is not None:
        idata.add_groups(rig=cal.extra["rig"].path.to_dataset(), warn_on_custom_groups=False)
    for group in idata.groups():
        getattr(idata, group).attrs.update(attrs)
    return idata


def _log_sd_floors(regularized: tuple[str, ...], config: CalibrationConfig) -> dict[str, float]:
    """The Liu-West spread floor of each regularized site: ``size_log_sd_floor`` for the defect
    size if set, ``min_log_sd`` elsewhere."""
    size = config.min_log_sd if config.size_log_sd_floor is None else config.size_log_sd_floor
    return {site: size if site in SIZE_SITES else config.min_log_sd for site in regularized}


def _progress_bar(total: int, label: str):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=f"calibrate {label}", unit="snapshot", leave=False)
