"""probrul's command line: parse arguments, call one pipeline function, print, exit.

Flags that set a configuration field are generated from its dataclass (``probrul.config``): the
name is the field's in kebab case, the type and the default shown are the field's, and a flag
not given leaves the field as the dataclass (or the task file) has it. Every ``ProbrulError``
becomes one line on stderr and exit status 2, and so does a bad option (no usage block), a file
system error or running out of memory; Ctrl-C becomes one line saying what was kept and how to
resume, exit status 130. Progress goes to stderr, also with ``--json`` (stdout stays the JSON).
Each command imports its pipeline module when it runs, so that a command loads only what it runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import types
import typing

from probrul.config import CalibrationConfig, NetworkConfig
from probrul.config.variants import VARIANTS
from probrul.data.readers import DEFAULT_WINDOW
from probrul.errors import ConfigError, ProbrulError
from probrul.inference.criticism import CriticismConfig, criticism_calibration

EPILOG_DATA = """examples:
  probrul data info ../shared/data/femto
  probrul data info ../shared/data/femto/Bearing1_1.npz --json
  probrul data info /data/Learning_set/Bearing1_1          # native PRONOSTIA CSV folder
  probrul data info /data/XJTU-SY/35Hz12kN/Bearing1_1     # native XJTU-SY folder
  probrul data info /data/pump --data-layout pump.toml     # a user's CSV/Parquet files ([data] table)
  probrul data info Bearing1_1 --bearing rig.toml          # fault frequencies of another rig

