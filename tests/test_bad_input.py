"""The bad-input corpus (issue 17): every kind of bad input or fault, through the real command line.

Each case runs ``probrul.cli.main`` (a subprocess for Ctrl-C) in a scratch working directory and
requires: exit status 2 (130 for Ctrl-C), one line on stderr that names the file, key or option
and says what to do, no traceback, and nothing written or overwritten (the listing, sizes and
modification times of the working directory are the same before and after).

"Read-only" folders: a folder with mode 0o555, or, where that does not stop this process (root),
a path under /sys, where nobody can create files.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from probrul.bearings import get_bearing
from probrul.cli import main
from probrul.data.record import BearingRecord, write_npz

REPO = Path(__file__).resolve().parents[1]
F1 = str(REPO / "tasks" / "F1.toml")


# --------------------------------------------------------------------------- inputs


def record(name: str = "Bearing1_1", n: int = 60, m: int = 2560, seed: int = 0) -> BearingRecord:
    """A small PRONOSTIA-like record (10 s snapshots)."""
    rng = np.random.default_rng(seed)
    h = (0.3 * rng.standard_normal((n, m))).astype(np.float32)
    return BearingRecord("PRONOSTIA", name, 1800.0, 4000.0, 25600.0, 10.0 * np.arange(n), h, 0.8 * h,
                         get_bearing("femto"), {})


def good_npz(path: Path, name: str = "Bearing1_1") -> Path:
    return write_npz(record(name), path)


def truncated(path: Path, keep: float) -> Path:
    data = good_npz(path).read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    return path


def empty(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"")
    return path


def not_a_zip(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x93NUMPY but not a zip archive\n" * 50)
    return path


def bad_crc(path: Path) -> Path:
    """An uncompressed (stored) .npz with one byte of h flipped: only the CRC can tell."""
    rec = record()
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        np.savez(fh, h=rec.h, v=rec.v, snapshot=np.arange(1, 61, dtype=np.int32), t_s=rec.t_s,
                 meta=np.array(json.dumps({"dataset": "PRONOSTIA", "bearing": "Bearing1_1", "rpm": 1800,
                                           "load_N": 4000, "fs_hz": 25600})))
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("h.npy")
    data = bytearray(path.read_bytes())
    data[info.header_offset + 30 + len(info.filename) + 100 + info.file_size // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


def corrupt_deflate(path: Path) -> Path:
    """A compressed .npz with bytes in the middle of h's deflate stream overwritten."""
    good_npz(path)
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("h.npy")
    data = bytearray(path.read_bytes())
    middle = info.header_offset + 30 + len(info.filename) + info.compress_size // 2
    data[middle:middle + 64] = bytes(64)
    path.write_bytes(bytes(data))
    return path


def write_acc(path: Path, rows: int = 2560, cell: str | None = None) -> None:
    """One native PRONOSTIA acc_XXXXX.csv (hour, minute, second, microsecond, h, v)."""
    lines = [f"9,39,39,{65664 + i},0.{i % 997:03d},-0.{i % 991:03d}" for i in range(rows)]
    if cell is not None:
        lines[rows // 2] = f"9,39,39,0,{cell},0.1"
    path.write_text("\n".join(lines) + "\n")


def pronostia(folder: Path, n: int = 3, **bad) -> Path:
    """A native PRONOSTIA folder of n snapshots; ``bad`` = {file number: how it is broken}."""
    folder.mkdir(parents=True)
    for k in range(1, n + 1):
        path = folder / f"acc_{k:05d}.csv"
        how = bad.get(f"f{k}")
        if how == "empty":
            path.touch()
        elif how == "short":
            write_acc(path, rows=2559)
        elif how == "cut":
            write_acc(path)
            path.write_bytes(path.read_bytes()[:-9])  # the last row loses its last columns
        elif how == "binary":
            path.write_bytes(bytes(range(256)) * 40)
        elif how in ("nan", "text"):
            write_acc(path, cell="nan" if how == "nan" else "abc")
        else:
            write_acc(path)
    return folder


# --------------------------------------------------------------------------- the check


def listing(root: Path) -> dict[str, tuple[int, int]]:
    """{relative path: (size, mtime_ns)} of everything under ``root`` (folders too)."""
    out = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(root))] = (st.st_size if p.is_file() else -1, st.st_mtime_ns)
    return out


