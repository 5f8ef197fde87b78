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


def test_every_protocol_bearing_has_its_truncation_count():
    """The challenge's full test set runs past truncation: each test bearing needs its count."""
    from probrul.inference.phm2012 import PROTOCOL

    assert len(PROTOCOL) == 11 and all(isinstance(given, int) and given > 0 for given, _ in PROTOCOL.values())


@pytest.mark.needs_data
def test_protocol_agrees_with_the_metadata_of_the_shared_files(data_root):
    import json

    from probrul.inference.phm2012 import PROTOCOL

    checked = 0
    for name, (given, actual) in PROTOCOL.items():
        path = data_root / "femto" / f"{name}.npz"
        if not path.is_file():
            continue
        meta = json.loads(str(np.load(path)["meta"]))
        assert (meta["n_snapshots_truncated_test_set"], meta["official_rul_s_at_truncation"]) == (given, actual), name
        checked += 1
    assert checked >= 1
