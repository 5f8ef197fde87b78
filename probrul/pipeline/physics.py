"""The physics prognosis of one bearing (``probrul predict --method physics``): its calibration,
read at "now", run forward by ``probrul.inference.physics_rul``.

::

    the bearing's whole record ──cached_calibration (the task's [calibration], the cache `fit` and
        `probrul calibrate --task` fill)──> filtering posterior at every calibrated snapshot
    its observation model (noise, rig) ──failure_response──> peak (g) over the damage grid
    at now: the posterior at the last calibrated snapshot read by now ──passage_times──> Passage
        (when each path passes every threshold of the grid)
    as a source: its filtered simulated peak at its end of life ──end_peak_g──> one criterion

The filter is causal, so the whole record's calibration read at now is the calibration of the
record up to now (the convention of ``probrul.pipeline.fit``): nothing after now enters a
prediction. :class:`PhysicsPrognosis` keeps one bearing's calibration and grid, so predicting at
every snapshot (leave-one-bearing-out) costs one forward run for all of them, whatever sources
then set the criterion (``probrul.pipeline.prognosis.PredictorPool.physics``).
"""

from __future__ import annotations

import os

import numpy as np

from probrul.config import BearingRef, Task
from probrul.errors import ConfigError
from probrul.inference.calibrate import calibration_likelihood, damage_model_kwargs
from probrul.inference.physics_rul import (END_WINDOW_MIN, Passage, end_of_life_peak_g, failure_response, filtered_peak_g,
                                          passage_times, posterior_state)
from probrul.models.damage import DamageStateModel
from probrul.pipeline.calibrate import cached_calibration, calibration_name

#: How far a path is simulated (min) before it counts as censored: past the longest lives of
#: PRONOSTIA (467 min) and of XJTU-SY (about 2500 min) with room to spare.
HORIZON_MIN = 3000.0


class PhysicsPrognosis:
    """One bearing's calibration and failure response, to predict its RUL at any time.

    Args:
        task: its [calibration], [priors] and rig; ``path`` the bearing's data.
        cache_dir: where calibrations are cached (made there if missing).
        horizon_min: :data:`HORIZON_MIN` by default.

    Raises:
        ConfigError: the task's calibration model is not "base" (an extension's states have no
            forward law here).
    """

    def __init__(self, task: Task, ref: BearingRef, path: str | os.PathLike, *, cache_dir: str | os.PathLike,
                 progress: bool = True, horizon_min: float = HORIZON_MIN):
        config = task.calibration_of(ref)
        if config.model != "base":
            raise ConfigError(f"{task.path}: physics RUL runs the base damage model forward; [calibration] model is "
                              f"{config.model!r} (set it to \"base\")")
        record = task.load_record(path)
        run = cached_calibration(record, path, config, cache_dir=cache_dir, name=calibration_name(ref),
                                 priors=dict(task.priors), progress=progress)
        self.idata = run.idata
        self.ref = ref
        self.times_min = np.asarray(self.idata.posterior["time_min"].values, dtype=float)
        self.snapshot_min = record.snapshot_interval_s / 60.0
        self.dt_min = config.cadence_s / 60.0
        self.horizon_min = float(horizon_min)
        self.seed = config.seed
        self.damage = DamageStateModel(dict(task.priors), **damage_model_kwargs(config, record.geometry))
        simulator = calibration_likelihood(record, self.idata, config)
        self.response = failure_response(simulator.simulate, (self.damage.max_um["width"], self.damage.max_um["depth"]))

    def index_at(self, now_min: float) -> int:
        """The last calibrated snapshot read by ``now_min`` (one whose end is at or before it).

        Raises:
            ConfigError: none is (now before the first calibrated snapshot's end).
        """
        k = int(np.searchsorted(self.times_min + self.snapshot_min, now_min + 1e-9, side="right")) - 1
        if k < 0:
            raise ConfigError(f"{self.ref}: no calibrated snapshot ends by {now_min:g} min")
        return k

    def end_peak_g(self) -> float:
        """This bearing as a source: its filtered simulated peak (g) at its end of life."""
        last = np.flatnonzero(self.times_min >= self.times_min[-1] - END_WINDOW_MIN)  # all it reads
        return end_of_life_peak_g(filtered_peak_g(self.idata, self.response, last), self.times_min[last])

    def passages(self, now_min, num_samples: int) -> list[Passage]:
        """Forward paths at each time of ``now_min`` (min, scalar or (P,)), one run for all:
        ``num_samples`` per time, their passage times counted from that time.

        A posterior read at snapshot t (start t, read by t + dt) is ``now - t`` min old, so that
        much of each path's passage has already gone by.
        """
        nows = np.atleast_1d(np.asarray(now_min, dtype=float))
        index = [self.index_at(t) for t in nows]
        states = [posterior_state(self.idata, k) for k in index]
        n = len(states[0]["width_um"])
        pick = np.arange(num_samples) % n
        batch = {name: np.concatenate([s[name][pick] for s in states]) for name in states[0]}
        run = passage_times(batch, self.damage, self.response, dt_min=self.dt_min,
                            horizon_min=self.horizon_min + float(nows.max() - self.times_min[min(index)]),
                            seed=self.seed)
        out = []
        for j, (t, k) in enumerate(zip(nows, index)):
            rows = slice(j * num_samples, (j + 1) * num_samples)
            part = Passage(run.thresholds_g, run.crossing_min[rows], run.caps_min[rows], self.horizon_min)
            out.append(part.aged(t - self.times_min[k]))  # NaN (not passed) stays NaN: censored
        return out
