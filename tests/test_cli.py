"""The command line's flags come from the config dataclasses: one default, stated once."""

import dataclasses

import pytest

from probrul.cli import CALIBRATE_FIELDS, DIAGNOSE_FIELDS, NETWORK_FIELDS, build_parser, main
from probrul.config import CalibrationConfig, NetworkConfig
from probrul.inference.criticism import CriticismConfig


def _subparser(name: str):
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices[name]


def _option(sub, field: str):
    return next(a for a in sub._actions if a.dest == field)


@pytest.mark.parametrize("field", CALIBRATE_FIELDS)
def test_calibrate_flags_state_the_dataclass_default(field):
    option = _option(_subparser("calibrate"), field)
    assert option.option_strings == ["--" + field.replace("_", "-")]
    assert option.default is None  # not given: CalibrationConfig's own default applies
    value = getattr(CalibrationConfig(), field)
    assert f"(default {'none' if value is None else value})" in option.help


def test_diagnose_flags_state_the_criticism_defaults():
    sub = _subparser("diagnose")
    calibration = CriticismConfig().calibration
    for field in DIAGNOSE_FIELDS:
        value = getattr(calibration, field)
        shown = "none" if value is None else value
        assert f"(default {shown})" in _option(sub, field).help
    assert f"(default {CriticismConfig().replicates})" in _option(sub, "replicates").help
    assert f"(default {CriticismConfig().line_replicates})" in _option(sub, "line_replicates").help


def test_given_flags_build_the_config():
    args = build_parser().parse_args(["calibrate", "Bearing1_1", "--particles", "7", "--cadence-s", "30",
                                      "--out", "x.nc"])
    from probrul.cli import given_fields

    config = CalibrationConfig(**given_fields(args, CALIBRATE_FIELDS))
    assert config == dataclasses.replace(CalibrationConfig(), particles=7, cadence_s=30.0)


def test_network_overrides_leave_the_task_file_alone_unless_given():
    args = build_parser().parse_args(["fit", "tasks/F1.toml", "--elapsed-input"])
    from probrul.cli import given_fields

    assert given_fields(args, NETWORK_FIELDS) == {"elapsed_input": True}
    assert set(NETWORK_FIELDS) <= {f.name for f in dataclasses.fields(NetworkConfig)}


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_numbers_exit_2_naming_the_option(value, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "Bearing1_1", "--cadence-s", value, "--out", str(tmp_path / "x.nc")])
    assert exc.value.code == 2
    assert "--cadence-s" in capsys.readouterr().err and not (tmp_path / "x.nc").exists()
