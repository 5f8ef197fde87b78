"""Model criticism: prequential predictive checks of a calibration and a search over extensions.

    record --calibrate(base)--> one-step-ahead predictive of every summary at every snapshot
        --checks (discrepancy statistics, p-values, Benjamini-Hochberg)--> misfits
    record --calibrate(kept steps + each extension of probrul.models.extensions)--> checks again
        + log predictive density per snapshot --> forward selection: keep the extension that
          gains most out of sample and removes misfits; cause = the first kept, "none" or "unexplained"

Predictive. The filter scores snapshot t with particles propagated from t-1 and weighted by
w_{t-1}: the one-step-ahead (prequential, Dawid 1984) predictive p(y_t | y_<t). For every
summary of ``criticism_checks`` it is the mixture over particles of the Gaussians of eqs. 15-16
(Student-t if the calibration has ``likelihood_dof``; :func:`criticism_calibration` keeps them
Gaussian),
means from each particle's T ensemble members, variance ``sd^2 + gamma^2`` with the pooled
gamma^2 and the robust baseline sd (``probrul.models.likelihood``), i.e. the predictive the
likelihood itself uses, observation noise included. Replicated data sets draw y_t from it
independently at each t, conditional on the observed past; under the model, the observed
standardised residuals are then exchangeable with the replicated ones, so p-values are
calibrated rather than conservative as a posterior predictive check that reuses y_t would be.

Checks (each an observed statistic, its 5-95 % band over ``replicates`` replicated data sets,
and the two-sided tail probability ``min(1, 2 min(P(T_rep >= T_obs), P(T_rep <= T_obs)))``
with the (1 + count) / (1 + R) correction), over the snapshots after the noise baseline:

- ``mean:<summary>`` for every summary of ``criticism_checks``: envelope peak orders near
  BPFO/BPFI/BSF (FTF: see ``probrul.models.likelihood``), BPFI/BPFO line ratio, shaft-rate
  sidebands, band energies over 0-12.8 kHz, the 1x and 2x shaft lines over the half orders,
  RMS and kurtosis of both channels;
- ``acf1:<summary>``: lag-1 autocovariance ``mean_t z_t z_{t-1}`` of the standardised one-step
  residuals z of the RMS and kurtosis trajectories (a growth the model cannot follow leaves runs
  of one sign). Not the autocorrelation: with the sd floor the predictive is wider than the
  noise, and residuals far inside it but slowly varying (the filter's own tracking error) would
  show a large autocorrelation while carrying no misfit;
- ``resid:dispersion`` and ``resid:tail``: mean square of all standardised residuals of the
  likelihood summaries and the share beyond 3 (the residual distribution); one-sided, upper
  tail, for the same reason: residuals smaller than predicted are caution, not misfit.
- ``line:bpfo_order``, ``line:bpfi_over_bpfo``, ``line:ball_over_bpfo``: the record-level fault
  lines of ``probrul.inference.fault_lines``, the comb fundamental of the outer-race family over
  the kinematic BPFO and how far the inner-race and ball families stand out of the outer race's
  in the late life's squared envelope spectrum (one-sided, upper: a family standing out less
  than predicted is the model's own outer race). One snapshot's 10 Hz bins cannot place a line
  to the 1 % a slip moves it, nor lift a weak inner-race or ball line out of one peak's noise;
  the late life averaged through a comb can. Replicated records are simulated through the
  calibration's own likelihood (``line_replicates``, 100) and read as Gaussian, with a
  persistent model-form bias in quadrature: ``line_order_bias_sd`` (0.1 %: the fault orders rest
  on nominal geometry, and a 0.6 % error in the ball-to-pitch diameter ratio moves the BPFO
  order of the shared bearings by 0.1 %) and ``line_bias_sd`` (0.2 in log, as the band energies).

Noise of the checks. The filter's likelihood floors each summary's sd at 0.2 (log units), wide
for the filter's sake: a sharper likelihood collapses 50 particles onto a few ancestors. The
checks need no such care, so their predictive floors the robust baseline sd at ``check_floor``
(0.05) instead, over the simulator's own noise spread gamma^2: with the filter's floor the
predictive would be four times wider than the RMS noise, and a base model lagging behind a
growth change by 10 % would pass every check. Replicated data sets also carry one persistent
bias per summary, N(0, ``bias_sd``^2) (5 %): a calibrated simulator keeps a model-form error
that does not average out over snapshots, and without it a mean check would flag a 2 % bias
in a band energy after 25 snapshots. The band energies take ``band_bias_sd`` (0.2) instead:
a real background is not stationary, and over the first hour of the healthy part of the shared
PRONOSTIA bearings the mean log band energy drifts by a median 0.20 from that of its first ten
snapshots (RMS 0.06, kurtosis 0.03, envelope ratios 0.07: near the 5 % they keep); a learned rig draws its background from those
first snapshots (``tests/independent/background_drift.py``, ``reports/background-drift.md``).
The shaft lines ``shaft_*`` take ``shaft_bias_sd`` (0.5): a real rig's 1x and 2x lines wander
over minutes; beyond the noise of its snapshots the median drift of a shared bearing's healthy
background over ten minutes is 0.38 (the band energies' 0.15), and a learned rig's shifted
background reads a further 0.05-0.15 off its pool (``probrul.models.rig.steady_part``).

Multiple testing: Benjamini-Hochberg at ``alpha`` (false discovery rate) over the checks of
one model. A check that fails after it is a misfit.

Out-of-sample fit. The filter's log-evidence increments are log p(y_t | y_<t), the held-out
log predictive density of snapshot t given the past: their sum over the scored snapshots is
the prequential ELPD, and every candidate scores the same summaries with the same noise. The
gain of an extension is ``delta = sum_t (inc_ext,t - inc_base,t)`` with standard error
``sqrt(n) sd_t(inc_ext,t - inc_base,t)`` (as ArviZ ``compare`` does for pointwise ELPD). An
extension whose sites the data located (a first pass, or the record's own lines for a slip:
``fit_model``) is charged one nat per such site for the data-informed prior of its scored pass
(the AIC charge; true gains are hundreds).

The rig. The base model is judged on its learned rig (``rig = "learned"``, the default of
:func:`criticism_calibration`): the structural modes, noise floor and shaft lines of the
record's own healthy start (``probrul.models.rig``), the defect response carried through that
path over measured healthy snapshots. That response is linear (``response = "linear"``): the
rig's reference spall, whose excitation the defect path was identified against, scaled by the
particle's defect area relative to it. The 5-DOF response to a defect is not monotone in its
size (a crack's dip is capped by its width; a wide spall rings less than a narrow deep one), so
under eq. 14 a growing defect first gets louder and then quieter; particles that grow fast die
while the defect is still invisible and no particle follows the later rise (on an independent
null of 60 snapshots the 5-DOF base ended at the healthy RMS where the data had risen 3.4-fold,
ESS 1). Scaled, a larger defect is always a louder one, the rates may walk (``rate_walk``
0.05), the defect keeps one growth law (no crack-to-spall rate jump, whose spall rates the data
never saw before it), the size's spread in the filter's kernel is floored (``size_log_sd_floor``
0.2: a cloud that narrowed while the defect was invisible must catch its rise, or the checks judge
a filter that lost the track rather than the model), and the base tracks the growth; the 5-DOF runs once per ensemble member instead of once
per particle (a variant that changes the kinematics, ``slip``, plays that run at each particle's
cage speed). On the paper's rig every check a real rig's spectrum
touches fails before any defect is weighed; ``rig = "paper"`` keeps it, for data the paper's rig
made (probrul's own simulations).

Decision: forward selection (``probrul.pipeline.diagnose.diagnose``). Round k fits every
remaining extension on top of the steps kept so far (combined variants, ``"slip+growth_change"``)
and keeps the best that :func:`qualifies`: at least one misfit of the model it extends removed, no
passing check broken, and an ELPD gain over that model of more than ``gain_se`` (2) standard
errors, or, for a step that removes every misfit, no ELPD loss beyond ``gain_se`` standard
errors. The best is the one that leaves the fewest misfits, then the largest gain. The second
way in is for what the summaries cannot see: a 1.5 % slip moves no snapshot's envelope peak by
a 10 Hz bin, so the slip model scores like the base (on the clear independent slip of
``reports/criticism-independent.md``, +41 +- 78 nats) while it alone passes ``line:bpfo_order``
(a growth change gained 307 +- 129 by tracking the kurtosis better and left the slipped line
where it was). The price: a step that explains a few tracking misfits within 2 SE is kept too
(a clear growth change of seed 1 was named ``slip``, 0.5 %). A misfit is removed when its check passes, or when its discrepancy
|T_obs - median T_rep| / sd T_rep shrank at least ``REDUCTION`` (4)-fold: an extension that moves
a band energy from 40 replicated sds off to 3 has explained it up to the precision of its own
filter, and the strict form would let the filter's Monte Carlo error (a resonance a few Hz off,
say) veto the right cause. Selection stops when no misfit remains, no trial qualifies, or
``max_steps`` (2) are kept. ``cause`` is ``none`` if the base model (on its learned rig) has no
misfit, the first kept step if there is one and the selected model passes at least ``adequacy``
(90 %) of the checks, and ``unexplained`` otherwise: misfits remain that no step removes. The
gate matters on a base that fails most checks: there every extension gains some ELPD and
removes a misfit or two, and the first kept step is no finding. The JSON lists every step (extension, delta ELPD and SE, misfits removed,
estimates, kept or not) and the misfits the selected model leaves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import torch
from scipy.stats import norm

from probrul.data.record import BearingRecord
from probrul.errors import ConfigError
from probrul.config.calibration import CHECK_SET, LIKELIHOOD_SET, criticism_calibration
from probrul.inference.calibrate import Calibration, CalibrationConfig, SimulatorLikelihood, calibrate, select_snapshots
from probrul.inference.fault_lines import ONE_SIDED_LINES, LineReplicates, record_lines
from probrul.inference.line_spectrum import LINE_NAMES, located_slip
from probrul.inference.shaft_lines import located_shaft_lines
from probrul.models.extensions import EXTENSIONS, get_variant
from probrul.models.priors import prior_bounds
from probrul.models.likelihood import robust_summary_sd, snapshot_summaries, summary_floors, summary_names

TRAJECTORY_SUMMARIES = ("log_rms_h", "log_rms_v", "kurtosis_h", "kurtosis_v")
CAUSES = ("none", *EXTENSIONS, "unexplained")
# Upper tail only: the sd floor makes the predictive wider than the noise on purpose, so
# residuals smaller than predicted are caution, not misfit.
ONE_SIDED = ("resid:dispersion", "resid:tail")
# A base misfit still failing under an extension counts as removed if its discrepancy (distance
# of the observed statistic from the replicated median, in replicated sds) shrank this much.
REDUCTION = 4.0
# The located shaft lines' amplitudes are known within this factor (``_located_shaft_priors``).
SHAFT_PRIOR_FACTOR = 2.0


@dataclass(frozen=True)
class CriticismConfig:
    """Settings of ``diagnose``.

    Attributes:
        calibration: settings shared by every model (``model`` is set per candidate).
        extensions: candidate extensions (``probrul.models.extensions.EXTENSIONS``).
        alpha: Benjamini-Hochberg false discovery rate of the checks.
        replicates: replicated data sets per model.
        check_floor: sd floor of the checks' predictive (log units; orders x 0.1).
        bias_sd: sd of the persistent bias of each replicate (log units; orders x 0.1).
        band_bias_sd: the same for the band energies ``bandlog_*`` (log units).
        shaft_bias_sd: the same for the shaft lines ``shaft_*`` (log units).
        line_replicates: replicated records of the fault-line checks ``line:*``
            (``probrul.inference.fault_lines``); 0 leaves those checks out.
        line_bias_sd: persistent model-form bias of the log line contrasts ``line:*_over_bpfo``.
        line_order_bias_sd: the same for the comb's BPFO fundamental ``line:bpfo_order`` (relative).
        gain_se: an extension must gain more than ``gain_se`` standard errors of ELPD.
        always_fit_extensions: fit the extensions even when the base model has no misfit
            (their gains go into the report); False skips them, the cause is then ``none``.
        max_steps: at most this many steps of forward selection are kept.
        restarts: independent filters per model (seeds ``seed``, ``seed + 1``, ...), pooled by
            their evidence (``fit_model``).
        adequacy: a cause is named only if the selected model passes this share of the checks.
        search_walk, search_spread, min_search_sd: the two-pass search of ``fit_model``.
    """

    calibration: CalibrationConfig = field(default_factory=criticism_calibration)
    extensions: tuple[str, ...] = EXTENSIONS
    alpha: float = 0.05
    replicates: int = 4000
    check_floor: float = 0.05
    bias_sd: float = 0.05
    band_bias_sd: float = 0.2
    shaft_bias_sd: float = 0.5
    line_replicates: int = 100
    line_bias_sd: float = 0.2
    line_order_bias_sd: float = 0.001
    gain_se: float = 2.0
    always_fit_extensions: bool = True
    max_steps: int = 2
    restarts: int = 1
    adequacy: float = 0.9
    search_walk: float = 0.1
    search_spread: float = 2.0
    min_search_sd: float = 0.05

    def __post_init__(self):
        cal = self.calibration
        if cal.summary_set != LIKELIHOOD_SET or cal.record_set != CHECK_SET:
            raise ConfigError(
                f"criticism needs summary_set={LIKELIHOOD_SET!r} and record_set={CHECK_SET!r} "
                "(build the calibration with criticism_calibration())"
            )
        for name in self.extensions:
            if name == "base":
                raise ConfigError("'base' is the model under criticism, not an extension")
            get_variant(name)
        if not 0 < self.alpha < 1:
            raise ConfigError(f"alpha must lie in (0, 1), was {self.alpha!r}")
        if self.replicates < 100:
            raise ConfigError(f"replicates must be >= 100, was {self.replicates!r}")
        if not (self.line_replicates == 0 or self.line_replicates >= 20):
            raise ConfigError(f"line_replicates must be 0 (no line checks) or >= 20, was {self.line_replicates!r}")
        if not 0 <= self.adequacy <= 1:
            raise ConfigError(f"adequacy must lie in [0, 1], was {self.adequacy!r}")
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ConfigError(f"max_steps must be an integer >= 1, was {self.max_steps!r}")
        if not (isinstance(self.restarts, int) and self.restarts >= 1):
            raise ConfigError(f"restarts must be an integer >= 1, was {self.restarts!r}")
        if not self.gain_se >= 0:
            raise ConfigError(f"gain_se must be >= 0, was {self.gain_se!r}")


@dataclass(frozen=True)
class Check:
    """One discrepancy statistic: observed value, 5-95 % replicated band, p-values."""

    name: str
    observed: float
    simulated_90: tuple[float, float]
    p_value: float
    p_adjusted: float = float("nan")
    failed: bool = False
    discrepancy: float = float("nan")  # |observed - replicated median| / replicated sd

    def row(self) -> dict:
        return {
            "check": self.name,
            "observed": self.observed,
            "simulated_90": list(self.simulated_90),
            "p_value": self.p_value,
            "p_adjusted": self.p_adjusted,
        }


@dataclass(frozen=True)
class Predictive:
    """One-step-ahead predictive of the check summaries at the scored snapshots.

    ``observed``, ``mean``, ``sd`` are (n, C); ``draws`` (R, n, C) replicated data sets;
    ``times_min`` (n,).
    """

    names: tuple[str, ...]
    times_min: np.ndarray
    observed: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    draws: np.ndarray


@dataclass(frozen=True)
class ModelFit:
    """A calibrated candidate: its checks, per-snapshot ELPD and estimates."""

    model: str
    calibration: Calibration
    predictive: Predictive
    checks: tuple[Check, ...]
    elpd_pointwise: np.ndarray
    estimate: dict
    informed: tuple[str, ...] = ()  # sites whose prior the data located (charged a nat each)

    @property
    def failing(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.checks if c.failed)

    @property
    def elpd(self) -> float:
        return float(self.elpd_pointwise.sum())


@dataclass(frozen=True)
class Diagnosis:
    """What ``diagnose`` found; :meth:`to_json` is the issue's JSON layout.

    ``candidates``/``gains``: the first forward-selection round, every extension against the
    base. ``steps``: every round's trials (``round``, ``extension``, ``model``, the gain record,
    ``estimate``, ``kept``). ``kept``: the extensions kept, in order; ``final``: the selected model.
    """

    bearing: str
    cause: str
    base: ModelFit
    candidates: dict[str, ModelFit]
    gains: dict[str, dict]
    config: CriticismConfig
    steps: tuple[dict, ...] = ()
    kept: tuple[str, ...] = ()
    final: ModelFit | None = None

    @property
    def misfits(self) -> tuple[Check, ...]:
        return tuple(c for c in self.base.checks if c.failed)

    @property
    def selected(self) -> ModelFit:
        return self.final if self.final is not None else self.base

    @property
    def rivals(self) -> list[str]:
        """The steps of the first round the data cannot tell from the first kept one (:func:`rivals`)."""
        step = next((s for s in self.steps if s["kept"] and s["round"] == 1), None)
        return list(step.get("rivals", [])) if step else []

    def to_json(self) -> dict:
        first = self.kept[0] if self.kept else None
        kept_step = next((s for s in self.steps if s["kept"] and s["extension"] == first and s["round"] == 1), None)
        return {
            "bearing": self.bearing,
            "rig": self.config.calibration.rig,
            "misfits": [c.row() for c in self.misfits],
            "cause": self.cause,
            "estimate": dict(self.selected.estimate) if self.kept else {},
            "gain": _issue_gain(kept_step["gain"]) if kept_step else None,
            "rivals": self.rivals,
            "base_model": "base",
            "extended_model": "+".join(self.kept) if self.kept else None,
            "selection": (f"forward, a step kept that removes a misfit, breaks no check and gains above "
                          f"{self.config.gain_se:g} SE of ELPD (or removes every misfit within {self.config.gain_se:g} SE); "
                          f"the fewest misfits left, then the largest gain; a cause named if the selected model passes "
                          f"{self.config.adequacy:g} of the checks"),
            "steps": [
                {k: v for k, v in step.items() if k != "gain"} | {"gain": _issue_gain(step["gain"])} for step in self.steps
            ],
            "misfits_remaining": list(self.selected.failing),
            "multiple_testing": f"Benjamini-Hochberg, FDR {self.config.alpha:g}",
            "candidates": {
                name: {**self.gains[name], "failing": list(fit.failing), "estimate": fit.estimate}
                for name, fit in self.candidates.items()
            },
            "base_estimate": self.base.estimate,
            "base_elpd": self.base.elpd,
            "selected_elpd": self.selected.elpd,
            "checks": [c.row() | {"failed": c.failed} for c in self.base.checks],
            "checks_selected": [c.row() | {"failed": c.failed} for c in self.selected.checks],
        }


def _issue_gain(gain: dict) -> dict:
    """The issue's gain record: removed misfits (passing or reduced) under ``checks_fixed``."""
    out = dict(gain)
    out["checks_fixed"] = sorted(gain["checks_fixed"] + gain["checks_reduced"])
    out["checks_passing"] = list(gain["checks_fixed"])
    return out