--bearing NAME|FILE.toml: femto, xjtu, or a TOML file holding a [bearing] table (a user's rig);
--data-layout FILE.toml: a TOML file holding a [data] table (and the rig's [bearing], unless
--bearing is given). Both apply to data info, fpt, calibrate and diagnose (docs/tasks.md).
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
  probrul simulate --bearing rig.toml --defect outer --stage spall --width-mm 1.0 --depth-um 20 \
      --duration-s 1.0 --out out/pump.npz              # a user's rig: a TOML [bearing] table (docs/tasks.md)
  probrul simulate --life --minutes 240 --cadence-s 60 --defect outer --initial-width-um 50 \
      --initial-depth-um 5 --width-rate 2 6 --depth-rate 1 4 --noise-g 0.4 --seed 1 \
      --out out/life.npz
  probrul simulate --life --defect outer --minutes 34 --initial-width-um 150 --initial-depth-um 13 \
      --width-rate 20 20 --depth-rate 15 15 --effect slip=0.03 --effect extra_resonance=3000,0.02 \
      --seed 2 --out out/hidden.npz                       # measured-like data the base model lacks

--effect NAME=VALUE (with --life, repeatable; comma-separated numbers; the same code paths as the
model extensions of `probrul diagnose`, with their sites fixed):
  slip=S[,J]              rolling-element slip ratio S in [0, 0.5): cage speed x (1 - S); J: sd of
                          a per-snapshot random speed deviation (default 0)
  inner_race=1            the defect on the inner race instead of the outer (0: no effect)
  ball=1                  the defect on a rolling element instead: 2 x BSF, modulated at the cage
                          rate FTF (0: no effect; not with inner_race; width below pi d / 8)
  extra_resonance=F,Z     a housing mode at F Hz (>= 100) with damping ratio Z in (0, 0.5) between
                          the structure and the sensor
  growth_change=TAU,K     the eq. 14 growth rates multiply by K (> 0) from minute TAU on
  dormant_onset=TAU       no defect (no growth, no signal) until minute TAU (>= 0), then eq. 14
  shaft_modulation=A1,A2[,H[,G]]
                          1x and 2x shaft lines of A1 and A2 g at the vertical sensor, H (> 0,
                          default 1) times that at the horizontal one (unbalance, looseness),
                          growing as exp(G t) with G >= 0 per minute (default 0: steady)
"""

EPILOG_CALIBRATE = """examples:
  probrul calibrate Bearing1_4 --cadence-s 60 --particles 100 --ensemble 5 --seed 0 \
      --out out/Bearing1_4.nc
  probrul calibrate out/life.npz --particles 50 --ensemble 3 --out out/life.nc --json
  python -c "import arviz as az; print(az.summary(az.from_netcdf('out/Bearing1_4.nc')))"
  probrul calibrate Bearing1_1 Bearing1_2 --out out/calibration          # OUT/<bearing>.nc each
  probrul calibrate '../shared/data/femto/Bearing1_*.npz' --workers 2 --out out/calibration
  probrul calibrate --task tasks/F*.toml                  # warm the cache that `probrul fit` reads
  probrul calibrate --task tasks/F6.toml --scheduler tcp://HOST:8786   # on a running Dask cluster

An interrupted run resumes from OUT.ckpt (written after every snapshot, removed on success).
Several bearings run as independent units (--scheduler local: one worker process per core; serial:
in this process; tcp://HOST:PORT: a running `dask scheduler`). A bearing whose netCDF exists is
skipped, one being calibrated by another command holds OUT.lock; a failed bearing is named on stderr
while the others go on, and the exit status is then 2.
"""

EPILOG_RESULTS = """examples:
  probrul results tasks/F*.toml --seeds 0 1 2                  # the whole grid -> reports/results.md
  probrul results tasks/F3.toml --variants full,V1 --seeds 0 --iterations 300
  probrul results tasks/F*.toml --no-fit                      # tabulate what RUNS holds

A fit whose RUNS/<task>/<variant>/seed<k>/metrics.json exists with the same variant, seed and
iterations is read, not rerun, so an interrupted grid resumes; the report names the cells not run.
"""

EPILOG_PREDICT = """examples:
  probrul predict Bearing1_3 --task tasks/predict/PRONOSTIA-1.toml --at 300.33          # RUL at 300 min
  probrul predict Bearing1_5 --task tasks/predict/PRONOSTIA-1.toml --loss phm2012 --json
  probrul predict Bearing1_3 --task tasks/F3.toml --loss late-costs=4 --out out/predict/B13

Nothing after --at (minutes from the record's first snapshot; default: its end) is read. With an
FPT so far, the task's source bearings train the network and the record so far adapts it; with
none yet, the RUL comes from the source bearings' lives (ISO 281-scaled Weibull) given survival.
--loss picks the point prediction: symmetric (the median), phm2012 (the challenge's accuracy), or
late-costs=K (a late prediction costs K times an early one: the 1/(1+K) quantile).
--method physics runs the bearing's calibrated damage posterior forward (eq. 14) until the simulated
vibration reaches what the sources' simulated vibration was at their end of life (calibrations are
made into the cache if missing); trend extends the log vibration peak since the bearing's FPT as a
line, with a prior from the sources' post-FPT records, to the rig's failure criterion; life is the
life given survival at any time; onset the sources' lives after FPT given survival since the
bearing's FPT; level how long the sources lasted once their vibration had reached this bearing's
level; stack mixes the five with weights chosen on the source bearings held out in turn and makes
the result conformal on them (crepes) where that helps them.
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
  PROBRUL_CACHE=/data/cache probrul fit tasks/F5.toml   # calibrations cached there (default ~/.cache/probrul)

A second fit of the same bearings and [calibration] settings reads the cached calibrations; a
task whose test bearing has too few snapshots after FPT is flagged "degenerate" in metrics.json.
The calibrations a fit must run first are listed up front with an estimate of their time; --out
is checked before any work. Ctrl-C keeps the finished calibrations and the running one's
checkpoint: the same command resumes. A task path not found here is looked up in the checkout.
"""


EPILOG_DIAGNOSE = """examples:
  probrul diagnose out/hidden.npz --out out/diagnose --max-snapshots 35 --particles 50 --noise-g 0.4 0.4
  probrul diagnose Bearing1_1 --out reports/criticism --json reports/criticism/Bearing1_1.json

Calibrates the base model and each extension (slip, inner_race, ball, extra_resonance,
growth_change, dormant_onset, shaft_modulation) on the same summaries, runs the predictive checks
(Benjamini-Hochberg) and selects forward: a step removes a misfit, breaks no check and gains
> 2 SE of held-out log predictive density (or removes every misfit within 2 SE); the one that
leaves the fewest misfits, then the largest gain. The cause is the first step kept if the
selected model passes 90 % of the checks, `none` (no misfit) or `unexplained`. Writes DIR/<bearing>.md, DIR/<bearing>/*.png and the JSON.
"""


CALIBRATION_HELP = {
    "cadence_s": "time between calibrated snapshots (s)",
    "particles": "particles of the filter",
    "ensemble": "reference models T of eq. 16 (members per particle)",
    "seed": "seed of the filter",
    "summary_set": "rms_kurtosis or full",
    "likelihood": "summaries (eqs. 15-16) or Algorithm 1's raw-signal correlation",
    "location": "defect race: outer or inner",
    "ess_threshold": "resample when ESS < this x particles",
    "max_snapshots": "stop after this many updates",
    "model": "base, or an extension: slip, inner_race, extra_resonance, growth_change, dormant_onset, "
             "shaft_modulation, or extensions joined by +",
    "rig": "paper (the paper's resonator and white noise) or learned (the rig learned from the healthy start)",
    "response": "5dof (the 5-DOF model at each particle's defect) or linear (learned rig only: the record's "
                "reference spall scaled by the defect area; diagnose's default)",
    "noise_g": "known measurement noise std (g), horizontal and vertical; default: RMS of the baseline snapshots",
}
NETWORK_HELP = {
    "iterations": "override [network] iterations",
    "interval": "override [network] interval: posterior, held_out_source (widened by held-out source error) or "
                "conformal (a conformal distribution on the held-out sources, crepes)",
    "elapsed_input": "set [network] elapsed_input: the regressor also sees the time since FPT",
}


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (no usage block): exit status 2."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (`{self.prog} --help` lists the options)\n")


def finite_float(text: str) -> float:
    """argparse type: a finite number (NaN and inf are refused with the option's name)."""
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, was {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, was {text!r}")
    return value


def add_config_flags(
    parser: argparse.ArgumentParser, cls, names: typing.Sequence[str], helps: dict[str, str], *,
    defaults=None, show_default: bool = True,
) -> None:
    """``--field-name`` flags for the fields ``names`` of dataclass ``cls`` (default None: not given).

    ``defaults`` is the instance whose values the help states (default ``cls()``); with
    ``show_default=False`` the help says nothing of a default (a task file's value applies).
    """
    hints = typing.get_type_hints(cls)
    shown = defaults if defaults is not None else cls()
    for name in names:
        hint = hints[name]
        if isinstance(hint, types.UnionType):  # X | None
            hint = next(a for a in typing.get_args(hint) if a is not type(None))
        flag = "--" + name.replace("_", "-")
        text = helps.get(name, name)
        if show_default:
            text += f" (default {_shown(getattr(shown, name))})"
        if hint is bool:
            parser.add_argument(flag, dest=name, action="store_const", const=True, default=None, help=text)
            continue
        kwargs = {}
        if typing.get_origin(hint) is tuple:
            args = typing.get_args(hint)
            kwargs["nargs"] = "+" if args[-1] is Ellipsis else len(args)
            hint = args[0]
        kind = finite_float if hint is float else hint
        parser.add_argument(flag, dest=name, type=kind, default=None, help=text, **kwargs)


def given_fields(args: argparse.Namespace, names: typing.Iterable[str]) -> dict:
    """The fields among ``names`` that were given on the command line (tuples for nargs)."""
    values = {name: getattr(args, name) for name in names}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items() if v is not None}


def _shown(value) -> str:
    return "none" if value is None else " ".join(map(str, value)) if isinstance(value, tuple) else f"{value}"


CALIBRATE_FIELDS = ("cadence_s", "particles", "ensemble", "seed", "summary_set", "likelihood", "location",
                    "ess_threshold", "max_snapshots", "model", "rig", "response")
CRITICISM_FIELDS = ("replicates", "alpha", "max_steps", "restarts", "line_replicates")
DIAGNOSE_FIELDS = ("particles", "ensemble", "cadence_s", "max_snapshots", "seed", "noise_g", "rig", "response")
NETWORK_FIELDS = ("iterations", "interval", "elapsed_input")
# --method of predict and phm2012: the network, or probrul.pipeline.prognosis.METHODS (not imported
# here, to keep the parser's start light)
LOBO_DRAWS = 200  # `results --protocol lobo --num-samples`: probrul.pipeline.lobo.lobo's own default
PREDICT_METHODS = ("bddn", "physics", "trend", "life", "onset", "level", "stack")


def _add_data_args(p: argparse.ArgumentParser, *, json_flag: bool = True, many: bool = False) -> None:
    p.add_argument(
        "path",
        nargs="*" if many else "?",
        default=[] if many else None,
        help="a bearing (.npz, PRONOSTIA or XJTU-SY folder) or a folder of bearings"
        + ("; several, bearing ids or glob patterns too" if many else "")
        + "; default: $PROBRUL_DATA, else ../shared/data beside the repository",
    )
    p.add_argument("--data", dest="data_flag", default=None, help="same as PATH")
    p.add_argument("--bearing", default=None, metavar="NAME|FILE.toml",
                   help="the rig: femto, xjtu or a TOML file holding a [bearing] table (default: the data's own)")
    p.add_argument("--data-layout", default=None, metavar="FILE.toml",
                   help="read a user's own files as a TOML file's [data] table says (docs/tasks.md)")
    p.add_argument("--rpm", type=finite_float, default=None, help="override the shaft speed (rev/min)")
    p.add_argument("--load-n", type=finite_float, default=None, help="override the radial load (N)")
    p.add_argument(
        "--window",
        type=int,
        default=DEFAULT_WINDOW,
        help=f"XJTU-SY: samples kept from each 32768-sample file (default {DEFAULT_WINDOW})",
    )
    if json_flag:
        p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _add_task_overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=None, help="training seed (default the file's; calibration keeps its own)")
    p.add_argument("--variant", default=None, choices=list(VARIANTS), help="override [variant] name")
    add_config_flags(p, NetworkConfig, NETWORK_FIELDS, NETWORK_HELP, show_default=False)


def _add_job_args(job) -> None:
    """--scheduler, --workers, --timeout-s, --retries: the executor's options (``_job_options``)."""
    job.add_argument("--scheduler", default="local", metavar="local|serial|ADDRESS",
                     help="local: a Dask cluster of this machine's cores (default); serial: one after the other in "
                     "this process; tcp://HOST:PORT: a running `dask scheduler`")
    job.add_argument("--workers", type=int, default=None, help="worker processes of --scheduler local "
                     "(default one per core)")
    job.add_argument("--timeout-s", type=finite_float, default=None,
                     help="a unit (a bearing, a fit) still running after this long is reported; on a cluster "
                     "its worker restarts and it is tried again up to --retries times, then failed (default none)")
    job.add_argument("--retries", type=int, default=None, help="reruns of a unit whose worker died, "
                     "killed or out of memory, or that timed out (default 2; a running scheduler keeps its own "
                     "allowed-failures for the dead workers)")


def _sub(sub, name: str, help: str, epilog: str | None, handler) -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help, epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.set_defaults(handler=handler)
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="probrul",
        description="Physics-informed probabilistic RUL prediction of rolling bearings.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    data = sub.add_parser("data", help="inspect measured or simulated bearing data")
    data_sub = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    _add_data_args(_sub(data_sub, "info", "bearing, condition, snapshots, life and fs of each bearing",
                        EPILOG_DATA, _cmd_data_info))

    fpt = _sub(sub, "fpt", "first prediction time from kurtosis", EPILOG_FPT, _cmd_fpt)
    _add_data_args(fpt)
    fpt.add_argument("--report", default=None, metavar="OUT.md",
                     help="also write a markdown report (vs the paper's Table I) and kurtosis PNGs beside it "
                     "(checked before any bearing is read)")

    learn = _sub(sub, "learn-rig", "identify each bearing's rig (modes, noise floor, shaft lines) from its healthy start",
                 "example:\n  probrul learn-rig --out reports/rig.md", _cmd_learn_rig)
    _add_data_args(learn, json_flag=False)
    learn.add_argument("--out", required=True, metavar="OUT.md", help="markdown report; OUT.json and PNGs beside it")
    learn.add_argument("--healthy-min", type=finite_float, default=None,
                       help="minutes of healthy start to learn from (default 9: a calibration's noise baseline)")

    sim = _sub(sub, "simulate", "simulate vibration of a (damaged) bearing with the 5-DOF model", EPILOG_SIMULATE,
               _cmd_simulate)
    sim.add_argument("--bearing", default="femto", metavar="NAME|FILE.toml",
                     help="femto (default), xjtu, or a TOML file holding a [bearing] table: a user's rig (docs/tasks.md)")
    sim.add_argument("--rpm", type=finite_float, default=None,
                     help="default: the rig's (condition 1 of femto or xjtu; rpm of a [bearing] table)")
    sim.add_argument("--load-n", type=finite_float, default=None,
                     help="default: the rig's (condition 1 of femto or xjtu; load_n of a [bearing] table)")
    sim.add_argument("--defect", choices=["none", "outer", "inner", "ball"], default="none",
                     help="where the defect sits: a race, or a rolling element (ball)")
    sim.add_argument("--stage", choices=["crack", "spall"], default="spall")
    sim.add_argument("--width-mm", type=finite_float, default=0.0, help="circumferential defect width (mm)")
    sim.add_argument("--depth-um", type=finite_float, default=0.0, help="defect depth (um)")
    sim.add_argument("--duration-s", type=finite_float, default=0.1, help="length of the signal (s)")
    sim.add_argument("--noise-g", type=finite_float, default=None, help="white measurement noise, std in g "
                     "(default 0, or 0.4 with --life, about PRONOSTIA's healthy level)")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--out", required=True, help="output .npz in the shared data layout")
    life = sim.add_argument_group("run to failure (--life): a damage trajectory of eq. 14, one snapshot per cadence")
    life.add_argument("--life", action="store_true", help="simulate a whole life instead of one signal")
    life.add_argument("--minutes", type=finite_float, default=240.0, help="length of the life (min)")
    life.add_argument("--cadence-s", type=finite_float, default=60.0, help="time between snapshots (s)")
    life.add_argument("--initial-width-um", type=finite_float, default=None, help="fix the initial width (else prior)")
    life.add_argument("--initial-depth-um", type=finite_float, default=None, help="fix the initial depth (else prior)")
    life.add_argument("--width-rate", type=finite_float, nargs=2, default=None, metavar=("CRACK", "SPALL"),
                      help="fix the width growth rates (um/min at 1 mm)")
    life.add_argument("--effect", action="append", default=[], metavar="NAME=VALUE",
                      help="hide an effect the base model lacks (repeatable; syntax below)")
    life.add_argument("--depth-rate", type=finite_float, nargs=2, default=None, metavar=("CRACK", "SPALL"),
                      help="fix the depth growth rates (um/min at 1 mm)")

    cal = _sub(sub, "calibrate", "track a bearing's damage state with the particle filter (eqs. 14-16, Algorithm 1)",
               EPILOG_CALIBRATE, _cmd_calibrate)
    _add_data_args(cal, many=True)
    add_config_flags(cal, CalibrationConfig, CALIBRATE_FIELDS, CALIBRATION_HELP)
    cal.add_argument("--out", default=None, help="output netCDF (ArviZ InferenceData); with several bearings a "
                     "folder, which gets OUT/<bearing>.nc each")
    cal.add_argument("--task", nargs="+", default=None, metavar="TASK.toml",
                     help="instead of PATH and --out: every bearing of the tasks, with their [calibration], into the "
                     "cache `probrul fit` reads ($PROBRUL_CACHE)")
    _add_job_args(cal.add_argument_group("several bearings or --task: the executor (probrul.pipeline.executor)"))

    diag = _sub(sub, "diagnose", "model criticism: predictive checks of the base model and a search over extensions",
                EPILOG_DIAGNOSE, _cmd_diagnose)
    _add_data_args(diag, json_flag=False, many=True)
    diag.add_argument("--out", default="out/diagnose", metavar="DIR", help="report folder (default out/diagnose)")
    diag.add_argument("--json", default=None, metavar="FILE", help="JSON result of one bearing (default "
                      "DIR/<bearing>.json, which is where several bearings' go)")
    criticism = CriticismConfig()
    add_config_flags(diag, CalibrationConfig, DIAGNOSE_FIELDS, CALIBRATION_HELP, defaults=criticism.calibration)
    add_config_flags(diag, CriticismConfig, CRITICISM_FIELDS, {
        "replicates": "replicated data sets per model", "alpha": "Benjamini-Hochberg false discovery rate",
        "max_steps": "forward selection keeps at most this many extensions",
        "restarts": "independent filters per model, the one of the largest evidence kept",
        "line_replicates": "replicated records of the fault-line checks line:* (0 leaves them out)"})
    diag.add_argument("--extensions", default=None, help="comma-separated candidates (default all: "
                      f"{','.join(criticism.extensions)})")
    _add_job_args(diag.add_argument_group("several bearings: the executor (probrul.pipeline.executor)"))

    rep = _sub(sub, "calibration-report", "measured vs calibrated-simulation RMS of calibration netCDFs (Figs. 8-9)",
               "example:\n  probrul calibration-report out/calibration/Bearing1_*.nc --out reports/calibration/README.md",
               _cmd_calibration_report)
    rep.add_argument("runs", nargs="+", help="netCDF files written by probrul calibrate")
    rep.add_argument("--data", default=None, help="data root holding the bearings (default as for PATH)")
    rep.add_argument("--out", required=True, help="markdown report; PNGs go beside it")
    rep.add_argument("--command", default=None, help="the commands that made the runs, quoted in the report")
    rep.add_argument("--json", action="store_true", help="print the scores as JSON")

    fit = _sub(sub, "fit", "fit and score one RUL-transfer task (a task TOML, docs/tasks.md)", EPILOG_FIT, _cmd_fit)
    fit.add_argument("task", help="task TOML file, e.g. tasks/F1.toml")
    fit.add_argument("--out", default=None, help="output folder (default out/<task name>)")
    _add_task_overrides(fit)
    fit.add_argument("--json", action="store_true", help="print the metrics row as JSON")

    res = _sub(sub, "results", "fit tasks over variants and seeds and write the results table (reports/results.md)",
               EPILOG_RESULTS, _cmd_results)
    res.add_argument("tasks", nargs="+", help="task TOML files, e.g. tasks/F*.toml")
    res.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated variant names")
    res.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (default 0 1 2)")
    add_config_flags(res, NetworkConfig, NETWORK_FIELDS, {**NETWORK_HELP, "iterations": "override [network] "
                     "iterations of every fit"}, show_default=False)
    res.add_argument("--runs", default="out/results", help="one folder per fit: RUNS/<task>/<variant>/seed<k>")
    res.add_argument("--protocol", default="tasks", choices=["tasks", "lobo"],
                     help="tasks: the task files' own splits (default); lobo: every bearing of the first task's data "
                     "root predicted from all the others at every calibrated snapshot after its FPT "
                     "(reports/lobo.md)")
    res.add_argument("--methods", default="physics,trend,life,onset,stack",
                     help="lobo: comma-separated predictors among physics, trend, life, onset, stack and bddn (bddn at "
                     "25/50/75 %% of the post-FPT life only: a training each) (default physics,trend,life,onset,stack)")
    res.add_argument("--num-samples", type=positive_int, default=LOBO_DRAWS,
                     help=f"lobo: predictive draws per prediction (default {LOBO_DRAWS})")
    res.add_argument("--out", default=None, help="the markdown table (default reports/results.md, or reports/lobo.md)")
    res.add_argument("--no-fit", action="store_true", help="only tabulate the fits already in RUNS")
    _add_job_args(res.add_argument_group("the fits (--protocol tasks), the calibrations, physics runs and trainings "
                                         "(lobo): the executor (probrul.pipeline.executor)"))

    pred = _sub(sub, "predict", "RUL now of a bearing in service, from its record up to --at", EPILOG_PREDICT,
                _cmd_predict)
    pred.add_argument("bearing", help="a bearing id of the task's data root, e.g. Bearing1_3 (or pronostia:Bearing1_3)")
    pred.add_argument("--task", required=True, help="task TOML: its source bearings and settings (docs/tasks.md)")
    pred.add_argument("--at", type=finite_float, default=None, metavar="MINUTES",
                      help="now, in minutes from the record's first snapshot (default: the record's end)")
    pred.add_argument("--loss", default="symmetric", help="symmetric, phm2012 or late-costs=K (default symmetric)")
    pred.add_argument("--method", default="bddn", choices=PREDICT_METHODS,
                      help="bddn: the task's network (default); physics, life or stack: no training (see below)")
    pred.add_argument("--out", default=None, help="output folder (default out/predict/<bearing>)")
    _add_task_overrides(pred)
    pred.add_argument("--json", action="store_true", help="print the prediction as JSON")

    phm = _sub(sub, "phm2012", "predict the RUL of every PHM 2012 test bearing at its truncation point and score it",
               EPILOG_PHM2012, _cmd_phm2012)
    phm.add_argument("--task", default="tasks/protocols/PHM2012.toml",
                     help="settings template (default tasks/protocols/PHM2012.toml, from the working directory "
                     "or else the probrul checkout)")
    _add_task_overrides(phm)
    phm.add_argument("--out", default="reports/phm2012.md", help="the markdown table")
    phm.add_argument("--method", default="bddn", choices=PREDICT_METHODS,
                     help="as for predict; physics, life and stack learn from every learning bearing (default bddn)")
    phm.add_argument("--json", action="store_true", help="print the predictions as JSON")
    return parser


def _network_override_argv(args: argparse.Namespace) -> list[str]:
    """The [network] options that were given, as the command line states them."""
    argv = []
    for name, value in given_fields(args, NETWORK_FIELDS).items():
        flag = "--" + name.replace("_", "-")
        argv += [flag] if value is True else [flag, str(value)]
    return argv


def _data_path(args: argparse.Namespace):
    from probrul.data.readers import resolve_data_path

    return resolve_data_path(args.path or args.data_flag)


def _condition(args: argparse.Namespace) -> dict:
    return dict(rpm=args.rpm, load_n=args.load_n, window=args.window, **_read_kwargs(args))


def _read_kwargs(args: argparse.Namespace) -> dict:
    """--data-layout and --bearing as the readers' ``layout`` and ``geometry`` ({} if neither is
    given); the defaults a user's rig took go to stderr."""
    from probrul.config import load_data_spec, load_rig

    if args.data_layout is None and args.bearing is None:
        return {}
    spec = load_data_spec(args.data_layout, args.bearing) if args.data_layout is not None else None
    rig = spec.rig if spec is not None else load_rig(args.bearing)
    _print_rig_note(rig)
    return {"layout": None if spec is None else spec.layout, "geometry": None if rig is None else rig.geometry}


def _print_rig_note(rig) -> None:
    note = None if rig is None else rig.note()
    if note:
        print(f"probrul: {note}", file=sys.stderr)


def _cmd_data_info(args: argparse.Namespace) -> int:
    from probrul.data.readers import data_info

    _print_rows(data_info(_data_path(args), **_condition(args)), args.json)
    return 0


def _cmd_fpt(args: argparse.Namespace) -> int:
    if args.report is None:
        from probrul.data.fpt import fpt_rows

        _print_rows(fpt_rows(_data_path(args), **_condition(args)), args.json)
        return 0
    from probrul.reports._common import check_output_file

    check_output_file(args.report, "--report")  # before any bearing is read
    from probrul.pipeline.fpt import fpt_report

    command = " ".join(
        ["probrul fpt", *filter(None, [args.path or args.data_flag]), *_condition_flags(args), "--report", args.report]
    )
    results = fpt_report(_data_path(args), args.report, command=command, progress=True, **_condition(args))
    _print_rows([r.row() for r in results], args.json)
    print(f"wrote {args.report}", file=sys.stderr)
    return 0


def _cmd_learn_rig(args: argparse.Namespace) -> int:
    from probrul.pipeline.learn_rig import HEALTHY_MIN, learn_rigs

    healthy = HEALTHY_MIN if args.healthy_min is None else args.healthy_min
    if not healthy > 0:
        raise ConfigError(f"--healthy-min must be > 0, was {healthy!r}")
    command = " ".join(["probrul learn-rig", *filter(None, [args.path or args.data_flag]), *_condition_flags(args),
                        *([] if args.healthy_min is None else ["--healthy-min", f"{healthy:g}"]), "--out", args.out])
    fits = learn_rigs(_data_path(args), args.out, command=command, healthy_min=healthy, progress=True, **_condition(args))
    _print_rows([f.row() for f in fits], False)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _condition_flags(args: argparse.Namespace) -> list[str]:
    """The data flags that change the result, as typed, so a report can quote its command."""
    flags = [("--rpm", args.rpm), ("--load-n", args.load_n)]
    if args.window != DEFAULT_WINDOW:
        flags.append(("--window", args.window))
    files = [f"{name} {value}" for name, value in (("--bearing", args.bearing), ("--data-layout", args.data_layout))
             if value is not None]
    return [f"{name} {value:g}" for name, value in flags if value is not None] + files


def _cmd_simulate(args: argparse.Namespace) -> int:
    from probrul.errors import SimulationError
    from probrul.reports._common import check_output_file

    check_output_file(args.out)  # before anything is simulated
    from probrul.pipeline.simulate import simulate_life_to_npz, simulate_to_npz

    from probrul.config import load_rig

    if args.effect and not args.life:
        raise SimulationError("--effect hides an effect in a life; add --life")
    rig = load_rig(args.bearing)
    if not args.life:
        path = simulate_to_npz(
            bearing=rig,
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
        _print_rig_note(rig)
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
    path = simulate_life_to_npz(
        args.out,
        bearing=rig,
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
    _print_rig_note(rig)
    print(f"wrote {path}")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from probrul.data.readers import bearing_targets
    from probrul.reports._common import check_output_dir, check_output_file

    if args.task is not None:
        return _calibrate_tasks(args)
    if args.out is None:
        raise ConfigError("--out is required: a .nc file for one bearing, a folder for several (or --task TASK.toml "
                          "to fill the cache that `probrul fit` reads)")
    config = CalibrationConfig(**given_fields(args, CALIBRATE_FIELDS))
    condition = _condition(args)
    targets = bearing_targets(args.path or [args.data_flag], layout=condition.get("layout"),
                              geometry=condition.get("geometry"))
    if len(targets) == 1:
        check_output_file(args.out)  # before the pipeline is imported
        from probrul.pipeline.calibrate import calibrate_bearing

        run = calibrate_bearing(targets[0][1], config, args.out, progress=True, **condition)
        _print_rows([run.row()], args.json)
        return 0
    if args.out.endswith(".nc"):
        raise ConfigError(f"--out {args.out}: {len(targets)} bearings ({targets[0][0]}, {targets[1][0]}, ...) get a "
                          "netCDF each; name a folder for them, or pass one bearing")
    check_output_dir(args.out)
    from probrul.pipeline.calibrate import calibrate_bearings

    summary, rows = calibrate_bearings(targets, config, args.out, read=condition, **_job_options(args))
    return _job_done(summary, rows, args.json)


def _calibrate_tasks(args: argparse.Namespace) -> int:
    given = [flag for flag, value in (("PATH", args.path), ("--data", args.data_flag), ("--out", args.out),
                                      ("--bearing", args.bearing), ("--data-layout", args.data_layout),
                                      ("--rpm", args.rpm), ("--load-n", args.load_n))
             if value not in (None, [])]
    given += ["--" + name.replace("_", "-") for name in given_fields(args, CALIBRATE_FIELDS)]
    if given or args.window != DEFAULT_WINDOW:
        raise ConfigError(f"--task calibrates as the task files say (their bearings, [data], [bearing] and "
                          f"[calibration]: what `probrul fit` reads); drop {', '.join(given) or '--window'} or edit "
                          "the task file")
    from probrul.pipeline.calibrate import calibrate_tasks

    summary, rows = calibrate_tasks(args.task, **_job_options(args))
    return _job_done(summary, rows, args.json)


def _job_options(args: argparse.Namespace) -> dict:
    options = {"scheduler": args.scheduler, "workers": args.workers, "timeout_s": args.timeout_s}
    return options if args.retries is None else {**options, "retries": args.retries}


def _job_done(summary, rows: list[dict], as_json: bool, command: str = "calibrate") -> int:
    """Print the rows of the units' outputs there, the job's summary on stderr; 2 if a unit failed."""
    if as_json:
        print(json.dumps(rows, indent=2))
    else:
        _print_rows(rows, False)
    failed = f": {', '.join(summary.failed)}" if summary.failed else ""
    print(f"probrul {command}: {summary.line()}{failed}", file=sys.stderr)
    return 2 if summary.failed else 0


def _cmd_calibration_report(args: argparse.Namespace) -> int:
    from probrul.data.readers import resolve_data_path
    from probrul.pipeline.calibrate import calibration_report

    command = args.command or " ".join(["probrul calibration-report", *args.runs, "--out", args.out])
    fits = calibration_report(args.runs, resolve_data_path(args.data), args.out, command=command)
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


def _load_overridden_task(path: str, args: argparse.Namespace, option: str | None = None):
    from probrul.config import load_task, override_task
    from probrul.pipeline.paths import shipped_path

    return override_task(load_task(shipped_path(path, option=option)), seed=args.seed, variant=args.variant,
                         **given_fields(args, NETWORK_FIELDS))


def _cmd_fit(args: argparse.Namespace) -> int:
    from pathlib import Path

    from probrul.reports._common import check_output_dir

    task = _load_overridden_task(args.task, args)
    out = Path("out") / task.name if args.out is None else Path(args.out)
    check_output_dir(out)  # before the pipeline (torch, numba) is even imported: a bad --out fails at once
    from probrul.pipeline.fit import fit_task

    result = fit_task(task, out, progress=True)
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
    from probrul.errors import ConfigError
    from probrul.pipeline.grid import results
    from probrul.reports._common import command_line

    if args.protocol == "lobo":
        return _results_lobo(args)
    args.out = args.out or "reports/results.md"
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown or not variants:
        raise ConfigError(f"--variants: unknown {', '.join(unknown) or '(none given)'}; choose from {', '.join(VARIANTS)}")
    argv = [*args.tasks, "--variants", ",".join(variants), "--seeds", *map(str, args.seeds), "--runs", args.runs,
            "--out", args.out, *_network_override_argv(args)]
    network = given_fields(args, NETWORK_FIELDS)
    cells, path = results(args.tasks, variants, args.seeds, args.runs, args.out, command=command_line(argv, "results"),
                          fit=not args.no_fit, **network, **_job_options(args))
    print(f"{len(cells)} fit(s) tabulated in {path}")
    return 0


def _results_lobo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from probrul.errors import ConfigError
    from probrul.reports._common import check_output_file, command_line

    if len(args.tasks) != 1:
        raise ConfigError(f"--protocol lobo takes one task file (its settings and data root), got {len(args.tasks)}")
    out = Path(args.out or "reports/lobo.md")
    check_output_file(out)
    template = _load_overridden_task(args.tasks[0], argparse.Namespace(seed=None, variant=None, **{
        name: getattr(args, name) for name in NETWORK_FIELDS}))
    from probrul.pipeline.lobo import results_lobo

    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    argv = ["--protocol", "lobo", args.tasks[0], "--methods", ",".join(methods), "--out", str(out),
            *(["--num-samples", str(args.num_samples)] if args.num_samples != LOBO_DRAWS else []),
            *_network_override_argv(args)]
    rows, path = results_lobo(template, out, command=command_line(argv, "results"), methods=methods, progress=True,
                              num_samples=args.num_samples, **_job_options(args))
    print(f"{sum(bool(r.methods) for r in rows)} of {len(rows)} bearing(s) scored in {path}")
    return 0


def _cmd_predict(args: argparse.Namespace) -> int:
    from pathlib import Path

    from probrul.config import BearingRef
    from probrul.inference.decision import Loss
    from probrul.reports._common import check_output_dir

    loss = Loss.parse(args.loss)
    task = _load_overridden_task(args.task, args, option="--task")
    dataset = task.source[0].dataset
    bearing = (BearingRef.parse_user(args.bearing, dataset) if task.data_layout is not None
               else BearingRef.parse(args.bearing, dataset))
    out = Path("out") / "predict" / bearing.bearing if args.out is None else Path(args.out)
    check_output_dir(out)  # before the pipeline is imported
    from probrul.pipeline.predict import predict

    prediction, json_path, figure = predict(task, bearing, out, at_min=args.at, loss=loss, progress=True,
                                            method=args.method)
    row = {**prediction.row(), "json": str(json_path), "figure": str(figure)}
    if args.json:
        print(json.dumps(row, indent=2))
    else:
        lo, hi = prediction.interval_min
        print(f"{prediction.bearing} at {prediction.now_min:.1f} min: RUL {prediction.point_min:.1f} min "
              f"({prediction.loss}), median {prediction.median_min:.1f}, {prediction.level:.0%} interval "
              f"[{lo:.1f}, {hi:.1f}] by {prediction.method}")
        if prediction.note:
            print(f"note: {prediction.note}")
        print(f"wrote {json_path} and {figure}")
    return 0


def _cmd_phm2012(args: argparse.Namespace) -> int:
    from probrul.pipeline.phm2012 import phm2012
    from probrul.reports._common import command_line

    template = _load_overridden_task(args.task, args, option="--task")
    argv = ["--task", args.task, "--out", args.out]
    for flag, value in (("--variant", args.variant), ("--seed", args.seed)):
        if value is not None:
            argv += [flag, str(value)]
    if args.method != "bddn":
        argv += ["--method", args.method]
    argv += _network_override_argv(args)
    preds, path = phm2012(template, args.out, command=command_line(argv, "phm2012"), progress=True,
                          method=args.method)
    if args.json:
        print(json.dumps([dataclasses.asdict(p) for p in preds], indent=2))
    else:
        print(f"{len(preds)} test bearing(s) scored in {path}")
    return 0


def _cmd_diagnose(args: argparse.Namespace) -> int:
    from probrul.data.readers import bearing_targets
    from probrul.pipeline.diagnose import diagnose_bearing, diagnose_bearings, diagnosis_row

    criticism = CriticismConfig(calibration=criticism_calibration(**given_fields(args, DIAGNOSE_FIELDS)),
                                **given_fields(args, CRITICISM_FIELDS))
    if args.extensions is not None:
        extensions = tuple(e.strip() for e in args.extensions.split(",") if e.strip())
        criticism = dataclasses.replace(criticism, extensions=extensions)
    command = "probrul diagnose " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["diagnose"] else "probrul diagnose ..."
    condition = _condition(args)
    targets = bearing_targets(args.path or [args.data_flag], layout=condition.get("layout"),
                              geometry=condition.get("geometry"))
    if len(targets) > 1:
        if args.json is not None:
            raise ConfigError(f"--json {args.json}: {len(targets)} bearings ({targets[0][0]}, {targets[1][0]}, ...) "
                              f"get a JSON each, in {args.out}/<bearing>.json; drop --json, or pass one bearing")
        summary, rows = diagnose_bearings(targets, criticism, args.out, command=command, read=condition,
                                          **_job_options(args))
        return _job_done(summary, rows, False, "diagnose")
    result, report, json_path = diagnose_bearing(targets[0][1], criticism, args.out, command=command,
                                                 json_path=args.json, **condition)
    _print_rows([diagnosis_row(result.to_json(), report, json_path)], False)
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
    except KeyboardInterrupt:
        print(f"probrul: interrupted; {_kept_after_interrupt(args)}", file=sys.stderr)
        return 130
    except MemoryError:
        print("probrul: error: out of memory; use smaller settings (a shorter --duration-s, fewer --particles "
              "or --ensemble members) or a machine with more memory", file=sys.stderr)
        return 2
    except OSError as exc:  # a disk that filled up, a folder that went read-only mid-run
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"probrul: error: {where}{exc.strerror or exc}; nothing half-written was left (writes are atomic); "
              "free space or fix the permissions and run again", file=sys.stderr)
        return 2


def _kept_after_interrupt(args: argparse.Namespace) -> str:
    """What an interrupted command leaves behind, and how to resume (one clause, for one line)."""
    from pathlib import Path

    from probrul.pipeline.paths import default_cache_dir

    command = getattr(args, "command", None)
    if command == "calibrate" and (args.task is not None or (args.out is not None and Path(args.out).is_dir())):
        where = f"{default_cache_dir() / 'calibration'}" if args.task is not None else args.out
        return (f"kept every finished calibration in {where} (a running one's in its .nc.ckpt); run the same command "
                "again to resume (the finished ones are skipped)")
    if command == "calibrate":
        checkpoint = f"{args.out}.ckpt"
        if Path(checkpoint).is_file():
            return f"kept {checkpoint} (every snapshot done so far); run the same command again to resume from it"
        return "stopped before the first snapshot was checkpointed; nothing was written"
    if command in ("fit", "phm2012", "results"):
        cache = default_cache_dir() / "calibration"
        kept = f"kept the finished calibrations in {cache} (a running one in its .nc.ckpt)"
        if command == "results":
            kept += f" and every finished fit in {args.runs}"
        return f"{kept}; run the same command again to resume (those are read, not redone)"
    return "nothing was written (outputs are written whole, at the end); run the command again"


if __name__ == "__main__":
    sys.exit(main())
