import numpy as np
import pytest

from probrul.bearings import get_bearing
from probrul.data.fpt import FptRule
from probrul.data.record import BearingRecord
from probrul.inference.phm2012 import RECENT_SNAPSHOTS, rms_rise


def _record(amplitude: np.ndarray) -> BearingRecord:
    """White noise of RMS ``amplitude`` (n_snapshots,) on h, unit RMS on v."""
    noise = np.random.default_rng(0).standard_normal((amplitude.size, 2560))
    noise /= np.sqrt(np.mean(noise**2, axis=1, keepdims=True))
    return BearingRecord(dataset="PRONOSTIA", bearing="Bearing1_3", rpm=1800.0, load_n=4000.0, fs_hz=25600.0,
                         t_s=10.0 * np.arange(amplitude.size), h=(noise * amplitude[:, None]).astype(np.float32),
                         v=noise.astype(np.float32), geometry=get_bearing("femto"))


def test_rms_rise_compares_the_last_given_snapshots_with_the_healthy_baseline():
    """RMS tripled over the last RECENT_SNAPSHOTS of 400 given: 3 on h, 1 on v (flat); snapshots
    after the given ones (RMS 10) change nothing; a flat given record gives 1."""
    amplitude = np.ones(500)
    amplitude[400 - RECENT_SNAPSHOTS : 400] = 3.0
    amplitude[400:] = 10.0
    record = _record(amplitude)
    assert rms_rise(record, 400, FptRule()) == pytest.approx(3.0, rel=1e-3)
    assert rms_rise(record, 400, FptRule(channel="v")) == pytest.approx(1.0, rel=1e-3)
    assert rms_rise(record, 400 - RECENT_SNAPSHOTS, FptRule()) == pytest.approx(1.0, rel=1e-3)
