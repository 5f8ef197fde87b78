"""probrul's command line: parse arguments, call one library function, print, exit.

Every ``ProbrulError`` becomes one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys

from probrul.errors import ProbrulError

INTERVAL_HELP = "override [network] interval: posterior, or held_out_source (widened by held-out source error)"
EPILOG_DATA = """examples:
  probrul data info ../shared/data/femto
  probrul data info ../shared/data/femto/Bearing1_1.npz --json
  probrul data info /data/Learning_set/Bearing1_1          # native PRONOSTIA CSV folder
  probrul data info /data/XJTU-SY/35Hz12kN/Bearing1_1     # native XJTU-SY folder
"""

EPILOG_FPT = """examples:
  probrul fpt ../shared/data/femto/Bearing1_1.npz
  probrul fpt ../shared/data/femto --json
  probrul fpt ../shared/data/femto --report reports/fpt.md   # table vs the paper + PNGs
"""

EPILOG_SIMULATE = """examples:
  probrul simulate --bearing femto --defect outer --stage spall --width-mm 1.0 --depth-um 20 \\
      --duration-s 1.0 --seed 0 --out out/outer_spall.npz
  probrul simulate --bearing xjtu --rpm 2100 --load-n 12000 --defect inner --stage crack \\
      --width-mm 0.15 --depth-um 5 --out out/inner_crack.npz
  probrul data info out/outer_spall.npz
  probrul simulate --life --minutes 240 --cadence-s 60 --defect outer --initial-width-um 50 \
      --initial-depth-um 5 --width-rate 20 60 --depth-rate 10 40 --noise-g 0.4 --seed 1 \
      --out out/life.npz
  probrul simulate --life --defect outer --minutes 34 --initial-width-um 150 --initial-depth-um 13 \
      --width-rate 20 20 --depth-rate 15 15 --effect slip=0.03 --effect extra_resonance=3000,0.02 \
      --seed 2 --out out/hidden.npz                       # measured-like data the base model lacks

--effect NAME=VALUE (with --life, repeatable; comma-separated numbers; the same code paths as the
model extensions of `probrul diagnose`, with their sites fixed):
  slip=S[,J]              rolling-element slip ratio S in [0, 0.5): cage speed x (1 - S); J: sd of
                          a per-snapshot random speed deviation (default 0)
  inner_race=1            the defect on the inner race instead of the outer (0: no effect)
  extra_resonance=F,Z     a housing mode at F Hz (>= 100) with damping ratio Z in (0, 0.5) between
                          the structure and the sensor
  growth_change=TAU,K     the eq. 14 growth rates multiply by K (> 0) from minute TAU on
"""

EPILOG_CALIBRATE = """examples:
  probrul calibrate Bearing1_4 --cadence-s 60 --particles 100 --ensemble 5 --seed 0 \
      --out out/Bearing1_4.nc
  probrul calibrate out/life.npz --particles 50 --ensemble 3 --out out/life.nc --json
  python -c "import arviz as az; print(az.summary(az.from_netcdf('out/Bearing1_4.nc')))"

An interrupted run resumes from OUT.ckpt (written after every snapshot, removed on success).
"""

EPILOG_RESULTS = """examples:
  probrul results tasks/F*.toml --seeds 0 1 2                  # the whole grid -> reports/results.md
  probrul results tasks/F3.toml --variants full,V1 --seeds 0 --iterations 300
  probrul results tasks/F*.toml --no-fit                      # tabulate what RUNS holds

A fit whose RUNS/<task>/<variant>/seed<k>/metrics.json exists with the same variant, seed and
iterations is read, not rerun, so an interrupted grid resumes; the report names the cells not run.
"""

EPILOG_PHM2012 = """examples:
  probrul phm2012                                   # reports/phm2012.md, settings of tasks/protocols/PHM2012.toml
  probrul phm2012 --variant V1 --iterations 300 --out out/phm2012-V1.md --json

Each protocol test bearing in the data is cut at its truncation point (shared/phm2012-protocol.md);
the learning bearings of its condition train the network, its own truncated record adapts it.
"""

EPILOG_FIT = """examples:
  probrul fit tasks/F1.toml                          # writes out/F1/{predictions.nc,metrics.json,rul.png}
  probrul fit tasks/F1.toml --variant V1 --seed 1 --out out/F1-V1-s1 --json
  PROBRUL_CACHE=/data/cache probrul fit tasks/F5.toml   # calibrations cached there (default out/cache)