def fit_model(record: BearingRecord, model: str, config: CriticismConfig, *, progress: bool = False) -> ModelFit:
    """Calibrate ``model`` with the shared settings and run the checks on it.

    A variant with ``searched`` sites is calibrated twice: a first pass lets them walk by
    ``search_walk`` to find the region the data point to; the second, which is scored, starts
    from LogUniform priors around the first pass's posterior mean (half-width 2 x
    ``search_spread`` x its log-sd, at least 2 x ``min_search_sd``), cut to the variant's own
    prior range. Its ELPD is then that of an empirical-Bayes prior, and the gain is charged one
    nat per searched site (see ``gain``).

    A variant with ``slip_ratio`` takes its prior from the record's own lines where they show it
    (``probrul.inference.line_spectrum.located_slip``: the outer-race comb 0.05 % fine, where one
    snapshot's envelope peak moves by a 10 Hz bin): LogUniform within ``line_order_bias_sd`` of
    it (at least half of it), charged one nat like a searched site, and held (``held_sites``:
    neither walked nor jittered): the lines hold it, and one snapshot's envelope peak in a
    measured healthy background cannot. Walked, a located 1.45 % slip drifted to 0.9 % over an
    independent case; jittered, to 1.04 %; held in a prior three times as wide, the filter's
    selection, blind to it, ended at the prior's edge (1.16 %) as often as near its centre, where
    the line check, whose tolerance is that sd, then failed. Where no outer-race line stands out,
    or it sits at or above BPFO, the variant keeps its own prior.

    A variant with ``shaft_modulation`` takes its priors the same way from the record's own 1x
    and 2x lines where they rise over the healthy start's (``_located_shaft_priors``,
    ``probrul.inference.shaft_lines``): start amplitudes, growth rate and horizontal share, a
    nat charged for each, and the start amplitudes not walked where they are the variant's
    only walked sites: the filter then need not find a line's start, growth and share in one
    snapshot's scatter beside the defect's own state.

    With ``restarts`` R > 1 the scored pass runs R independent filters (islands). A filter of a
    few hundred particles now and then loses the track for good (every later snapshot scored
    thousands of nats lower; on an independent null at 100 particles one seed of three failed
    10 checks, the other two none), so one filter's verdict is partly the luck of its seed.
    The islands' mean evidence, mean_i Z_i, is an unbiased estimate of the evidence, and their
    pooled posterior weighs island i by Z_i: where one lost the track it weighs nothing. The
    fit keeps the island of the largest evidence, the pooled posterior up to islands within a
    few nats of it; every candidate takes the same R, so the log R by which the largest
    overstates the mean cancels from the gains.
    """
    cal_config = replace(config.calibration, model=model)
    priors = None
    variant = get_variant(model)
    searched = variant.searched
    informed = list(searched)
    if (located := _located_slip_prior(record, variant, config)) is not None:
        priors = {"slip_ratio": located}
        informed.append("slip_ratio")
        cal_config = replace(cal_config, held_sites=("slip_ratio",))
    if (lines := _located_shaft_priors(record, variant, config)) is not None:
        priors = {**(priors or {}), **lines}
        informed.extend(lines)
        if set(variant.walked) <= set(lines):
            cal_config = replace(cal_config, site_walk=0.0)
    if searched:
        # the first pass only places the search: the checks' summaries (record_set) are not kept
        first = calibrate(record, replace(cal_config, site_walk=config.search_walk, record_set=None), progress=progress)
        r = first.result
        w = r.weights[-1]
        priors = dict(priors or {})
        support = get_variant(model).priors((0.0, 1.0))
        for site in searched:
            z = np.log(r.particles[site][-1])
            mean = float(np.sum(w * z))
            half = 2.0 * max(config.search_spread * float(np.sqrt(np.sum(w * (z - mean) ** 2))), config.min_search_sd)
            lo, hi = prior_bounds(support[site])
            low, high = max(mean - half, np.log(lo)), min(mean + half, np.log(hi))
            if not low < high:  # the first pass ended outside the prior: search its edge
                low, high = (np.log(lo), np.log(lo) + 2 * half) if mean < np.log(lo) else (np.log(hi) - 2 * half, np.log(hi))
            priors[site] = {"dist": "LogUniform", "low": float(np.exp(low)), "high": float(np.exp(high))}
    skip = cal_config.baseline_snapshots
    islands = [calibrate(record, replace(cal_config, seed=cal_config.seed + i), priors=priors, progress=progress)
               for i in range(config.restarts)]
    cal = max(islands, key=lambda c: float(np.sum(c.result.log_evidence_increments[skip:])))
    rng = np.random.default_rng([cal_config.seed, 7])
    pred = predictive(
        cal, record, replicates=config.replicates, rng=rng, check_floor=config.check_floor, bias_sd=config.bias_sd,
        band_bias_sd=config.band_bias_sd, shaft_bias_sd=config.shaft_bias_sd,
    )
    lines = None
    if config.line_replicates:
        lines = record_lines(cal, record, replicates=config.line_replicates, rng=rng)
    checks = run_checks(pred, alpha=config.alpha, lines=lines, line_bias=line_bias(config))
    return ModelFit(model, cal, pred, checks, cal.result.log_evidence_increments[skip:], estimate_of(cal),
                    informed=tuple(informed))


