"""The fit story, ``probrul fit TASK.toml``: one RUL-transfer task end to end (Sections III-C and IV of the paper).

::

    task ──require_task_data──> bearing paths (DataError before anything is written)
    each bearing ──FPT (fixed_min, else the kurtosis rule)──> snapshots at cadence_s from FPT to
        end of life; labels: normalised RUL, 1 at the first, 0 at the last (linear in time)
    too short (< seq_len + 2 snapshots, or FPT never fired): source dropped, test degenerate
        (flagged; scored if it has any snapshot, nothing trained if it has none); an unlabelled
        adaptation bearing is kept from 2 snapshots on (with a warning below seq_len + 2)
    each kept bearing ──h channel──> 32 Table II features + CWT image per snapshot
        (augmenting variants: probrul.pipeline.calibrate's cached calibration ──> one posterior
         draw per snapshot ──> simulated snapshot ──> the same features and image)
    source bearings ──rank (top n_features), min-max──> InputScaler; applied to every bearing
        (simulated inputs: their own min-max on the simulated source, the measured ranking)
    fused: features concatenated, images as channels; windows of seq_len snapshots
    fit_bddn(one SourceRegion per source bearing, target = adaptation bearings, eq. 28 weights)
    test bearing ──200 posterior predictive draws──> mean, 90 % central interval, metrics
        beside two trivial predictors: 0.5, and the mean-life rule
        ([network] interval = "held_out_source": draws widened by the error on each source
         bearing held out in turn: held_out_source_interval, probrul.inference.intervals;
         "conformal": the same held-out predictions calibrate a conformal predictive distribution,
         probrul.inference.conformal)
    out/<task>/predictions.nc, metrics.json, rul.png (atomic writes, probrul.reports.fit)

Decisions the paper leaves open (probrul's; docs/tasks.md repeats them):

- Inputs come from the horizontal channel (the FPT rule's default and the simulator's x_p);
  rows are the snapshots ``select_snapshots`` picks at ``[calibration] cadence_s`` (the paper's
  60 s alignment of PRONOSTIA), so each row has a calibrated posterior at the same index.
- The test bearing's FPT comes from the same rule on its own record; the rule fires at snapshot k
  having seen snapshots up to k + run_length - 1 (30 s of PRONOSTIA), so it is causal up to that
  lag. Labels run from that FPT to the last snapshot, known only in hindsight, as in the paper.
- The first seq_len - 1 windows repeat the first post-FPT snapshot, so every snapshot after FPT
  gets a prediction; no pre-FPT data enters the inputs.
- Simulated inputs are scaled by bounds of the simulated source inputs, not the measured ones:
  the simulator's amplitudes differ from the sensors', and each input channel should span
  [0, 1] on its training data. The measured ranking picks their columns, so column j of the
  simulated block is the same feature as column j of the measured block.
- Mean-life rule: RUL falls from 1 at FPT to 0 over the mean post-FPT life of the kept source
  bearings, clipped to [0, 1]. ``beats_trivial`` needs RMSE and MAE below both trivial predictors'.
- Seeds: ``task.seed`` seeds training, the posterior draws behind the simulated inputs and the
  predictive; the calibration has its own (``[calibration] seed``, default the file's seed), so
  runs over several training seeds share one cached calibration.
- A degenerate task still writes metrics.json (``degenerate: true`` and the reasons) and
  returns normally; only missing data and invalid settings are errors.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from probrul.config import BearingRef, NetworkConfig, Task, require_task_data
from probrul.data.fpt import detect_fpt
from probrul.errors import ConfigError
from probrul.features.inputs import InputScaler, snapshot_inputs, windows
from probrul.inference.augment import (
    bias_states,
    draw_per_snapshot,
    first_snapshot_mean,
    physics_samples,
    posterior_states,
    simulate_calibrated,
)
from probrul.inference.calibrate import select_snapshots
from probrul.inference.conformal import fit_conformal
from probrul.inference.intervals import shift_noise_sd, widen
from probrul.inference.mmd import physics_weights
from probrul.inference.train import SourceRegion, fit_bddn
from probrul.metrics import crps_from_samples, interval_from_samples, mae, mean_interval_width, picp, rmse
from probrul.models.bddn import BDDNConfig
from probrul.models.dynamics import simulate_batch
from probrul.pipeline.calibrate import cached_calibration, calibration_key, calibration_name, calibration_path
from probrul.pipeline.paths import default_cache_dir
from probrul.reports._common import check_output_dir
from probrul.reports.fit import write_fit_figure, write_metrics, write_predictions

NUM_SAMPLES = 200  # posterior predictive draws of the test bearing
LEVEL = 0.9  # central interval reported and scored by PICP
CONSTANT_RUL = 0.5  # the constant trivial predictor
# c of the conformal interval's log(RUL + c), on the normalised scale: 1 % of a post-FPT life
CONFORMAL_OFFSET = 0.01
MIN_ADAPTATION = 2  # snapshots after FPT an adaptation bearing needs (labels are not needed)
# a test FPT after this fraction of the life leaves too little to predict (issue 4, reports/fpt.md)
LATE_FPT_FRACTION = 0.9
CHANNEL = "h"  # the signal channel behind the inputs
INPUT_CHUNK = 64  # snapshots turned into features and images per tick of the progress bar


@dataclass(frozen=True)
class BearingLife:
    """One bearing of a task, cut at FPT: the snapshots it contributes and their labels.

    Attributes:
        role: "source", "adaptation" or "test".
        fpt_min: FPT (min from the first snapshot), None if the rule never fired.
        fpt_from: "fixed" ([fpt] fixed_min) or "rule".
        positions: (n,) indices into the calibrated snapshots (``select_snapshots`` at the
            cadence) from FPT to end of life.
        snapshot_index: (n,) indices of the same snapshots in the record.
        t_min: (n,) their times (min); rul: (n,) normalised RUL, 1 -> 0.
        used: enters training (source, adaptation) or is scored (test).
        note: why not used, or why flagged.
        calibration_updates: snapshots a calibration of the bearing filters (``select_snapshots``
            at the cadence, up to ``max_snapshots``), for the estimate of its time.
    """

    ref: BearingRef
    role: str
    path: Path
    fpt_min: float | None
    fpt_from: str
    life_min: float
    positions: np.ndarray
    snapshot_index: np.ndarray
    t_min: np.ndarray
    rul: np.ndarray
    used: bool
    note: str | None = None
    calibration_updates: int = 0

    def row(self) -> dict:
        """JSON-able summary for metrics.json."""
        return {
            "bearing": str(self.ref),
            "role": self.role,
            "fpt_min": self.fpt_min,
            "fpt_from": self.fpt_from,
            "life_min": self.life_min,
            "snapshots": int(len(self.positions)),
            "used": self.used,
            "note": self.note,
        }


@dataclass(frozen=True)
class FitResult:
    """What ``fit_task`` wrote: the metrics dict (also in metrics.json) and the file paths; for a
    trained task also the predictive draws (num_samples, n) and the fitted ``FittedBDDN``."""

    out_dir: Path
    metrics: dict
    metrics_path: Path
    predictions_path: Path | None = None
    figure_path: Path | None = None
    samples: np.ndarray | None = field(default=None, repr=False)
    model: Any = field(default=None, repr=False)

    @property
    def degenerate(self) -> bool:
        return bool(self.metrics["degenerate"])


@dataclass(frozen=True)
class PreparedTask:
    """A task cut at FPT and turned into network inputs, ready for ``fit_bddn`` (``prepare_task``).

    Attributes:
        lives: every bearing (source, adaptation, then test) with its FPT and snapshots.
        report: the metrics.json entries known before training (FPTs, degenerate, warnings).
        regions: one ``SourceRegion`` per kept source bearing; empty if not ``trainable``.
        target: (features, images) of the kept adaptation bearings.
        test_inputs: (features, images) of the test bearing's snapshots after FPT.
        raw, sim_raw: per kept bearing, its unscaled (features, images) of ``snapshot_inputs``,
            measured and simulated (empty unless augmenting): what :meth:`without_source` refits.
        phys: per kept source and adaptation bearing, the calibrated parameter samples that
            :attr:`weights` come from (empty for uniform variants).
    """

    lives: list[BearingLife]
    report: dict
    regions: list = field(default_factory=list)
    target: tuple | None = None
    test_inputs: tuple | None = None
    raw: dict = field(default_factory=dict, repr=False)
    sim_raw: dict = field(default_factory=dict, repr=False)
    phys: dict = field(default_factory=dict, repr=False)

    @functools.cached_property
    def weights(self) -> np.ndarray | None:
        """eq. 28 weights of the kept sources against the kept adaptation bearings, in the order of
        :attr:`regions`; None without calibrated parameters (uniform variants)."""
        if not self.phys:
            return None
        kept = [life for life in self.lives if life.used]
        sources = [self.phys[life.ref] for life in kept if life.role == "source"]
        return physics_weights(sources, np.concatenate([self.phys[life.ref] for life in kept
                                                        if life.role == "adaptation"]))

    @property
    def test(self) -> BearingLife:
        return self.lives[-1]

    @property
    def sources(self) -> list[BearingLife]:
        return [life for life in self.lives if life.role == "source" and life.used]

    @property
    def trainable(self) -> bool:
        """Kept source and adaptation bearings, and at least one test snapshot to score."""
        return bool(self.regions)

    def without_source(self, k: int, network: NetworkConfig) -> tuple[PreparedTask, Any]:
        """The task with source bearing ``k`` (an index into :attr:`sources`) left out, and k's
        ``SourceRegion`` as that task's inputs show it.

        Whatever was fitted on the sources is refitted on the others, so k is as unseen as a test
        bearing: the feature ranking, the min-max bounds, the elapsed clock's mean life, and the
        eq. 28 weights (their standardisation and kernel bandwidth pool every source's samples).
        """
        sources = self.sources
        if len(sources) < 2:
            raise ConfigError(f"without_source: {len(sources)} kept source bearing(s), none can be left out")
        held = sources[k]
        rest = [s for s in sources if s is not held]
        inputs, _ = _input_map(rest, self.raw, self.sim_raw, network)
        lives = [life for life in self.lives if life is not held]
        regions, target, test_inputs = _network_inputs(lives, inputs)
        rest_task = dataclasses.replace(self, lives=lives, regions=regions, target=target, test_inputs=test_inputs)
        return rest_task, SourceRegion(*inputs(held), held.rul.astype(np.float32))


def prepare_task(
    task: Task,
    *,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
    clock: _Clock | None = None,
    truncate: dict[BearingRef, int] | None = None,
    inputs_cache: dict | None = None,
) -> PreparedTask:
    """Everything before training (docs/tasks.md stages 1-6): FPTs, inputs, calibrations, simulations, weights.

    ``truncate`` keeps only the first n snapshots of the bearings it names (the PHM 2012 test
    protocol): their FPT, inputs and labels see nothing later. Their calibration is the cached
    one of the whole record read at those snapshots only, which is what a calibration of the
    truncated record gives: the filter is causal and its noise baseline is the first snapshots
    (tests/inference/test_calibrate.py checks the prefix property).

    ``inputs_cache``: a dict the caller keeps across calls with the same task settings (as the
    leave-one-bearing-out protocol does); each bearing's measured features and images are kept in
    it by (file, snapshots, image size, channel), so a later call does not compute them again.

    Raises:
        DataError: a bearing's data is missing or unreadable.
        ConfigError: the task has no adaptation bearing, or several test bearings.
    """
    clock = clock or _Clock()
    paths = require_task_data(task)
    if not task.adaptation:
        raise ConfigError(f"{task.path}: [task] adaptation is empty; a fit needs the unlabelled target bearing(s)")
    if len(task.test) > 1:
        raise ConfigError(f"{task.path}: [task] test lists {len(task.test)} bearings; a fit scores one (split the task)")
    cache_dir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    variant, net = task.variant, task.network
    min_snapshots = net.seq_len + 2
    roles = [("source", r) for r in task.source] + [("adaptation", r) for r in task.adaptation]
    roles.append(("test", task.test[0]))
    truncate = truncate or {}
    lives = [_life(ref, role, paths[ref], task, min_snapshots, truncate.get(ref))
             for role, ref in tqdm(roles, desc="fit: FPT", unit="bearing", disable=not progress, leave=False)]
    clock.lap("fpt")

    sources = [life for life in lives if life.role == "source" and life.used]
    adaptation = [life for life in lives if life.role == "adaptation" and life.used]
    test = lives[-1]
    reasons = []
    if not test.used:
        reasons.append(f"test bearing {test.ref}: {test.note}")
    if not sources:
        reasons.append(f"no source bearing has {min_snapshots} snapshots after FPT")
    if not adaptation:
        reasons.append(f"no adaptation bearing has {MIN_ADAPTATION} snapshots after FPT")
    report = {
        "task": task.name,
        "task_file": str(task.path),
        "variant": variant.name,
        "snr_db": variant.snr_db,
        "bias": variant.bias,
        "seed": task.seed,
        "physics_model": task.calibration.model,
        "physics_models": {str(ref): model for ref, model in task.calibration_models.items()},
        "degenerate": bool(reasons),
        "degenerate_reasons": reasons,
        "warnings": [f"{life.ref} ({life.role}): {life.note}" for life in lives if life.note],
        "min_snapshots": min_snapshots,
        "test_bearing": str(test.ref),
        "test_fpt_min": test.fpt_min,
        "scored_snapshots": int(len(test.positions)),
        "bearings": [life.row() for life in lives],
    }
    if not (sources and adaptation and len(test.positions) > 0):
        return PreparedTask(lives, report)  # nothing to train on, or nothing to score

    kept = [*sources, *adaptation, test]
    calibrated = {life.ref for life in kept if variant.augment or (variant.physics_weights and life.role != "test")}
    announce_calibrations([life for life in kept if life.ref in calibrated], task, cache_dir, progress=progress)
    raw, sim_raw, phys, calibrations = {}, {}, {}, {}
    for life in kept:
        key = (str(life.path), life.snapshot_index.tobytes(), net.image_size, CHANNEL)
        if inputs_cache is not None and key in inputs_cache and life.ref not in calibrated:
            raw[life.ref] = inputs_cache[key]  # no need to read the record at all
            continue
        record = task.load_record(life.path)  # its [data] layout, [bearing] rig and failure criterion
        if inputs_cache is not None and key in inputs_cache:
            raw[life.ref] = inputs_cache[key]
        else:
            raw[life.ref] = _snapshot_inputs(_channel(record, life.snapshot_index), record.fs_hz, net.image_size,
                                             f"fit: features {life.ref}", progress)
            if inputs_cache is not None:
                inputs_cache[key] = raw[life.ref]
        clock.lap("features")
        if life.ref not in calibrated:
            continue
        run = cached_calibration(
            record, life.path, task.calibration_of(life.ref), cache_dir=cache_dir, name=calibration_name(life.ref),
            priors=task.priors, progress=progress,
        )
        idata = run.idata
        calibrations[str(life.ref)] = {"path": str(run.path), "cached": run.cached}
        clock.lap("calibration")
        # one stream per bearing and use, so that variants with the same seed share their draws
        stream = [task.seed, task.bearings.index(life.ref)]
        if variant.physics_weights and life.role != "test":
            phys[life.ref] = physics_samples(idata, life.positions, np.random.default_rng([*stream, 0]))
        if variant.augment:
            if progress:
                print(f"fit: simulating {len(life.positions)} snapshot(s) of {life.ref} from its posterior",
                      file=sys.stderr, flush=True)
            x = _simulated(record, idata, life, task, np.random.default_rng([*stream, 1]))
            sim_raw[life.ref] = _snapshot_inputs(x, record.fs_hz, net.image_size, f"fit: simulated features {life.ref}",
                                                 progress)
            clock.lap("simulation")
        del record

    inputs, feature_names = _input_map(sources, raw, sim_raw, net)
    prepared = PreparedTask(lives, report, *_network_inputs(lives, inputs), raw, sim_raw, phys)
    weights = prepared.weights
    report.update(
        features=feature_names,
        calibrations=calibrations,
        physics_weights=None if weights is None else {str(s.ref): float(w) for s, w in zip(sources, weights)},
    )
    clock.lap("features")
    return prepared


def fit_task(
    task: Task,
    out_dir: str | os.PathLike | None = None,
    *,
    cache_dir: str | os.PathLike | None = None,
    num_samples: int = NUM_SAMPLES,
    progress: bool = True,
) -> FitResult:
    """Run ``task`` end to end and write its outputs (see the module docstring).

    Args:
        task: a loaded task (``probrul.config.load_task``).
        out_dir: output folder; default ``out/<task name>``.
        cache_dir: calibration cache; default :func:`default_cache_dir`.
        num_samples: posterior predictive draws of the test bearing.
        progress: progress bars (stderr) for every stage, and the calibrations to run first.

    Raises:
        OutputError: ``out_dir`` is a file or cannot be written (checked before any work).
        DataError: a bearing's data is missing (nothing is written) or unreadable.
        ConfigError: the task has no adaptation bearing, or several test bearings.
    """
    clock = _Clock()
    out_dir = Path("out") / task.name if out_dir is None else Path(out_dir)
    check_output_dir(out_dir)
    prepared = prepare_task(task, cache_dir=cache_dir, progress=progress, clock=clock)
    report = dict(prepared.report)
    if not prepared.trainable:
        report.update(metrics=None, trivial=None, beats_trivial=None, physics_weights=None,
                      interval={"method": task.network.interval}, timings_s=clock.laps)
        out_dir.mkdir(parents=True, exist_ok=True)
        return FitResult(out_dir, report, write_metrics(report, out_dir / "metrics.json"))

    fitted = train_prepared(prepared, task, progress=progress)
    clock.lap("training")
    test = prepared.test
    samples, interval, posterior = predict_test_bearing(prepared, task, fitted, num_samples=num_samples,
                                                         progress=progress, clock=clock, score_test=True)
    if samples is not posterior:
        interval["posterior_metrics"] = _scores(test.rul, posterior)  # before widening, for comparison
    scores, trivial, trivial_pred = score(test, samples, prepared.sources)
    report.update(
        metrics=scores,
        trivial=trivial,
        beats_trivial=bool(all(scores[m] < min(t[m] for t in trivial.values()) for m in ("rmse", "mae"))),
        interval=interval,
        network={**dataclasses.asdict(fitted.config), **fitted.settings,
                 "final_loss": float(fitted.history["loss"][-1])},
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    pred_path = write_predictions(out_dir / "predictions.nc", test, samples, trivial_pred, report)
    fig_path = write_fit_figure(out_dir / "rul.png", test, samples, trivial_pred, report)
    clock.lap("outputs")
    report["timings_s"] = clock.laps
    return FitResult(out_dir, report, write_metrics(report, out_dir / "metrics.json"), pred_path, fig_path, samples,
                     fitted)


def train_prepared(prepared: PreparedTask, task: Task, *, progress: bool = True, **overrides):
    """``fit_bddn`` on a prepared task with the ``[network]`` settings; ``overrides`` go to
    ``fit_bddn`` (e.g. ``kl_weight``, ``lr``) for experiments beyond the task file."""
    net, first = task.network, prepared.regions[0]
    config = BDDNConfig(
        n_features=first.features.shape[2] - net.elapsed_input, in_channels=first.images.shape[1],
        seq_len=net.seq_len, image_size=net.image_size, gru_hidden=net.gru_hidden, cnn_channels=net.cnn_channels,
        dropout=net.dropout, elapsed_input=net.elapsed_input,
    )
    kwargs = dict(
        region_weights=prepared.weights, alpha=net.alpha, iterations=net.iterations, batch_size=net.batch_size,
        lr=net.learning_rate, seed=task.seed, variant=task.variant.name, config=config, progress=progress,
    )
    return fit_bddn(prepared.regions, prepared.target, **{**kwargs, **overrides})


def predict_test_bearing(
    prepared: PreparedTask, task: Task, fitted, *, num_samples: int, progress: bool = True, clock: _Clock | None = None,
    score_test: bool = False,
) -> tuple[np.ndarray, dict, np.ndarray]:
    """Predictive draws (num_samples, n) of the test bearing under ``[network] interval``, the
    interval's record for metrics.json (``probrul.inference.intervals``), and the posterior
    predictive draws before any widening (the same array under "posterior"). ``score_test``:
    the record also scores each held-out training on the test bearing (its RUL must be known)."""
    clock = clock or _Clock()
    samples = fitted.predict(*prepared.test_inputs, num_samples=num_samples, seed=task.seed, progress=progress)
    clock.lap("prediction")
    if task.network.interval == "posterior":
        return samples, {"method": "posterior"}, samples
    interval, truths, draws = held_out_source_interval(prepared, task, num_samples=num_samples, progress=progress,
                                                       score_test=score_test)
    clock.lap("interval calibration")
    if task.network.interval == "conformal":
        if not truths:
            return samples, {**interval, "method": "conformal"}, samples
        cps = fit_conformal(truths, draws, offset_min=CONFORMAL_OFFSET)
        made = np.stack([cps.draws(samples[:, j], samples.shape[0]) for j in range(samples.shape[1])], axis=1)
        record = {"method": "conformal", "held_out": interval["held_out"], "n_calibration": cps.n_calibration,
                  "offset": CONFORMAL_OFFSET, "beta": cps.beta, "sigma_range": list(cps.sigma_range)}
        return np.clip(made, 0.0, 1.0).astype(samples.dtype), record, samples
    return widen(samples, interval["noise_sd"], np.random.default_rng([task.seed, 2])), interval, samples


def score(test: BearingLife, samples: np.ndarray, sources: list[BearingLife]) -> tuple[dict, dict, dict]:
    """(metrics of the draws, the trivial predictors' RMSE and MAE, their predictions) on ``test``."""
    mean_life = mean_source_life(sources)
    trivial_pred = {
        "constant": np.full(len(test.rul), CONSTANT_RUL),
        "mean_life": np.clip(1.0 - elapsed_since_fpt(test, mean_life), 0.0, 1.0),
    }
    trivial = {name: {"rmse": rmse(test.rul, p), "mae": mae(test.rul, p)} for name, p in trivial_pred.items()}
    trivial["constant"]["value"] = CONSTANT_RUL
    trivial["mean_life"]["mean_source_life_min"] = mean_life
    return _scores(test.rul, samples), trivial, trivial_pred


# --------------------------------------------------------------------------- helpers


def announce_calibrations(lives: list[BearingLife], task: Task, cache_dir: Path, *, progress: bool = True) -> list[str]:
    """Say up front (stderr) which calibrations of ``lives`` are not in ``cache_dir`` and about
    how long they take; check the cache is writable if any must run. Returns their names.

    The estimate: updates x particles x ensemble x seconds per simulation, the last from a
    cached calibration's ``seconds_per_update`` where one exists, else measured now on a small
    batch of the simulator (:func:`seconds_per_simulation`).

    Raises:
        OutputError: a calibration must run and the cache folder cannot be written.
    """
    # the key of cached_calibration, which the record (rig, failure criterion, layout) enters
    missing = [life for life in lives if not calibration_path(cache_dir, calibration_name(life.ref), calibration_key(
        task.calibration_of(life.ref), task.priors, life.path, record=task.load_record(life.path))).is_file()]
    if not missing:
        return []
    check_output_dir(cache_dir / "calibration", option="$PROBRUL_CACHE")
    if progress:
        config = task.calibration
        updates = sum(life.calibration_updates for life in missing)
        per_sim, source = seconds_per_simulation(cache_dir, lambda: task.load_record(missing[0].path))
        total = updates * config.particles * config.ensemble * per_sim
        names = ", ".join(f"{life.ref} ({life.calibration_updates} updates)" for life in missing)
        print(f"fit {task.name}: {len(missing)} calibration(s) not cached in {cache_dir / 'calibration'} run first: "
              f"{names}; about {_hours(total)} in all (an estimate: {updates} updates x {config.particles} particles x "
              f"{config.ensemble} ensemble x {per_sim * 1e3:.2g} ms per simulation, {source}); finished ones are "
              "kept, so an interrupted fit resumes", file=sys.stderr, flush=True)
    return [str(life.ref) for life in missing]


def seconds_per_simulation(cache_dir: Path, record) -> tuple[float, str]:
    """(seconds one simulated snapshot of the filter costs, where that number comes from).

    A cached calibration's ``seconds_per_update / (particles x ensemble)`` if there is one,
    else the time of a batch of 32 simulations of the bearing of ``record`` (a record, or a
    function that loads it), measured now.
    """
    for path in sorted((cache_dir / "calibration").glob("*.nc")):
        try:
            import h5py

            with h5py.File(path, "r") as f:
                attrs = f["posterior"].attrs
                spu = float(attrs["seconds_per_update"])
                sims = float(attrs["config_particles"]) * float(attrs["config_ensemble"])
            if np.isfinite(spu) and spu > 0 and sims > 0:
                return spu / sims, f"from the seconds_per_update of {path.name}"
        except Exception:  # noqa: BLE001 - any unreadable cache file just does not inform the estimate
            continue
    record = record() if callable(record) else record
    kwargs = dict(rpm=record.rpm, load_n=record.load_n, location="outer", width_m=np.full(32, 2e-4),
                  depth_m=np.full(32, 5e-6), n_samples=record.h.shape[1], fs_hz=record.fs_hz)
    simulate_batch(record.geometry, **{**kwargs, "width_m": np.full(2, 2e-4), "depth_m": np.full(2, 5e-6)})  # compile
    start = time.perf_counter()
    simulate_batch(record.geometry, **kwargs)
    return (time.perf_counter() - start) / 32, "measured now on 32 simulations; the likelihood adds a little"


def _hours(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def _snapshot_inputs(x: np.ndarray, fs_hz: float, image_size: int, label: str, progress: bool):
    """``snapshot_inputs`` of ``x`` (n, m), ``INPUT_CHUNK`` snapshots at a time behind a progress
    bar: every row is its own snapshot, so the result is that of one call."""
    if len(x) <= INPUT_CHUNK or not progress:
        return snapshot_inputs(x, fs_hz, image_size=image_size)
    features, images = [], []
    with tqdm(total=len(x), desc=label, unit="snapshot", leave=False) as bar:
        for lo in range(0, len(x), INPUT_CHUNK):
            f, v = snapshot_inputs(x[lo:lo + INPUT_CHUNK], fs_hz, image_size=image_size)
            features.append(f)
            images.append(v)
            bar.update(len(f))
    return np.concatenate(features), np.concatenate(images)


def _input_map(sources: list[BearingLife], raw: dict, sim_raw: dict, net: NetworkConfig):
    """The map from a bearing to its network inputs (windows (n, L, F), images (n, C, S, S)), and
    the kept feature names, fitted on ``sources`` only: the ranking and min-max bounds of the
    measured features, those of the simulated ones (if ``sim_raw``), the elapsed clock's scale."""
    scaler = InputScaler.fit([raw[s.ref][0] for s in sources], [raw[s.ref][1] for s in sources], net.n_features)
    sim_scaler = None
    if sim_raw:
        sim_scaler = InputScaler.fit([sim_raw[s.ref][0] for s in sources], [sim_raw[s.ref][1] for s in sources],
                                     net.n_features, columns=scaler.columns)
    life_scale = mean_source_life(sources)

    def inputs(life: BearingLife) -> tuple[np.ndarray, np.ndarray]:
        f, v = scaler.apply(*raw[life.ref])
        images = [v]
        if sim_scaler is not None:
            fs, vs = sim_scaler.apply(*sim_raw[life.ref])
            f = np.concatenate([f, fs], axis=1)
            images.append(vs)
        if net.elapsed_input:  # the last column, as BDDNConfig.elapsed_input expects
            f = np.concatenate([f, elapsed_since_fpt(life, life_scale)[:, None]], axis=1)
        return windows(f, net.seq_len), np.stack(images, axis=1)

    return inputs, scaler.names


def _network_inputs(lives: list[BearingLife], inputs) -> tuple[list, tuple, tuple]:
    """(one ``SourceRegion`` per kept source, the adaptation bearings' inputs concatenated, the
    test bearing's inputs) of ``lives`` under ``inputs`` (:func:`_input_map`)."""
    used = [life for life in lives if life.used]
    regions = [SourceRegion(*inputs(s), s.rul.astype(np.float32)) for s in used if s.role == "source"]
    target = tuple(np.concatenate(parts) for parts in zip(*(inputs(a) for a in used if a.role == "adaptation")))
    return regions, target, inputs(lives[-1])


def mean_source_life(sources: list[BearingLife]) -> float:
    """Mean life after FPT of the source bearings, minutes (FPT to last snapshot)."""
    return float(np.mean([s.t_min[-1] - s.t_min[0] for s in sources]))


def elapsed_since_fpt(life: BearingLife, scale_min: float) -> np.ndarray:
    """Time of each scored snapshot since the bearing's FPT, in units of ``scale_min`` minutes, float32 (n,)."""
    return ((life.t_min - life.t_min[0]) / scale_min).astype(np.float32)


class _Clock:
    """Seconds per stage, summed over repeated laps of the same name, plus the total."""

    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self._laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self._laps[name] = self._laps.get(name, 0.0) + now - self.last
        self.last = now

    @property
    def laps(self) -> dict[str, float]:
        return {**{k: round(v, 3) for k, v in self._laps.items()}, "total": round(time.perf_counter() - self.start, 3)}


def _life(ref: BearingRef, role: str, path: Path, task: Task, min_snapshots: int, keep: int | None = None) -> BearingLife:
    """FPT and the post-FPT snapshots of one bearing, or of its first ``keep`` snapshots (loads
    it, keeps nothing of the signals)."""
    record = task.load_record(path)
    cal = task.calibration
    # a truncated record's calibration is the whole record's, read at the kept snapshots
    updates = len(select_snapshots(record, cal.cadence_s, cal.max_snapshots))
    if keep is not None:
        record = record.head(keep)
    fixed = task.fpt.fixed(ref)
    fpt_min = fixed if fixed is not None else detect_fpt(record, task.fpt.rule).fpt_min
    selected = select_snapshots(record, task.calibration.cadence_s)
    t_min = record.t_s[selected] / 60.0
    positions = np.flatnonzero(t_min >= fpt_min - 1e-9) if fpt_min is not None else np.zeros(0, dtype=np.int64)
    t = t_min[positions]
    span = t[-1] - t[0] if len(t) else 0.0
    rul = (t[-1] - t) / span if span > 0 else np.zeros(len(t))
    note, used = None, True
    if fpt_min is not None:
        cut = f"{len(t)} snapshot(s) from FPT {fpt_min:.1f} min to end of life {record.life_min:.1f} min"
    if fpt_min is None:
        note, used = "the FPT rule never fired (set [fpt] fixed_min or another rule)", False
    elif role == "adaptation" and len(t) < MIN_ADAPTATION:
        note, used = f"{cut}, fewer than {MIN_ADAPTATION}", False
    elif len(t) < min_snapshots:
        note = f"{cut}, fewer than {min_snapshots} (seq_len + 2)"
        if role == "adaptation":
            note += "; kept (unlabelled, any window adapts), but few"
        else:
            used = False
            note += "; scored, but flagged" if role == "test" and len(t) else ""
    elif role == "test" and keep is None and fpt_min > LATE_FPT_FRACTION * record.life_min:
        # (a truncated record's end of life is unknown: the protocol's test bearings are not judged so)
        note, used = (f"{cut}: the FPT falls in the last {1 - LATE_FPT_FRACTION:.0%} of the life, too late to be "
                      "of use (set [fpt] fixed_min or another rule); scored, but flagged"), False
    return BearingLife(
        ref=ref, role=role, path=path, fpt_min=fpt_min, fpt_from="fixed" if fixed is not None else "rule",
        life_min=record.life_min, positions=positions, snapshot_index=selected[positions], t_min=t, rul=rul,
        used=used, note=note, calibration_updates=updates,
    )


def _channel(record, index: np.ndarray) -> np.ndarray:
    return (record.h if CHANNEL == "h" else record.v)[index]


def _simulated(record, idata, life: BearingLife, task: Task, rng: np.random.Generator) -> np.ndarray:
    """(n, n_samples) simulated CHANNEL snapshots of one posterior draw per scored snapshot."""
    states = draw_per_snapshot(posterior_states(idata, life.positions), rng)
    if task.variant.bias is not None:
        states = bias_states(states, first_snapshot_mean(idata), task.variant.bias, record)
    x = simulate_calibrated(record, idata, task.calibration_of(life.ref), states, rng=rng, snr_db=task.variant.snr_db)
    return x[:, 0 if CHANNEL == "h" else 1]


def _scores(truth: np.ndarray, samples: np.ndarray) -> dict:
    mean = samples.mean(axis=0)
    lo, hi = interval_from_samples(samples, LEVEL)
    return {
        "rmse": rmse(truth, mean),
        "mae": mae(truth, mean),
        "picp": picp(truth, lo, hi),
        "interval_level": LEVEL,
        "mean_interval_width": mean_interval_width(lo, hi),
        "crps": float(np.mean(crps_from_samples(samples, truth))),
    }


def held_out_source_interval(
    prepared: PreparedTask, task: Task, *, num_samples: int, progress: bool = True, score_test: bool = False
) -> tuple[dict, list[np.ndarray], list[np.ndarray]]:
    """Hold out each source bearing of ``prepared`` in turn and return the shift noise
    (``[network] interval = "held_out_source"``; the method is told in ``probrul.inference.intervals``).

    Args:
        prepared: a trainable :class:`PreparedTask`.
        task: its task; every training uses its ``[network]`` settings and seed.
        num_samples: predictive draws of each held-out bearing.
        score_test: also score each held-out training on the test bearing ("test_rmse_without":
            how much the prediction leans on that source). Only where the test's RUL is known:
            a truncated record's is not.

    Returns:
        {"method": "held_out_source", "noise_sd": float, "held_out": [{"bearing", "rmse",
        "predictive_sd"[, "test_rmse_without"]}, ...]}; with fewer than two kept source bearings
        nothing can be held out: "noise_sd" is 0.0 and "warning" says why. Then, per held-out
        bearing, its normalised RUL (n_k,) and its predictive draws (num_samples, n_k), for the
        conformal interval.
    """
    sources = prepared.sources
    if len(sources) < 2:
        return {"method": "held_out_source", "noise_sd": 0.0, "held_out": [],
                "warning": f"{len(sources)} kept source bearing(s): none can be held out; intervals are the "
                "posterior's"}, [], []
    truths, draws, rows = [], [], []
    for k, life in enumerate(sources):
        rest, held = prepared.without_source(k, task.network)
        if progress:
            print(f"interval calibration: training without {life.ref}", file=sys.stderr, flush=True)
        fitted = train_prepared(rest, task, progress=progress)
        d = fitted.predict(held.features, held.images, num_samples=num_samples, seed=task.seed)
        truths.append(np.asarray(held.rul, dtype=float))
        draws.append(d)
        rows.append({"bearing": str(life.ref), "rmse": rmse(truths[-1], d.mean(axis=0)),
                     "predictive_sd": float(np.sqrt(np.mean(d.var(axis=0))))})
        if score_test:
            t = fitted.predict(*rest.test_inputs, num_samples=num_samples, seed=task.seed)
            rows[-1]["test_rmse_without"] = rmse(rest.test.rul, t.mean(axis=0))
    return {"method": "held_out_source", "noise_sd": shift_noise_sd(truths, draws), "held_out": rows}, truths, draws