A second fit of the same bearings and [calibration] settings reads the cached calibrations; a
task whose test bearing has too few snapshots after FPT is flagged "degenerate" in metrics.json.
"""


EPILOG_DIAGNOSE = """examples:
  probrul diagnose out/hidden.npz --out out/diagnose --max-snapshots 35 --particles 50 --noise-g 0.4 0.4
  probrul diagnose Bearing1_1 --out reports/criticism --json reports/criticism/Bearing1_1.json

Calibrates the base model and each extension (slip, inner_race, extra_resonance, growth_change)
on the same summaries, runs the predictive checks (Benjamini-Hochberg) and names the cause:
the extension with the largest held-out log predictive gain (> 2 SE) that fails no check,
`none` (no misfit) or `unexplained`. Writes DIR/<bearing>.md, DIR/<bearing>/*.png and the JSON.
"""

_DEFAULT_WINDOW = 2560  # samples kept per XJTU-SY file (probrul.data.readers.DEFAULT_WINDOW)


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "path",
        nargs="?",
        default=None,
        help="a bearing (.npz, PRONOSTIA or XJTU-SY folder) or a folder of bearings; "
        "default: $PROBRUL_DATA, else ../shared/data beside the repository",
    )
    p.add_argument("--data", dest="data_flag", default=None, help="same as PATH")
    p.add_argument("--rpm", type=float, default=None, help="override the shaft speed (rev/min)")
    p.add_argument("--load-n", type=float, default=None, help="override the radial load (N)")
    p.add_argument(
        "--window",
        type=int,
        default=_DEFAULT_WINDOW,
        help="XJTU-SY: samples kept from each 32768-sample file (default 2560)",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="probrul",
        description="Physics-informed probabilistic RUL prediction of rolling bearings.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    data = sub.add_parser("data", help="inspect measured or simulated bearing data")
    data_sub = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    info = data_sub.add_parser(
        "info",
        help="bearing, condition, snapshots, life and fs of each bearing",
        epilog=EPILOG_DATA,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_data_args(info)
    info.set_defaults(handler=_cmd_data_info)

    fpt = sub.add_parser(
        "fpt",
        help="first prediction time from kurtosis",
        epilog=EPILOG_FPT,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_data_args(fpt)
    fpt.add_argument(
        "--report",
        default=None,
        metavar="OUT.md",
        help="also write a markdown report (vs the paper's Table I) and kurtosis PNGs beside it",
    )
    fpt.set_defaults(handler=_cmd_fpt)

    sim = sub.add_parser(
        "simulate",
        help="simulate vibration of a (damaged) bearing with the 5-DOF model",
        epilog=EPILOG_SIMULATE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sim.add_argument("--bearing", choices=["femto", "xjtu"], default="femto")
    sim.add_argument("--rpm", type=float, default=None, help="default: the bearing's condition 1")
    sim.add_argument("--load-n", type=float, default=None, help="default: the bearing's condition 1")
    sim.add_argument("--defect", choices=["none", "outer", "inner"], default="none")
    sim.add_argument("--stage", choices=["crack", "spall"], default="spall")
    sim.add_argument("--width-mm", type=float, default=0.0, help="circumferential defect width (mm)")
    sim.add_argument("--depth-um", type=float, default=0.0, help="defect depth (um)")
    sim.add_argument("--duration-s", type=float, default=0.1, help="length of the signal (s)")
    sim.add_argument("--noise-g", type=float, default=None, help="white measurement noise, std in g "
                     "(default 0, or 0.4 with --life, about PRONOSTIA's healthy level)")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--out", required=True, help="output .npz in the shared data layout")
    life = sim.add_argument_group("run to failure (--life): a damage trajectory of eq. 14, one snapshot per cadence")
    life.add_argument("--life", action="store_true", help="simulate a whole life instead of one signal")
    life.add_argument("--minutes", type=float, default=240.0, help="length of the life (min)")
    life.add_argument("--cadence-s", type=float, default=60.0, help="time between snapshots (s)")
    life.add_argument("--initial-width-um", type=float, default=None, help="fix the initial width (else prior)")
    life.add_argument("--initial-depth-um", type=float, default=None, help="fix the initial depth (else prior)")
    life.add_argument("--width-rate", type=float, nargs=2, default=None, metavar=("CRACK", "SPALL"),
                      help="fix the width growth rates (um/min at 1 mm)")
    life.add_argument("--effect", action="append", default=[], metavar="NAME=VALUE",
                      help="hide an effect the base model lacks (repeatable; syntax below)")
    life.add_argument("--depth-rate", type=float, nargs=2, default=None, metavar=("CRACK", "SPALL"),
                      help="fix the depth growth rates (um/min at 1 mm)")
    sim.set_defaults(handler=_cmd_simulate)

    cal = sub.add_parser(
        "calibrate",
        help="track a bearing's damage state with the particle filter (eqs. 14-16, Algorithm 1)",
        epilog=EPILOG_CALIBRATE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_data_args(cal)
    cal.add_argument("--cadence-s", type=float, default=60.0, help="time between calibrated snapshots (s)")
    cal.add_argument("--particles", type=int, default=100)
    cal.add_argument("--ensemble", type=int, default=5, help="reference models T of eq. 16")
    cal.add_argument("--seed", type=int, default=0)
    cal.add_argument("--summary-set", default="rms_kurtosis", help="rms_kurtosis or full")
    cal.add_argument("--likelihood", default="summaries", choices=["summaries", "correlation"],
                     help="summaries (eqs. 15-16) or Algorithm 1's raw-signal correlation")
    cal.add_argument("--location", default="outer", choices=["outer", "inner"], help="defect race")
    cal.add_argument("--ess-threshold", type=float, default=0.5)
    cal.add_argument("--max-snapshots", type=int, default=None, help="stop after this many updates")
    cal.add_argument("--model", default="base",
                     help="base, or an extension: slip, inner_race, extra_resonance, growth_change")
    cal.add_argument("--out", required=True, help="output netCDF (ArviZ InferenceData)")
    cal.set_defaults(handler=_cmd_calibrate)

    diag = sub.add_parser(
        "diagnose",
        help="model criticism: predictive checks of the base model and a search over extensions",
        epilog=EPILOG_DIAGNOSE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    diag.add_argument("path", nargs="?", default=None, help="a bearing (.npz, PRONOSTIA or XJTU-SY folder)")
    diag.add_argument("--data", dest="data_flag", default=None, help="same as PATH")
    diag.add_argument("--rpm", type=float, default=None, help="override the shaft speed (rev/min)")
    diag.add_argument("--load-n", type=float, default=None, help="override the radial load (N)")
    diag.add_argument("--window", type=int, default=_DEFAULT_WINDOW, help="XJTU-SY: samples kept per file")
    diag.add_argument("--out", default="out/diagnose", metavar="DIR", help="report folder (default out/diagnose)")
    diag.add_argument("--json", default=None, metavar="FILE", help="JSON result (default DIR/<bearing>.json)")
    diag.add_argument("--particles", type=int, default=100)
    diag.add_argument("--ensemble", type=int, default=2, help="members per particle (noise draws, eq. 16)")
    diag.add_argument("--cadence-s", type=float, default=60.0, help="time between calibrated snapshots (s)")
    diag.add_argument("--max-snapshots", type=int, default=None, help="use only the first K snapshots")
    diag.add_argument("--seed", type=int, default=0)
    diag.add_argument("--noise-g", type=float, nargs=2, default=None, metavar=("H", "V"),
                      help="known measurement noise std (g); default: RMS of the baseline snapshots")
    diag.add_argument("--extensions", default=None, help="comma-separated candidates (default all)")
    diag.add_argument("--replicates", type=int, default=4000, help="replicated data sets per model")
    diag.add_argument("--alpha", type=float, default=0.05, help="Benjamini-Hochberg false discovery rate")
    diag.set_defaults(handler=_cmd_diagnose)

    rep = sub.add_parser(
        "calibration-report",
        help="measured vs calibrated-simulation RMS of calibration netCDFs (Figs. 8-9)",
        epilog="example:\n  probrul calibration-report out/calibration/Bearing1_*.nc --out reports/calibration/README.md",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    rep.add_argument("runs", nargs="+", help="netCDF files written by probrul calibrate")
    rep.add_argument("--data", default=None, help="data root holding the bearings (default as for PATH)")
    rep.add_argument("--out", required=True, help="markdown report; PNGs go beside it")
    rep.add_argument("--command", default=None, help="the commands that made the runs, quoted in the report")
    rep.add_argument("--json", action="store_true", help="print the scores as JSON")
    rep.set_defaults(handler=_cmd_calibration_report)

    fit = sub.add_parser(
        "fit",
        help="fit and score one RUL-transfer task (a task TOML, docs/tasks.md)",
        epilog=EPILOG_FIT,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    fit.add_argument("task", help="task TOML file, e.g. tasks/F1.toml")
    fit.add_argument("--out", default=None, help="output folder (default out/<task name>)")
    fit.add_argument("--seed", type=int, default=None, help="training seed (default the file's; calibration keeps its own)")
    fit.add_argument("--variant", default=None, help="override [variant] name: full, V1..V6, dann, mmd")
    fit.add_argument("--iterations", type=int, default=None, help="override [network] iterations")
    _add_network_overrides(fit)
    fit.add_argument("--json", action="store_true", help="print the metrics row as JSON")
    fit.set_defaults(handler=_cmd_fit)

    res = sub.add_parser(
        "results",
        help="fit tasks over variants and seeds and write the results table (reports/results.md)",
        epilog=EPILOG_RESULTS,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    res.add_argument("tasks", nargs="+", help="task TOML files, e.g. tasks/F*.toml")
    res.add_argument("--variants", default="full,V1,V2,V3,V4,V5,V6,dann,mmd", help="comma-separated variant names")
    res.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (default 0 1 2)")
    res.add_argument("--iterations", type=int, default=None, help="override [network] iterations of every fit")
    _add_network_overrides(res)
    res.add_argument("--runs", default="out/results", help="one folder per fit: RUNS/<task>/<variant>/seed<k>")
    res.add_argument("--out", default="reports/results.md", help="the markdown table")
    res.add_argument("--no-fit", action="store_true", help="only tabulate the fits already in RUNS")
    res.set_defaults(handler=_cmd_results)

    phm = sub.add_parser(
        "phm2012",
        help="predict the RUL of every PHM 2012 test bearing at its truncation point and score it",
        epilog=EPILOG_PHM2012,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    phm.add_argument("--task", default="tasks/protocols/PHM2012.toml", help="settings template (default tasks/protocols/PHM2012.toml)")
    phm.add_argument("--variant", default=None, help="override [variant] name: full, V1..V6, dann, mmd")
    phm.add_argument("--seed", type=int, default=None, help="training seed")
    phm.add_argument("--iterations", type=int, default=None, help="override [network] iterations")
    _add_network_overrides(phm)
    phm.add_argument("--out", default="reports/phm2012.md", help="the markdown table")
    phm.add_argument("--json", action="store_true", help="print the predictions as JSON")
    phm.set_defaults(handler=_cmd_phm2012)
    return parser


def _add_network_overrides(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--interval", default=None, help=INTERVAL_HELP)
    parser.add_argument("--elapsed-input", action="store_const", const=True, default=None,
                        help="set [network] elapsed_input: the regressor also sees the time since FPT")


def _network_override_argv(args: argparse.Namespace) -> list[str]:
    """The options of :func:`_add_network_overrides` that were given, as the command line states them."""
    return (["--interval", args.interval] if args.interval is not None else []) + (
        ["--elapsed-input"] if args.elapsed_input else [])


def _data_path(args: argparse.Namespace):
    from probrul.data.readers import resolve_data_path

    return resolve_data_path(args.path or args.data_flag)


def _cmd_data_info(args: argparse.Namespace) -> int:
    from probrul.data.readers import data_info

    rows = data_info(_data_path(args), rpm=args.rpm, load_n=args.load_n, window=args.window)
    _print_rows(rows, args.json)
    return 0


def _cmd_fpt(args: argparse.Namespace) -> int:
    kwargs = dict(rpm=args.rpm, load_n=args.load_n, window=args.window)
    if args.report is None:
        from probrul.data.fpt import fpt_rows

        _print_rows(fpt_rows(_data_path(args), **kwargs), args.json)
        return 0
    from probrul.report import write_fpt_report

    command = " ".join(
        ["probrul fpt", *filter(None, [args.path or args.data_flag]), *_condition_flags(args), "--report", args.report]
    )
    results = write_fpt_report(_data_path(args), args.report, command=command, **kwargs)
    _print_rows([r.row() for r in results], args.json)
    print(f"wrote {args.report}", file=sys.stderr)
    return 0


def _condition_flags(args: argparse.Namespace) -> list[str]:
    """The data flags that change the result, as typed, so a report can quote its command."""
    flags = [("--rpm", args.rpm), ("--load-n", args.load_n)]
    if args.window != _DEFAULT_WINDOW:
        flags.append(("--window", args.window))
    return [f"{name} {value:g}" for name, value in flags if value is not None]


def _cmd_simulate(args: argparse.Namespace) -> int:
    from probrul.data.record import write_npz
    from probrul.simulate import simulate_life, simulate_to_npz

    if args.effect and not args.life:
        from probrul.errors import SimulationError

        raise SimulationError("--effect hides an effect in a life; add --life")
    if not args.life:
        path = simulate_to_npz(
            bearing=args.bearing,
            rpm=args.rpm,
            load_n=args.load_n,
            defect=args.defect,
            stage=args.stage,
            width_m=args.width_mm * 1e-3,
            depth_m=args.depth_um * 1e-6,
            duration_s=args.duration_s,
            noise_g=args.noise_g or 0.0,
            seed=args.seed,
            out=args.out,
        )
        print(f"wrote {path}")
        return 0
    fixed = {
        site: value
        for site, value in (
            ("initial_width_um", args.initial_width_um),
            ("initial_depth_um", args.initial_depth_um),
            ("width_rate", args.width_rate),
            ("depth_rate", args.depth_rate),
        )
        if value is not None
    }
    record = simulate_life(
        bearing=args.bearing,
        rpm=args.rpm,
        load_n=args.load_n,
        defect=args.defect,
        minutes=args.minutes,
        cadence_s=args.cadence_s,
        fixed=fixed,
        noise_g=0.4 if args.noise_g is None else args.noise_g,
        seed=args.seed,
        effects=args.effect,
    )
    print(f"wrote {write_npz(record, args.out)}")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from probrul.data.readers import load_bearing
    from probrul.inference.calibrate import CalibrationConfig, calibrate, calibration_inference_data
    from probrul.posterior import save_netcdf

    config = CalibrationConfig(
        cadence_s=args.cadence_s,
        particles=args.particles,
        ensemble=args.ensemble,
        seed=args.seed,
        summary_set=args.summary_set,
        likelihood=args.likelihood,
        location=args.location,
        ess_threshold=args.ess_threshold,
        max_snapshots=args.max_snapshots,
        model=args.model,
    )
    record = load_bearing(_data_path(args), rpm=args.rpm, load_n=args.load_n, window=args.window)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    checkpoint = out.with_name(out.name + ".ckpt")
    cal = calibrate(record, config, checkpoint_path=checkpoint, progress=not args.json)
    save_netcdf(calibration_inference_data(cal), out)
    checkpoint.unlink(missing_ok=True)
    row = {
        "bearing": cal.bearing,
        "snapshots": int(len(cal.snapshot_index)),
        "log_evidence": cal.result.log_evidence,
        "min_ess": float(cal.result.ess.min()),
        "seconds_per_update": cal.seconds_per_update,
        "out": str(out),
    }
    _print_rows([row], args.json)
    return 0


def _cmd_calibration_report(args: argparse.Namespace) -> int:
    from probrul.calibration_report import write_calibration_report
    from probrul.data.readers import resolve_data_path

    command = args.command or " ".join(["probrul calibration-report", *args.runs, "--out", args.out])
    fits = write_calibration_report(args.runs, args.out, data_root=resolve_data_path(args.data), command=command)
    rows = [
        {
            "bearing": f.bearing,
            "likelihood": f.likelihood,
            "fpt_min": f.fpt_min,
            "corr_v": f.correlation["v"],
            "corr_h": f.correlation["h"],
            "rel_error_v": f.relative_error["v"],
            "seconds_per_update": f.seconds_per_update,
        }
        for f in fits
    ]
    _print_rows(rows, args.json)
    return 0


def _cmd_fit(args: argparse.Namespace) -> int:
    from probrul.config import load_task
    from probrul.inference.fit import fit_task, override_task

    task = override_task(load_task(args.task), seed=args.seed, variant=args.variant, iterations=args.iterations,
                         interval=args.interval, elapsed_input=args.elapsed_input)
    result = fit_task(task, args.out, progress=not args.json)
    m = result.metrics
    row = {
        "task": m["task"],
        "variant": m["variant"],
        "seed": m["seed"],
        "test": m["test_bearing"],
        "fpt_min": m["test_fpt_min"],
        "scored": m["scored_snapshots"],
        "degenerate": m["degenerate"],
        "rmse": None if m["metrics"] is None else m["metrics"]["rmse"],
        "picp": None if m["metrics"] is None else m["metrics"]["picp"],
        "beats_trivial": m["beats_trivial"],
        "out": str(result.out_dir),
    }
    _print_rows([row], args.json)
    return 0


def _cmd_results(args: argparse.Namespace) -> int:
    from probrul.config import VARIANTS
    from probrul.errors import ConfigError
    from probrul.results_report import command_line, run_grid, write_results

    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown or not variants:
        raise ConfigError(f"--variants: unknown {', '.join(unknown) or '(none given)'}; choose from {', '.join(VARIANTS)}")
    cells = run_grid(args.tasks, variants, args.seeds, args.runs, iterations=args.iterations, interval=args.interval,
                     elapsed_input=args.elapsed_input, fit=not args.no_fit)
    argv = [*args.tasks, "--variants", ",".join(variants), "--seeds", *map(str, args.seeds), "--runs", args.runs,
            "--out", args.out]
    if args.iterations is not None:
        argv += ["--iterations", str(args.iterations)]
    argv += _network_override_argv(args)
    path = write_results(cells, args.out, variants=variants, seeds=args.seeds, command=command_line(argv, "results"))
    print(f"{len(cells)} fit(s) tabulated in {path}")
    return 0


def _cmd_phm2012(args: argparse.Namespace) -> int:
    import dataclasses

    from probrul.config import load_task
    from probrul.inference.fit import override_task
    from probrul.phm2012 import predict_protocol, write_report
    from probrul.results_report import command_line

    template = override_task(load_task(args.task), seed=args.seed, variant=args.variant, iterations=args.iterations,
                             interval=args.interval, elapsed_input=args.elapsed_input)
    preds = predict_protocol(template, progress=not args.json)
    argv = ["--task", args.task, "--out", args.out]
    for flag, value in (("--variant", args.variant), ("--seed", args.seed), ("--iterations", args.iterations)):
        if value is not None:
            argv += [flag, str(value)]
    argv += _network_override_argv(args)
    path = write_report(preds, args.out, command=command_line(argv, "phm2012"), template=template)
    if args.json:
        print(json.dumps([dataclasses.asdict(p) for p in preds], indent=2))
    else:
        print(f"{len(preds)} test bearing(s) scored in {path}")
    return 0


def _cmd_diagnose(args: argparse.Namespace) -> int:
    from pathlib import Path

    from probrul.criticism_report import write_diagnosis, write_json
    from probrul.data.readers import load_bearing
    from probrul.inference.criticism import CriticismConfig, criticism_calibration, diagnose
    from probrul.models.extensions import EXTENSIONS

    calibration = criticism_calibration(
        particles=args.particles,
        ensemble=args.ensemble,
        cadence_s=args.cadence_s,
        max_snapshots=args.max_snapshots,
        seed=args.seed,
        noise_g=None if args.noise_g is None else tuple(args.noise_g),
    )
    extensions = EXTENSIONS if args.extensions is None else tuple(e.strip() for e in args.extensions.split(",") if e.strip())
    config = CriticismConfig(calibration=calibration, extensions=extensions, alpha=args.alpha, replicates=args.replicates)
    record = load_bearing(_data_path(args), rpm=args.rpm, load_n=args.load_n, window=args.window)
    result = diagnose(record, config, progress=True)
    out = Path(args.out)
    command = "probrul diagnose " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["diagnose"] else "probrul diagnose ..."
    report = write_diagnosis(result, record, out, command=command)
    json_path = write_json(result, args.json or out / f"{result.bearing}.json")
    gain = result.to_json()["gain"] or {}
    row = {
        "bearing": result.bearing,
        "cause": result.cause,
        "misfits": len(result.misfits),
        "delta_elpd": gain.get("delta_elpd"),
        "se": gain.get("se"),
        "report": str(report),
        "json": str(json_path),
    }
    _print_rows([row], False)
    return 0


def _print_rows(rows: list[dict], as_json: bool) -> None:
    """Print a list of flat dicts as JSON (one object if one row) or as an aligned table."""
    if as_json:
        print(json.dumps(rows[0] if len(rows) == 1 else rows, indent=2))
        return
    if not rows:
        return
    cols = list(rows[0])
    cells = [[_fmt(r.get(c)) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    print("  ".join(c.ljust(w) for c, w in zip(cols, widths)))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths)))


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.1f}" if abs(value) >= 1 else f"{value:.4g}"
    return "-" if value is None else str(value)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        return handler(args)
    except ProbrulError as exc:
        print(f"probrul: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