def _located_slip_prior(record: BearingRecord, variant, config: CriticismConfig) -> dict | None:
    """The LogUniform prior (TOML form) of ``slip_ratio`` around the record's located slip
    (``fit_model``), or None: the variant has no slip, or the record's lines locate none."""
    if "slip_ratio" not in variant.sites or (slip := located_slip(record)) is None:
        return None
    lo, hi = prior_bounds(variant.priors((0.0, 1.0))["slip_ratio"])
    half = config.line_order_bias_sd
    low, high = max(slip - half, 0.5 * slip, lo, 1e-5), min(slip + half, hi)
    return {"dist": "LogUniform", "low": float(low), "high": float(high)} if low < high else None


def _located_shaft_priors(record: BearingRecord, variant, config: CriticismConfig) -> dict | None:
    """Priors (TOML form) of the ``shaft_modulation`` sites the record's own lines place
    (``probrul.inference.shaft_lines``, ``fit_model``), or None: no such sites, or no line
    stands out. Amplitudes within a factor ``SHAFT_PRIOR_FACTOR`` of the located ones, the
    horizontal share within its square root, the growth within its 95 % interval (at least
    +-25 % of it), each cut to the variant's own range."""
    if "shaft_1x_g" not in variant.sites:
        return None
    cal = config.calibration
    idx = select_snapshots(record, cal.cadence_s, cal.max_snapshots)
    lines = located_shaft_lines(record, cal.baseline_snapshots, idx)
    if lines is None:
        return None
    t_min = np.asarray(record.t_s, dtype=float)[idx] / 60.0
    support = {site: prior_bounds(p) for site, p in variant.priors((float(t_min[0]), float(t_min[-1]))).items()}

    def around(site: str, value: float, factor: float) -> dict | None:
        lo, hi = support[site]
        low, high = max(value / factor, lo), min(value * factor, hi)
        return {"dist": "LogUniform", "low": float(low), "high": float(high)} if low < high else None

    out = {"shaft_1x_g": around("shaft_1x_g", lines.start_1x_g, SHAFT_PRIOR_FACTOR)}
    if lines.ratio_2x is not None:
        out["shaft_2x_g"] = around("shaft_2x_g", lines.ratio_2x * lines.start_1x_g, SHAFT_PRIOR_FACTOR)
    if lines.gain_h is not None:
        out["shaft_gain_h"] = around("shaft_gain_h", lines.gain_h, math.sqrt(SHAFT_PRIOR_FACTOR))
    g, (g_lo, g_hi) = lines.growth_per_min, lines.growth_interval
    _, top = support["shaft_growth_per_min"]
    low, high = max(min(g_lo, 0.75 * g), 0.0), min(max(g_hi, 1.25 * g), top)
    if low < high:
        out["shaft_growth_per_min"] = {"dist": "Uniform", "low": float(low), "high": float(high)}
    out = {site: prior for site, prior in out.items() if prior is not None}
    return out or None