def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(err: str, *names: str) -> str:
    assert "Traceback" not in err, err
    lines = [line for line in re.split(r"[\r\n]+", err) if line.strip()]
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("probrul") and ": error: " in line, line
    for name in names:
        assert name in line, (name, line)
    return line


@dataclass
class Case:
    argv: list[str]
    names: tuple[str, ...] = ()  # what the line must name
    fix: str = ""  # a word of the fix the line must give
    setup: dict = field(default_factory=dict)  # relative path -> builder(path)
    env: dict = field(default_factory=dict)


def _ro(tmp_path: Path) -> Path:
    """A folder this process cannot create files in (see the module docstring)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        (ro / "probe").touch()
    except OSError:
        return ro
    (ro / "probe").unlink()
    ro.chmod(0o755)
    ro.rmdir()
    return Path("/sys/probrul-read-only-test")


NPZ_BUILDERS = {
    "truncated-half": (lambda p: truncated(p, 0.5), "truncated or corrupt"),
    "truncated-tail": (lambda p: truncated(p, 0.97), "truncated or corrupt"),
    "empty-npz": (empty, "empty"),
    "not-a-zip": (not_a_zip, "not a zip"),
    "bad-crc": (bad_crc, "CRC"),
    "corrupt-deflate": (corrupt_deflate, "truncated or corrupt"),
}


@pytest.mark.parametrize("command", ["data info", "fpt", "calibrate", "diagnose"])
@pytest.mark.parametrize("kind", list(NPZ_BUILDERS))
def test_broken_npz(kind, command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    build, says = NPZ_BUILDERS[kind]
    bad = build(tmp_path / "Bearing1_1.npz")
    argv = command.split() + [str(bad)]
    if command == "calibrate":
        argv += ["--out", "x.nc"]
    if command == "diagnose":
        argv += ["--out", "diag"]
    before = listing(tmp_path)
    code, out, err = run_cli(argv, capsys)
    assert code == 2, err
    line = assert_one_line_error(err, str(bad))
    assert says in line and ("copy it again" in line or "rewrite" in line), line
    assert listing(tmp_path) == before and out == ""


@pytest.mark.parametrize("command", ["data info Bearing1_2", "fpt Bearing1_2", "data info"])
def test_broken_unrelated_file_in_the_data_root(command, tmp_path, capsys, monkeypatch):
    """A corrupt Bearing1_1.npz beside a good Bearing1_2: the good one is read; a listing of the
    whole root fails naming the corrupt one."""
    root = tmp_path / "data"
    truncated(root / "femto" / "Bearing1_1.npz", 0.5)
    good_npz(root / "femto" / "Bearing1_2.npz", "Bearing1_2")
    not_a_zip(root / "femto" / "notes.npz")
    monkeypatch.setenv("PROBRUL_DATA", str(root))
    monkeypatch.chdir(tmp_path)
    before = listing(tmp_path)
    code, out, err = run_cli(command.split() + ["--json"], capsys)
    if command == "data info":  # the whole root: the first broken file is named
        assert code == 2
        assert_one_line_error(err, str(root / "femto" / "Bearing1_1.npz"), "copy it again")
    else:
        assert code == 0, err
        assert "Traceback" not in err and "Bearing1_2" in out
    assert listing(tmp_path) == before


def test_the_broken_file_asked_for_is_named(tmp_path, capsys, monkeypatch):
    root = tmp_path / "data"
    truncated(root / "femto" / "Bearing1_1.npz", 0.5)
    good_npz(root / "femto" / "Bearing1_2.npz", "Bearing1_2")
    monkeypatch.setenv("PROBRUL_DATA", str(root))
    code, _, err = run_cli(["fpt", "Bearing1_1"], capsys)
    assert code == 2
    assert_one_line_error(err, str(root / "femto" / "Bearing1_1.npz"))


CSV_CASES = {
    # already caught by a load before issue 17 (fpt); data info now catches them too
    "short-file-2559-rows": ({"f1": "short"}, "acc_00001.csv", "2559 rows"),
    "non-numeric-cell": ({"f1": "text"}, "acc_00001.csv", ""),
    "nan-cell": ({"f2": "nan"}, "acc_00002.csv", "NaN"),
    # new
    "empty-file": ({"f2": "empty"}, "acc_00002.csv", "empty"),
    "last-row-cut": ({"f3": "cut"}, "acc_00003.csv", "columns"),
    "binary-file": ({"f2": "binary"}, "acc_00002.csv", ""),  # data info: "binary"; a load: "cannot read it as text"
}


@pytest.mark.parametrize("command", ["data info", "fpt"])
@pytest.mark.parametrize("kind", list(CSV_CASES))
def test_broken_csv_snapshot(kind, command, tmp_path, capsys, monkeypatch):
    bad, name, says = CSV_CASES[kind]
    if command == "data info" and kind == "nan-cell":
        pytest.skip("NaN parses as a number: data info checks the shape, a load checks the values")
    folder = pronostia(tmp_path / "Bearing1_1", **bad)
    monkeypatch.chdir(tmp_path)
    before = listing(tmp_path)
    code, _, err = run_cli(command.split() + [str(folder)], capsys)
    assert code == 2, err
    line = assert_one_line_error(err, name)
    assert says in line
    assert listing(tmp_path) == before


def test_a_thousand_empty_csv_files_are_not_1000_snapshots(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "Bearing1_1"
    folder.mkdir()
    for k in range(1, 1001):
        (folder / f"acc_{k:05d}.csv").touch()
    monkeypatch.chdir(tmp_path)
    start = time.perf_counter()
    code, out, err = run_cli(["data", "info", str(folder)], capsys)
    assert time.perf_counter() - start < 5.0  # the header and shape only: fast
    assert code == 2 and out == ""
    line = assert_one_line_error(err, "acc_00001.csv", "empty (0 bytes)", "1000 of 1000")
    assert "166.7" not in line


XJTU_HEADER = "Horizontal_vibration_signals,Vertical_vibration_signals"


@pytest.mark.parametrize("kind", ["good", "no-header", "cut-last-row", "empty"])
def test_xjtu_snapshot_contents(kind, tmp_path, capsys):
    folder = tmp_path / "35Hz12kN" / "Bearing1_1"
    folder.mkdir(parents=True)
    table = np.column_stack([np.arange(32768) % 7 * 0.01, -np.arange(32768) % 5 * 0.01])
    for minute in (1, 2):
        np.savetxt(folder / f"{minute}.csv", table, fmt="%.3f", delimiter=",", header=XJTU_HEADER, comments="")
    bad = folder / "2.csv"
    if kind == "no-header":
        bad.write_text(bad.read_text().split("\n", 1)[1])
    elif kind == "cut-last-row":
        bad.write_bytes(bad.read_bytes()[:-8])
    elif kind == "empty":
        bad.write_bytes(b"")
    code, out, err = run_cli(["data", "info", str(folder), "--json"], capsys)
    if kind == "good":
        assert code == 0 and json.loads(out)["snapshots"] == 2, err
    else:
        assert code == 2
        assert_one_line_error(err, str(bad), "copy them again")


def test_data_info_reads_contents_of_good_data(tmp_path, capsys):
    folder = pronostia(tmp_path / "Bearing1_1", n=3)
    code, out, err = run_cli(["data", "info", str(folder), "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["snapshots"] == 3


@pytest.mark.parametrize("kind", ["missing-file", "unknown-bearing-id", "bad-override"])
def test_content_cases_that_already_passed(kind, tmp_path, capsys, monkeypatch):
    root = tmp_path / "data"
    good_npz(root / "femto" / "Bearing1_1.npz")
    monkeypatch.setenv("PROBRUL_DATA", str(root))
    monkeypatch.chdir(tmp_path)
    argv, names = {
        "missing-file": (["fpt", "nope.npz"], ("nope.npz", "no such file")),
        "unknown-bearing-id": (["fpt", "Bearing9_9"], ("Bearing9_9", "probrul data info")),
        "bad-override": (["data", "info", "Bearing1_1", "--rpm", "-5"], ("rpm must be a positive number",)),
    }[kind]
    before = listing(tmp_path)
    code, _, err = run_cli(argv, capsys)
    assert code == 2
    assert_one_line_error(err, *names)
    assert listing(tmp_path) == before


# --------------------------------------------------------------------------- outputs


OUT_CASES = {
    "simulate-read-only": (["simulate", "--out", "{ro}/x.npz"], "--out"),
    "simulate-life-read-only": (["simulate", "--life", "--defect", "outer", "--out", "{ro}/x.npz"], "--out"),
    "simulate-out-is-a-folder": (["simulate", "--out", "{tmp}/folder"], "is a folder"),
    "simulate-out-under-a-file": (["simulate", "--out", "{tmp}/afile/x.npz"], "is a file"),
    "fpt-report-read-only": (["fpt", "{npz}", "--report", "{ro}/fpt.md"], "--report"),
    "calibrate-read-only": (["calibrate", "{npz}", "--out", "{ro}/x.nc"], "--out"),
    "calibrate-out-is-a-folder": (["calibrate", "{npz}", "--out", "{tmp}/folder"], "is a folder"),
    "calibration-report-read-only": (["calibration-report", "{tmp}/none.nc", "--out", "{ro}/r.md"], "--out"),
    "fit-read-only": (["fit", F1, "--out", "{ro}/F1"], "--out"),
    "fit-out-is-a-file": (["fit", F1, "--out", "{tmp}/afile"], "is a file, not a folder"),
    "diagnose-out-is-a-file": (["diagnose", "{npz}", "--out", "{tmp}/afile"], "is a file"),
    "results-read-only": (["results", F1, "--out", "{ro}/results.md"], "--out"),
    "results-runs-is-a-file": (["results", F1, "--runs", "{tmp}/afile", "--out", "{tmp}/r.md"], "--runs"),
    "phm2012-read-only": (["phm2012", "--out", "{ro}/phm.md"], "--out"),
}


@pytest.mark.parametrize("kind", list(OUT_CASES))
def test_unwritable_output_fails_before_any_work(kind, tmp_path, capsys, monkeypatch):
    argv, says = OUT_CASES[kind]
    ro = _ro(tmp_path)
    npz = good_npz(tmp_path / "Bearing1_1.npz")
    (tmp_path / "afile").write_text("keep me\n")
    (tmp_path / "folder").mkdir()
    argv = [a.format(ro=ro, tmp=tmp_path, npz=npz) for a in argv]
    monkeypatch.chdir(tmp_path)
    before = listing(tmp_path)
    start = time.perf_counter()
    code, out, err = run_cli(argv, capsys)
    elapsed = time.perf_counter() - start
    assert code == 2, err
    line = assert_one_line_error(err, says)
    assert any(ch in line for ch in ("name a", "move the file", "name another")), line  # the fix
    assert listing(tmp_path) == before and (tmp_path / "afile").read_text() == "keep me\n"
    assert elapsed < 5.0, f"{kind}: {elapsed:.1f} s before failing"


@pytest.mark.slow
def test_fit_with_a_bad_out_fails_in_under_5_s_from_a_fresh_process(tmp_path):
    """From a fresh interpreter; beyond what importing the command line costs on this machine
    now (torch, pyro, scipy: 3 s on a quiet machine, 8 s and more on 2 shared cores)."""
    (tmp_path / "afile").write_text("x")
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import probrul.cli"], check=True, cwd=tmp_path, timeout=120)
    baseline = time.perf_counter() - start
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "probrul.cli", "fit", F1, "--out", str(tmp_path / "afile")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    elapsed = time.perf_counter() - start
    assert proc.returncode == 2
    assert_one_line_error(proc.stderr, "--out", str(tmp_path / "afile"))
    assert elapsed - baseline < 5.0, f"{elapsed:.1f} s, of which {baseline:.1f} s importing"


# --------------------------------------------------------------------------- sizes and options


@pytest.mark.parametrize("argv, names", [
    (["simulate", "--duration-s", "1e6", "--out", "{tmp}/existing.npz"], ("--duration-s", "would need about", "GB")),
    (["simulate", "--life", "--defect", "outer", "--minutes", "1e9", "--cadence-s", "1", "--out", "{tmp}/x.npz"],
     ("--minutes", "would need about", "GB", "--cadence-s")),
    (["calibrate", "{tmp}/existing.npz", "--particles", "100000000", "--out", "{tmp}/x.nc"],
     ("--particles 100000000", "would need about", "GB")),
], ids=["simulate-1e6-s", "life-1e9-min", "calibrate-1e8-particles"])
def test_runs_too_big_for_memory_are_refused_before_allocating(argv, names, tmp_path, capsys, monkeypatch):
    existing = good_npz(tmp_path / "existing.npz")
    monkeypatch.chdir(tmp_path)
    before = listing(tmp_path)
    start = time.perf_counter()
    code, _, err = run_cli([a.format(tmp=tmp_path) for a in argv], capsys)
    assert time.perf_counter() - start < 5.0
    assert code == 2
    assert_one_line_error(err, *names)
    assert listing(tmp_path) == before and existing.is_file()


@pytest.mark.parametrize("argv, names", [
    (["calibrate", "Bearing1_1", "--cadence-s", "nan", "--out", "x.nc"], ("--cadence-s", "finite", "--help")),
    (["simulate", "--duration-s", "inf", "--out", "x.npz"], ("--duration-s", "finite")),
    (["fit", F1, "--iterations", "many"], ("--iterations", "invalid int")),
    (["data", "info", "--bogus"], ("--bogus", "--help")),
    (["fit", "nope.toml"], ("nope.toml", "looked in", str(REPO / "nope.toml"))),
    (["phm2012", "--task", "nope.toml"], ("--task nope.toml", "looked in")),
    (["simulate", "--effect", "slip=0.1", "--out", "x.npz"], ("--effect", "--life")),
], ids=["nan-cadence", "inf-duration", "non-integer", "unknown-option", "missing-task", "missing-template",
        "effect-without-life"])
def test_bad_options_are_one_line(argv, names, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(argv, capsys)
    assert code == 2
    assert_one_line_error(err, *names)
    assert list(tmp_path.iterdir()) == []


def test_shipped_template_is_found_from_any_directory(tmp_path, monkeypatch):
    from probrul.pipeline.paths import shipped_path

    monkeypatch.chdir(tmp_path)
    assert shipped_path("tasks/protocols/PHM2012.toml") == REPO / "tasks" / "protocols" / "PHM2012.toml"


def test_the_cache_has_one_home(tmp_path, monkeypatch):
    from probrul.pipeline.paths import default_cache_dir

    monkeypatch.setenv("PROBRUL_CACHE", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("PROBRUL_CACHE")
    home = default_cache_dir()
    monkeypatch.chdir(tmp_path)
    assert default_cache_dir() == home and home.is_absolute() and home.name == "probrul"


# --------------------------------------------------------------------------- faults mid-run


@pytest.mark.parametrize("fault, code, names", [
    (KeyboardInterrupt(), 130, ("interrupted", "calibrations", "run the same command again")),
    (MemoryError(), 2, ("out of memory",)),
    (OSError(28, "No space left on device", "out/F1/predictions.nc"), 2,
     ("out/F1/predictions.nc", "No space left on device")),
], ids=["ctrl-c", "memory", "disk-full"])
def test_faults_in_a_fit_are_one_line(fault, code, names, tmp_path, capsys, monkeypatch):
    import probrul.pipeline.fit as fit

    def broken(*args, **kwargs):
        raise fault

    monkeypatch.setattr(fit, "fit_task", broken)
    monkeypatch.setenv("PROBRUL_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    got, _, err = run_cli(["fit", F1, "--out", str(tmp_path / "F1")], capsys)
    assert got == code
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and all(n in lines[0] for n in names), err
    if code == 130:
        assert str(tmp_path / "cache" / "calibration") in lines[0]


@pytest.mark.slow
def test_ctrl_c_keeps_the_checkpoint_and_says_how_to_resume(tmp_path):
    """SIGINT to a running `probrul calibrate`: exit 130, one line naming the checkpoint kept."""
    from probrul.pipeline.simulate import simulate_life

    life = write_npz(simulate_life(minutes=90, cadence_s=60, defect="outer", seed=0, progress=False,
                                   fixed={"initial_width_um": 50.0, "initial_depth_um": 5.0, "width_rate": [2.0, 6.0],
                                          "depth_rate": [1.0, 4.0]}), tmp_path / "life.npz")
    out = tmp_path / "life.nc"
    checkpoint = Path(f"{out}.ckpt")
    proc = subprocess.Popen(
        [sys.executable, "-m", "probrul.cli", "calibrate", str(life), "--particles", "40", "--ensemble", "3",
         "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        # A job started in the background (`cmd &`, nohup) inherits SIGINT ignored, and Python
        # then installs no KeyboardInterrupt handler: give the child the default, as a terminal would.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 120
        while not checkpoint.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert checkpoint.exists() and proc.poll() is None, "the calibration ended before it could be interrupted"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = [line for line in re.split(r"[\r\n]+", err) if line.startswith("probrul")]
    assert len(lines) == 1 and lines[0].startswith("probrul: interrupted; kept"), err
    assert str(checkpoint) in lines[0] and "resume" in lines[0]
    assert checkpoint.is_file() and not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["life.nc.ckpt", "life.npz"]  # no temp file left
