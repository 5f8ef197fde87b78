"""The calibrate story: one implementation, and a cache key that follows settings, data and code."""

import dataclasses
import shutil
from pathlib import Path

import probrul
from probrul.config import CalibrationConfig
from probrul.pipeline.calibrate import CALIBRATION_ENTRY, _import_closure, calibration_key, source_fingerprint

PACKAGE = Path(probrul.__file__).parent


def test_cache_key_follows_settings_priors_and_data(tmp_path):
    data = tmp_path / "b.npz"
    data.write_bytes(b"one")
    cfg = CalibrationConfig(particles=8)
    key = calibration_key(cfg, {}, data)
    assert key == calibration_key(cfg, {}, data) and len(key) == 16
    assert key != calibration_key(dataclasses.replace(cfg, particles=9), {}, data)
    assert key != calibration_key(cfg, {"width_rate": {"dist": "LogNormal", "loc": 3.0, "scale": 0.5}}, data)
    data.write_bytes(b"two")
    assert key != calibration_key(cfg, {}, data)



def test_cache_key_changes_when_the_code_that_calibrates_changes(tmp_path):
    """An edited copy of the package: an edit to the likelihood (on the calibration's import path)
    changes the key; an edit to training or to a report (not on it) does not."""
    data = tmp_path / "b.npz"
    data.write_bytes(b"one")
    copy = tmp_path / "probrul"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    cfg = CalibrationConfig(particles=8)
    key = calibration_key(cfg, {}, data, source_root=copy)
    assert key == calibration_key(cfg, {}, data, source_root=PACKAGE)  # the copy is the installed code

    def edit(relative: str) -> str:
        path = copy / relative
        path.write_text(path.read_text() + "\n# an edit\n")
        return calibration_key(cfg, {}, data, source_root=copy)

    assert edit("inference/train.py") == key
    assert edit("reports/results.py") == key
    moved = edit("models/likelihood.py")
    assert moved != key
    assert edit("models/dynamics.py") not in (key, moved)  # reached through likelihood and extensions


def test_import_closure_follows_lazy_and_package_imports():
    files = {p.relative_to(PACKAGE).as_posix() for p in _import_closure(CALIBRATION_ENTRY, PACKAGE)}
    assert {"inference/calibrate.py", "inference/smc.py", "models/dynamics.py", "models/likelihood.py",
            "config/calibration.py", "__init__.py", "inference/__init__.py"} <= files
    # config.calibration imports the model registries inside a function: they count
    assert "models/extensions.py" in files
    assert not {"inference/train.py", "pipeline/fit.py", "cli.py"} & files
    assert len(source_fingerprint(CALIBRATION_ENTRY)) == 64