def predictive(
    cal: Calibration,
    record: BearingRecord,
    *,
    replicates: int,
    rng: np.random.Generator,
    check_floor: float | None = None,
    bias_sd: float = 0.05,
    band_bias_sd: float | None = None,
    shaft_bias_sd: float | None = None,
) -> Predictive:
    """The one-step-ahead predictive of the check summaries (module docstring).

    ``check_floor`` (default: the calibration's sd floor) floors the robust baseline sd of the
    checked summaries; ``bias_sd`` is the sd of each replicate's persistent bias (both in log
    units, scaled for orders by ``summary_floors``), ``band_bias_sd`` and ``shaft_bias_sd``
    (default ``bias_sd``) those of the band energies and of the shaft lines.
    """
    if "recorded" not in cal.extra:
        raise ConfigError("the calibration kept no predictions; calibrate with record_set set")
    names = tuple(cal.extra["record_names"])
    idx = cal.snapshot_index
    observed = snapshot_summaries(
        record.h[idx].astype(float), record.v[idx].astype(float),
        fs_hz=record.fs_hz, rpm=record.rpm, geometry=record.geometry, summary_set=CHECK_SET,
    )
    cfg = cal.config
    base = slice(0, cfg.baseline_snapshots)
    floor = cfg.summary_sd_floor if check_floor is None else check_floor
    sd = robust_summary_sd(observed[base], summary_floors(names, floor))
    sims = cal.extra["recorded"]  # (T, N, members, C)
    n_steps, n = sims.shape[:2]
    weights = np.empty((n_steps, n))
    weights[0] = 1.0 / n
    weights[1:] = np.exp(cal.result.log_weights[:-1])  # w_{t-1}: the particles' order at t
    means = sims.mean(axis=2)  # (T, N, C)
    gamma2 = sims.var(axis=2, ddof=1).mean(axis=1) if sims.shape[2] > 1 else np.zeros((n_steps, sims.shape[-1]))
    var = sd**2 + gamma2  # (T, C), pooled as in the likelihood, with the checks' floor
    scored = slice(cfg.baseline_snapshots, n_steps)
    dof = cfg.likelihood_dof
    # Student-t errors (a calibration with likelihood_dof) have variance scale^2 dof / (dof - 2).
    spread = 1.0 if dof is None else (dof / (dof - 2) if dof > 2 else 1.0)
    mix_mean = np.einsum("tn,tnc->tc", weights, means)
    mix_var = spread * var + np.einsum("tn,tnc->tc", weights, (means - mix_mean[:, None]) ** 2)
    draws = np.empty((replicates, n_steps - cfg.baseline_snapshots, sims.shape[-1]))
    shape = (replicates, sims.shape[-1])
    for j, t in enumerate(range(cfg.baseline_snapshots, n_steps)):
        pick = rng.choice(n, size=replicates, p=weights[t] / weights[t].sum())
        eps = rng.standard_normal(shape) if dof is None else rng.standard_t(dof, size=shape)
        draws[:, j] = means[t, pick] + np.sqrt(var[t]) * eps
    bias = summary_floors(names, bias_sd)
    if band_bias_sd is not None:
        bias = np.where([n.startswith("bandlog_") for n in names], band_bias_sd, bias)
    if shaft_bias_sd is not None:
        bias = np.where([n.startswith("shaft_") for n in names], shaft_bias_sd, bias)
    draws += bias * rng.standard_normal((replicates, 1, sims.shape[-1]))
    return Predictive(
        names=names,
        times_min=cal.result.times_min[scored],
        observed=observed[scored],
        mean=mix_mean[scored],
        sd=np.sqrt(mix_var[scored]),
        draws=draws,
    )


def line_bias(config: CriticismConfig) -> dict[str, float]:
    """Persistent bias sd of each fault-line check (``probrul.inference.fault_lines``)."""
    return {n: config.line_order_bias_sd if n == "line:bpfo_order" else config.line_bias_sd for n in LINE_NAMES}


def run_checks(
    pred: Predictive, *, alpha: float, lines: LineReplicates | None = None, line_bias: dict | None = None,
) -> tuple[Check, ...]:
    """Every check of the module docstring on ``pred`` and, given ``lines``, the fault-line
    checks (Gaussian with the replicates' mean and sd and ``line_bias`` in quadrature),
    Benjamini-Hochberg adjusted together."""
    stats = _statistics(pred)
    checks = []
    for name, fn in stats.items():
        obs = float(fn(pred.observed[None])[0])
        rep = fn(pred.draws)
        rep = rep[np.isfinite(rep)]
        hi = (1 + np.sum(rep >= obs)) / (1 + rep.size)
        lo = (1 + np.sum(rep <= obs)) / (1 + rep.size)
        band = tuple(float(q) for q in np.quantile(rep, [0.05, 0.95]))
        p = hi if name in ONE_SIDED else min(1.0, 2 * min(hi, lo))
        spread = float(np.std(rep))
        gap = abs(obs - float(np.median(rep))) / spread if spread > 0 else (0.0 if obs == np.median(rep) else np.inf)
        checks.append(Check(name, obs, band, float(p), discrepancy=float(gap)))
    if lines is not None:
        checks.extend(_line_checks(lines, line_bias or {}))
    adjusted = benjamini_hochberg(np.array([c.p_value for c in checks]))
    return tuple(replace(c, p_adjusted=float(q), failed=bool(q < alpha)) for c, q in zip(checks, adjusted))


def _line_checks(lines: LineReplicates, bias: dict) -> list[Check]:
    out = []
    for j, name in enumerate(lines.names):
        obs, rep = float(lines.observed[j]), lines.draws[:, j]
        rep = rep[np.isfinite(rep)]
        centre, spread = float(np.mean(rep)), float(np.sqrt(np.var(rep, ddof=1) + bias.get(name, 0.0) ** 2))
        z = (obs - centre) / spread if spread > 0 else (0.0 if obs == centre else np.inf)
        band = (centre - 1.6449 * spread, centre + 1.6449 * spread)
        p = norm.sf(z) if name in ONE_SIDED_LINES else min(1.0, 2 * norm.sf(abs(z)))
        out.append(Check(name, obs, band, float(p), discrepancy=float(abs(z))))
    return out


def benjamini_hochberg(p: np.ndarray) -> np.ndarray:
    """Benjamini-Hochberg adjusted p-values (step-up; reject where adjusted < FDR level)."""
    p = np.asarray(p, dtype=float)
    m = p.size
    order = np.argsort(p)
    ranked = p[order] * m / np.arange(1, m + 1)
    adjusted = np.minimum.accumulate(ranked[::-1])[::-1]
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return out


def qualifies(g: dict, *, gain_se: float) -> bool:
    """A step may be kept when it removes at least one misfit of the model it extends (passing
    or reduced), breaks no passing check, and either gains more than ``gain_se`` standard errors
    of ELPD or removes every misfit while losing no more than ``gain_se`` of them (module
    docstring: the summaries' ELPD cannot see where a line sits, the line checks can)."""
    removed = g["checks_fixed"] or g["checks_reduced"]
    if not removed or g["checks_broken"]:
        return False
    if g["delta_elpd"] > max(gain_se * g["se"], 0.0):
        return True
    return not g["checks_unresolved"] and g["delta_elpd"] > -gain_se * g["se"]


def best_step(gains: dict[str, dict], *, gain_se: float) -> str | None:
    """The extension of one forward-selection round to keep: among those that :func:`qualifies`,
    the one that leaves the fewest misfits, then the largest gain; or None."""
    kept = [name for name, g in gains.items() if qualifies(g, gain_se=gain_se)]
    return max(kept, key=lambda name: (-len(gains[name]["checks_unresolved"]), gains[name]["delta_elpd"])) if kept else None


def rivals(fits: dict[str, ModelFit], gains: dict[str, dict], chosen: str, *, gain_se: float) -> list[str]:
    """The other steps of a round the data cannot tell from ``chosen``: each :func:`qualifies`,
    leaves no more misfits, and ``chosen`` beats it by no more than ``gain_se`` standard errors of
    their paired ELPD difference. Where a base filter lost the defect's track, every extension
    that follows it removes the same misfits (on a clear independent growth change the gains of
    growth change, dormant onset and shaft modulation over the base lay within 34 nats of one
    another, each with an SE of about 1720), and which is kept is a toss."""
    out = []
    for name, g in gains.items():
        if name == chosen or not qualifies(g, gain_se=gain_se):
            continue
        if len(g["checks_unresolved"]) > len(gains[chosen]["checks_unresolved"]):
            continue
        paired = gain(fits[name], fits[chosen])
        if paired["delta_elpd"] <= gain_se * paired["se"]:
            out.append(name)
    return sorted(out)


def decide(base_failing, kept: list[str], *, selected_failing=(), n_checks: int = 1, adequacy: float = 0.0) -> str:
    """``none`` if the base (on its learned rig) has no misfit; the first kept step if the
    selected model passes at least ``adequacy`` of the ``n_checks`` checks; else ``unexplained``.

    The adequacy gate: on a base that fails most of its checks every extension gains some ELPD
    and removes a misfit or two (a filter that tracks a little better by luck), so naming the
    first kept step would name a cause the data do not support."""
    if not base_failing:
        return "none"
    if kept and 1.0 - len(selected_failing) / max(n_checks, 1) >= adequacy:
        return kept[0]
    return "unexplained"


def estimate_of(cal: Calibration) -> dict:
    """Posterior summary at the last snapshot: the extension's (``Effect.estimate``), final size."""
    r = cal.result
    w = r.weights[-1]
    variant = get_variant(cal.config.model)
    out = variant.estimate({k: v[-1] for k, v in r.particles.items()}, w)
    if "growth_change" in (e.name for e in variant.effects):
        jump = {f"jump_{k}": out.pop(k) for k in ("change_time_min", "growth_factor")}
        out.update(hinge_fit(r.times_min, r.weighted_mean("width_um"), first=cal.config.baseline_snapshots))
        out.update(jump)
    out["final_width_um"] = float(np.sum(w * r.particles["width_um"][-1]))
    out["final_depth_um"] = float(np.sum(w * r.particles["depth_um"][-1]))
    return out


def hinge_fit(times_min: np.ndarray, width_um: np.ndarray, *, first: int = 0) -> dict:
    """Change point and factor of the growth rate of a tracked width, by a hinge fit.

    ``log w = a + b t + c (t - tau)_+`` by least absolute deviations (IRLS; a snapshot where
    the filter briefly lost the track does not move it) for every candidate tau among the
    snapshot times from index ``first`` to the third-last; returns the best tau
    (``change_time_min``) and ``growth_factor = (b + c) / b``. The growth_change filter carries a
    change partly in its jump and partly in its rates (resampling picks the particles that grow
    fastest), so its jump record alone under-reports it; the tracked width shows the whole.
    """
    t = np.asarray(times_min, dtype=float)
    y = np.log(np.maximum(np.asarray(width_um, dtype=float), 1e-9))
    best = (np.inf, np.nan, np.nan)
    for tau in t[first:-2]:
        x = np.stack([np.ones_like(t), t - t[0], np.maximum(t - tau, 0.0)], axis=1)
        w = np.ones_like(t)
        for _ in range(30):
            coef, *_ = np.linalg.lstsq(x * w[:, None], y * w, rcond=None)
            w = 1.0 / np.sqrt(np.maximum(np.abs(x @ coef - y), 1e-4))
        loss = float(np.sum(np.abs(x @ coef - y)))
        if loss < best[0] and coef[1] > 0:
            best = (loss, float(tau), float((coef[1] + coef[2]) / coef[1]))
    return {"change_time_min": best[1], "growth_factor": best[2]}


def gain(base: ModelFit, fit: ModelFit) -> dict:
    """ELPD gain of ``fit`` over ``base`` (the model it extends), less one nat per site whose
    prior the data located (the two-pass search, the located slip) and ``base`` does not have."""
    diff = fit.elpd_pointwise - base.elpd_pointwise
    se = float(np.sqrt(diff.size) * diff.std(ddof=1)) if diff.size > 1 else float("nan")
    base_failing = set(base.failing)
    before = {c.name: c.discrepancy for c in base.checks}
    after = {c.name: c for c in fit.checks}
    still = sorted(base_failing & set(fit.failing))
    reduced = [n for n in still if after[n].discrepancy <= before[n] / REDUCTION]
    return {
        "delta_elpd": float(diff.sum()) - len(set(fit.informed) - set(base.informed)),
        "se": se,
        "checks_fixed": sorted(base_failing - set(fit.failing)),
        "checks_reduced": reduced,
        "checks_unresolved": [n for n in still if n not in reduced],
        "checks_broken": sorted(set(fit.failing) - base_failing),
    }


def _statistics(pred: Predictive) -> dict:
    """name -> f(y (R, n, C)) -> (R,) for every check; y is observed (R = 1) or replicated."""
    names = pred.names
    col = {n: i for i, n in enumerate(names)}
    mean, sd = pred.mean, pred.sd
    lik = [col[n] for n in summary_names(LIKELIHOOD_SET)]
    stats = {f"mean:{n}": (lambda y, i=i: y[..., i].mean(axis=-1)) for n, i in col.items()}
    for n in TRAJECTORY_SUMMARIES:
        i = col[n]
        stats[f"acf1:{n}"] = lambda y, i=i: _autocov1((y[..., i] - mean[:, i]) / sd[:, i])
    stats["resid:dispersion"] = lambda y: (((y[..., lik] - mean[:, lik]) / sd[:, lik]) ** 2).mean(axis=(-2, -1))
    stats["resid:tail"] = lambda y: (np.abs((y[..., lik] - mean[:, lik]) / sd[:, lik]) > 3).mean(axis=(-2, -1))
    return stats


def _autocov1(z: np.ndarray) -> np.ndarray:
    """Lag-1 autocovariance about zero of standardised residuals (..., n)."""
    return (z[..., 1:] * z[..., :-1]).mean(axis=-1)


def posterior_mean_simulation(fit: ModelFit, record: BearingRecord, step: int) -> np.ndarray:
    """(1, T, 2, n_samples) simulated snapshot (g) of ``fit``'s posterior-mean state at ``step``,
    with the calibration's ensemble and measurement noise: what the report's envelope figure shows."""
    cal = fit.calibration
    lik = SimulatorLikelihood(record, cal.config, cal.noise_g, cal.summary_sd, rig=cal.extra.get("rig"))
    return lik.simulate(_posterior_mean_state(fit, step), step)


def _posterior_mean_state(fit: ModelFit, step: int) -> dict:
    """One particle (tensors of shape (1,)) at the weighted posterior mean of ``fit`` at ``step``."""
    r = fit.calibration.result
    w = r.weights[step]
    state = {}
    for name, values in r.particles.items():
        if values.ndim == 2:
            state[name] = torch.tensor([float(np.sum(w * values[step]))], dtype=torch.float64)
    state["stage"] = torch.tensor([int(round(float(np.sum(w * r.particles["stage"][step]))))])
    return state
