"""The ``graspstate`` command: a thin argparse layer over functions callable from Python.

Each sub-command lives in its own section: an ``_add_<name>`` function that declares the
arguments and a handler that calls the library function. A command's options come from its config
dataclass (:func:`graspstate.config.add_config_arguments`: one flag per field, with the field's
help and default), so a new config field is a new flag without a second edit. Only the command
being run declares its arguments (and imports its configs), so ``graspstate --help`` stays fast.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path
from typing import Callable

from graspstate.config import add_config_arguments, given_arguments
from graspstate.errors import EXIT_USER_ERROR, UserError, check_output_file, check_output_folder, describe

Handler = Callable[[argparse.Namespace], int]
_COMMANDS: list[tuple[str, str, Callable[[argparse.ArgumentParser], None], Handler]] = []


def command(name: str, help: str):
    """Register ``fn(args) -> exit code`` as sub-command ``name``; its arguments come from ``fn.add``."""

    def wrap(fn):
        _COMMANDS.append((name, help, getattr(fn, "add", lambda p: None), fn))
        return fn

    return wrap


def arguments(adder: Callable[[argparse.ArgumentParser], None]):
    def wrap(fn):
        fn.add = adder
        return fn

    return wrap


# Each concern owns one section below. Pattern:
#
#   def _add_info(p: argparse.ArgumentParser) -> None:
#       p.add_argument("root")
#
#   @command("info", "table of objects, cases per label, frames per case, rates")
#   @arguments(_add_info)
#   def _info(args) -> int:
#       from graspstate.data.summary import print_info   # lazy import
#       return print_info(args.root)

# ------------------------------------------------------------------ data: info, validate


def _add_data_root(p: argparse.ArgumentParser) -> None:
    p.add_argument("root", help="dataset root: <root>/<object>/<width>_<force>_<label>/")
    p.add_argument("--tactile-csv", default=None, metavar="DIR",
                   help="root of a raw-tactile CSV tree to use instead of the tactile JPGs (default: the JPGs)")


def _add_validate(p: argparse.ArgumentParser) -> None:
    _add_data_root(p)
    p.add_argument("--headers-only", action="store_true",
                   help="read image headers only: faster, misses truncated JPGs (default: decode every image)")


@command("validate", "check a GSA-layout dataset and list every problem (non-zero exit when any)")
@arguments(_add_validate)
def _validate(args) -> int:
    from graspstate.data.validate import run_validate

    return run_validate(args.root, decode=not args.headers_only, tactile_csv=args.tactile_csv)


@command("info", "table of objects, cases per label, frames per case, measured rates")
@arguments(_add_data_root)
def _info(args) -> int:
    from graspstate.data.summary import print_info

    return print_info(args.root, tactile_csv=args.tactile_csv)


# ------------------------------------------------------------------ models: models, export


def _add_model_options(p: argparse.ArgumentParser) -> None:
    """Options common to every model family (left out: each family's own default)."""
    from graspstate.models.base import ModelConfig

    p.add_argument("--config", help="YAML mapping of model options (any family's); flags override it (default: none)")
    add_config_arguments(p, ModelConfig, title="model options (every family; left out: the family's default)")


def _model_options(args) -> dict:
    """``--config``'s model options with the flags given over them (checked by the family's config)."""
    import yaml

    from graspstate.models.base import ModelConfig

    loaded = {}
    if args.config:
        try:
            loaded = yaml.safe_load(Path(args.config).read_text()) or {}
        except (OSError, yaml.YAMLError) as err:
            raise ValueError(f"{args.config}: cannot read the model options ({err})") from None
        if not isinstance(loaded, dict):
            raise ValueError(f"{args.config}: expected a mapping of model options, got {type(loaded).__name__}")
    return {**loaded, **given_arguments(args, ModelConfig)}


def _add_models(p: argparse.ArgumentParser) -> None:
    p.add_argument("names", nargs="*", help="models to profile (default: every registered model)")
    _add_model_options(p)
    p.add_argument("--repeats", type=int, default=5, help="timed runs per measurement, median reported (default: 5)")
    p.add_argument("--no-timing", action="store_true", help="only parameters and FLOPs (default: timed too)")
    p.add_argument("--device", default="cpu", help="device for the timings, e.g. cpu or cuda (default: cpu)")
    p.add_argument("--threads", type=int, help="intra-op CPU threads for the timings (default: PyTorch's)")
    p.add_argument("--paper", action="store_true",
                   help="print C3D-VTFN's sizes beside the paper's Tables II, IV, V instead (default: off)")


@command("models", "table of registered models: parameters, FLOPs per sample, CPU latency and throughput")
@arguments(_add_models)
def _models(args) -> int:
    from graspstate.models.profile import format_paper_sizes, print_models

    if args.paper:
        print(format_paper_sizes())
        return 0
    return print_models(
        args.names,
        repeats=args.repeats,
        timing=not args.no_timing,
        device=args.device,
        threads=args.threads,
        **_model_options(args),
    )


def _add_export(p: argparse.ArgumentParser) -> None:
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", help="checkpoint directory: model.safetensors + config.json (default: none)")
    source.add_argument("--model", help="registered model name, exported with fresh weights (default: none)")
    p.add_argument("--out", required=True, help="ONNX file to write (required)")
    _add_model_options(p)
    p.add_argument("--opset", type=int, default=17, help="ONNX opset version (default: 17)")
    p.add_argument("--no-verify", action="store_true", help="skip the onnxruntime-vs-PyTorch check (default: check)")


@command("export", "export a model to ONNX and check onnxruntime against PyTorch")
@arguments(_add_export)
def _export(args) -> int:
    from graspstate.models.export import export_command

    check_output_file(args.out, "ONNX file")
    return export_command(
        args.out, checkpoint=args.checkpoint, name=args.model, opset=args.opset, verify=not args.no_verify, **_model_options(args)
    )


# ------------------------------------------------------------------ training: train, evaluate, sweep


def _add_train(p: argparse.ArgumentParser) -> None:
    from graspstate.training.config import TrainConfig

    p.add_argument("--out", required=True, help="run folder: checkpoints, logs, split, stats (required)")
    p.add_argument("--config", help="YAML of TrainConfig keys; flags override it (default: none)")
    p.add_argument("--resume", action="store_true", help="continue from the run's 'last' checkpoint (default: off)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (default: shown)")
    add_config_arguments(p, TrainConfig, defaults=TrainConfig.preset_defaults, title="TrainConfig (over --config)")


def _train_config(args, resume: bool = False):
    """``--config`` (or, resuming, the run's own) with the TrainConfig flags given over it."""
    from graspstate.training.api import resolve_config
    from graspstate.training.config import TrainConfig

    return resolve_config(args.config, args.out, resume, **given_arguments(args, TrainConfig))


def _pad_redraw(root, share: float):
    """The simulator's pad for ``TrainConfig.tactile_redraw`` (imported only when a run uses it)."""
    from graspstate.sim.sensors import PadRedraw

    return PadRedraw.for_dataset(root, share)


@command("train", "train a model; select on validation, score test once (torchrun for several processes)")
@arguments(_add_train)
def _train(args) -> int:
    from graspstate.training.api import train

    check_output_folder(args.out, "run folder")
    result = train(_train_config(args, args.resume), args.out, resume=args.resume, progress=not args.no_progress,
                   tactile_redraw=_pad_redraw)
    if result.test is not None:
        t = result.test
        print(f"{args.out}: best epoch {result.best_epoch} (validation F1 {100 * result.best_val.get('f1', 0):.2f}%); "
              f"test accuracy {100 * t.accuracy:.2f}%, precision {100 * t.precision:.2f}%, "
              f"recall {100 * t.recall:.2f}%, F1 {100 * t.f1:.2f}%"
              + ("; stopped early" if result.stopped_early else ""))
    return 0


def _add_evaluate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", required=True, help="run folder written by 'graspstate train' (required)")
    p.add_argument("--data", help="dataset root (default: the one the run was trained on)")
    p.add_argument("--split", default="test", choices=("train", "val", "test"), help="split scored (default: test)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (default: shown)")


@command("evaluate", "score a run's best model: macro P/R/F1, per class, confusion PNG, size, FLOPs, latency")
@arguments(_add_evaluate)
def _evaluate(args) -> int:
    from graspstate.training.evaluate import evaluate_run

    report = evaluate_run(args.run, args.data, args.split, progress=not args.no_progress)
    tag = args.split if report.get("split") != "all" else (Path(args.data).name or "data")
    print((Path(args.run) / f"eval_{tag}.md").read_text(), end="")
    return 0


def _add_sweep(p: argparse.ArgumentParser) -> None:
    from graspstate.training.config import TrainConfig
    from graspstate.training.sweep import TABLES

    p.add_argument("--table", required=True, nargs="+", choices=(*TABLES, "all"), help="tables to run (required)")
    p.add_argument("--out", required=True, help="folder for the runs, tables and figures (required)")
    p.add_argument("--config", help="YAML TrainConfig every column starts from; flags override it (default: none)")
    p.add_argument("--scale", default="full",
                   help="full | cpu | tiny, or epochs=N,fraction=F,image_cap=S, printed in every table (default: full)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="one column after another here, or every column as a task on a Ray cluster (default: local)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local one)")
    p.add_argument("--task-cpus", type=float, default=1, help="CPUs each column's Ray task asks for (default: 1)")
    p.add_argument("--task-gpus", type=float, default=0,
                   help="GPUs each column's Ray task asks for, e.g. 1 or 0.5 (default: 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (default: shown)")
    add_config_arguments(p, TrainConfig, defaults=TrainConfig.preset_defaults, title="TrainConfig of every column")


@command("sweep", "the paper's ablation Tables II-V: train every setting, tables beside the paper's numbers")
@arguments(_add_sweep)
def _sweep(args) -> int:
    from graspstate.training.sweep import SweepScale, sweep

    check_output_folder(args.out, "sweep folder")
    scale = SweepScale.parse(args.scale)
    for path in sweep(_train_config(args), args.table, args.out, scale, progress=not args.no_progress,
                      executor=args.executor, address=args.address, task_cpus=args.task_cpus,
                      task_gpus=args.task_gpus).values():
        print(path.read_text())
    return 0


# ------------------------------------------------------------------ sim: simulate

def _add_trial_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trial-config", help="YAML of sim.trial.TrialConfig fields: timing, thresholds, sensor, camera "
                                           "(default: the simulator's defaults)")


def _trial_config(args):
    from graspstate.sim.trial import TrialConfig

    return TrialConfig.from_yaml(args.trial_config) if args.trial_config else TrialConfig()


def _add_simulate(p: argparse.ArgumentParser) -> None:
    from graspstate.sim.generate import GenerateOptions

    p.add_argument("--out", required=True, help="dataset root to write (or resume) in the GSA layout (required)")
    p.add_argument("--objects", nargs="+", default=None, help="catalogue object names (default: all of them)")
    p.add_argument("--catalogue", default=None, help="object catalogue YAML (default: the packaged one)")
    p.add_argument("--config", help="YAML of GenerateOptions keys; flags override it (default: none)")
    _add_trial_config(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars (default: shown)")
    add_config_arguments(p, GenerateOptions, title="GenerateOptions (over --config)")


@command("simulate", "generate (or resume) a simulated GSA dataset with physics labels")
@arguments(_add_simulate)
def _simulate(args) -> int:
    from graspstate.sim.generate import GenerateOptions, format_summary, simulate
    from graspstate.sim.objects import load_catalogue

    check_output_folder(args.out, "dataset folder")
    given = {**given_arguments(args, GenerateOptions), "progress": not args.no_progress}
    options = GenerateOptions.from_yaml(args.config, **given) if args.config else GenerateOptions(**given)
    rows = simulate(args.out, args.objects, options, _trial_config(args), load_catalogue(args.catalogue))
    print(format_summary(rows))
    return 0


# ------------------------------------------------------------------ sim: fit-sensor

def _add_fit_sensor(p: argparse.ArgumentParser) -> None:
    p.add_argument("root", help="real raw-tactile CSV tree: <root>/<object>/<case>/tactile_raw/<case>.csv")
    p.add_argument("--out", default=None, metavar="PARAMS.yaml",
                   help="write the fitted parameters here; the simulator's is src/graspstate/sim/xela_fit.yaml (default: print only)")


@command("fit-sensor", "fit the simulated pad's sensor model and clock to real raw-tactile CSVs")
@arguments(_add_fit_sensor)
def _fit_sensor(args) -> int:
    from graspstate.sim.sensor_fit import fit_sensor, format_fit, write_fit

    fit = fit_sensor(args.root)
    print(format_fit(fit))
    if args.out:
        print(f"wrote {write_fit(fit, args.out)}")
    return 0


def _add_compare(p: argparse.ArgumentParser) -> None:
    p.add_argument("sim_root", help="simulated dataset (GSA layout)")
    p.add_argument("real_root", help="real recordings (GSA layout or raw-tactile CSV tree)")
    p.add_argument("--out", default=None, help="output folder (default: SIM_ROOT/compare)")


@command("compare", "per label, simulated vs real tactile statistics (markdown, JSON, time-course PNG)")
@arguments(_add_compare)
def _compare(args) -> int:
    from pathlib import Path

    from graspstate.sim.compare import format_markdown, run_compare

    out = Path(args.out) if args.out else Path(args.sim_root) / "compare"
    result = run_compare(args.sim_root, args.real_root, out)
    print(format_markdown(result))
    print(f"wrote {out / 'compare.md'}, {out / 'compare.json'}, {result['timecourse_png']}")
    return 0


# ------------------------------------------------------------------ control: control, demo

def _add_control(p: argparse.ArgumentParser) -> None:
    from graspstate.control.experiments import ExperimentConfig, STARTS
    from graspstate.control.policies import list_controllers

    p.add_argument("--run", required=True, help="training run folder: best/, stats.json, split.json (required)")
    p.add_argument("--object", help="one catalogue object (default: the batch over the run's held-out objects)")
    p.add_argument("--start", choices=STARTS, help="starting preset (default: both in batch mode; required with --object)")
    p.add_argument("--controller", action="append", choices=list_controllers(),
                   help="repeatable (default: adaptive for one object; paper, paper-corrected and adaptive in batch mode)")
    p.add_argument("--out", help="output folder (default: RUN/control)")
    p.add_argument("--config", help="YAML of ExperimentConfig keys; flags override it (default: none)")
    _add_trial_config(p)
    add_config_arguments(p, ExperimentConfig, title="ExperimentConfig (over --config)")
    p.add_argument("--view", metavar="F.rrd|spawn|URL",
                   help="live view to Rerun: a .rrd file, a spawned viewer or a gRPC URL (default: none)")


@command("control", "closed-loop grasp adjustment in the simulator, with and without adjustment (PNG + JSON)")
@arguments(_add_control)
def _control(args) -> int:
    from graspstate.control.experiments import ExperimentConfig

    given = given_arguments(args, ExperimentConfig)
    config = ExperimentConfig.from_yaml(args.config, **given) if args.config else ExperimentConfig(**given)
    return _control_run(args, config, _trial_config(args))


def _control_run(args, config, trial_config) -> int:
    from graspstate.control.experiments import DEFAULT_CONTROLLERS, STARTS, run_batch, run_control, summary_markdown

    if args.object:
        if not args.start:
            raise UserError("--start", "sliding|excessive is required with --object")
        if args.controller and len(args.controller) > 1:
            raise UserError("--controller", "one with --object (its run is drawn against the one without adjustment)")
        with _view(args.view) as view:
            result = run_control(args.run, args.object, args.start, (args.controller or ["adaptive"])[0], args.out,
                                 config, trial_config, view=view)
        for row in result["scores"]:
            print(row)
        print(f"plot: {result['png']}\ntraces: {result['json']}")
        return 0
    starts = [args.start] if args.start else list(STARTS)
    with _view(args.view) as view:
        result = run_batch(args.run, None, starts, args.controller or list(DEFAULT_CONTROLLERS), args.out, config,
                           trial_config, view=view)
    print(summary_markdown(result["summary"]))
    print(f"plots: {', '.join(result['pngs'])}")
    return 0


def _add_demo(p: argparse.ArgumentParser) -> None:
    from graspstate.app.demo import DemoConfig

    p.add_argument("--config", help="YAML of DemoConfig keys (the scale of the job); flags override it (default: none)")
    add_config_arguments(p, DemoConfig, title="DemoConfig (over --config)")


@command("demo", "the main job: simulate, train, evaluate, closed loop, one report")
@arguments(_add_demo)
def _demo(args) -> int:
    from graspstate.app.demo import DemoConfig, run_demo

    given = given_arguments(args, DemoConfig)
    config = DemoConfig.from_yaml(args.config, **given) if args.config else DemoConfig.from_dict(given, "command line")
    run_demo(config)
    return 0


# ------------------------------------------------------------------ rig: live, record, twin


def _rig_errors(name: str, fn: Handler) -> Handler:
    """A rig that cannot be used (unreachable, busy, bad config) is one line on stderr, exit 2."""

    def wrapped(args) -> int:
        from graspstate.hardware.transport import RigError

        try:
            return fn(args)
        except (RigError, ValueError, KeyError, FileNotFoundError) as exc:
            print(f"graspstate {name}: error: {exc}", file=sys.stderr)  # the format of cli.main's handler
            return 2

    return wrapped


@contextlib.contextmanager
def _view(target: str | None):
    """The Rerun live view of ``--view`` (None without it), closed whatever happens."""
    if not target:
        yield None
        return
    from graspstate.rig.view import LiveView

    with LiveView(target) as view:
        yield view


def _add_live(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", required=True, help="rig.yaml (or the twin's twin.yaml)")
    p.add_argument("--run", required=True, help="training run folder (best/, stats.json, split.json)")
    p.add_argument("--object", action="append", help="repeatable (default: the run's held-out objects)")
    p.add_argument("--start", choices=["sliding", "excessive"], help="preset (default: both)")
    p.add_argument("--controller", action="append", choices=["hold", "paper", "paper-corrected", "adaptive"],
                   help="repeatable, each drawn against hold (default: paper, paper-corrected and adaptive)")
    p.add_argument("--out", help="output folder (default: RUN/live)")
    p.add_argument("--seed", type=int, default=0, help="the twin's scene seed, as graspstate control's (default: 0)")
    p.add_argument("--view", metavar="F.rrd|spawn|URL", help="live view to Rerun: a .rrd file, a spawned viewer or a gRPC URL (default: none)")


@command("live", "closed-loop grasp adjustment on a rig (real or twin): Figs. 7-8 curves (PNG + JSON)")
@arguments(_add_live)
def _live(args) -> int:
    return _rig_errors("live", _live_run)(args)


def _live_run(args) -> int:
    from pathlib import Path

    from graspstate.control.experiments import DEFAULT_CONTROLLERS, STARTS, ExperimentConfig, summary_markdown
    from graspstate.rig.config import RigConfig
    from graspstate.rig.live import run_live
    from graspstate.runs import load_run

    rig = RigConfig.from_yaml(args.rig)
    loaded = load_run(args.run)
    with _view(args.view) as view:
        result = run_live(rig, loaded, args.object, [args.start] if args.start else list(STARTS),
                          args.controller or list(DEFAULT_CONTROLLERS), Path(args.out) if args.out else loaded.path / "live",
                          ExperimentConfig(force_quantum_n=rig.rg2.force_quantum_n, seed=args.seed), view=view)
    if result["summary"]:
        print(summary_markdown(result["summary"]))
    tick = result["loop_tick"]
    if tick:
        print(f"loop tick (sensor read -> command sent): median {tick['median_ms']:.2f} ms, p95 {tick['p95_ms']:.2f} ms")
    print(f"plots: {', '.join(result['pngs'])}")
    return 0


def _add_record(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", required=True, help="rig.yaml (or the twin's twin.yaml)")
    p.add_argument("--presets", required=True, help="presets.yaml: per object, the widths/forces (and labels) to record")
    p.add_argument("--out", required=True, help="dataset root (GSA layout); existing cases are kept and skipped")
    p.add_argument("--image-size", type=int, default=112, help="camera frames are cropped and resized to this (default: 112)")


@command("record", "grasp-and-lift trials at preset widths/forces on a rig, written atomically in the GSA layout")
@arguments(_add_record)
def _record(args) -> int:
    return _rig_errors("record", _record_run)(args)


def _record_run(args) -> int:
    from graspstate.rig.config import RigConfig
    from graspstate.rig.record import record

    rows = record(RigConfig.from_yaml(args.rig), args.presets, args.out, args.image_size)
    written = sum(1 for r in rows if r.get("path"))
    print(f"{written} case(s) written, {sum(1 for r in rows if r.get('skipped'))} already there, "
          f"{sum(1 for r in rows if r.get('fault'))} failed; root {args.out}")
    return 0 if not any(r.get("fault") for r in rows) else 1


def _add_twin(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="twin.yaml, its twin: mapping (default: TwinConfig's defaults)")
    p.add_argument("--ports-file", help="write the bound ports here as JSON, useful with port 0 (default: not written)")
    p.add_argument("--duration", type=float, help="serve this many seconds, then exit (default: until Ctrl-C)")
    p.add_argument("--view", metavar="F.rrd|spawn|URL", help="log the twin's camera, taxels and true state to Rerun (default: no view)")


@command("twin", "the digital twin: the MuJoCo rig in real time over the rig's protocols (XELA, RG2, camera, arm)")
@arguments(_add_twin)
def _twin(args) -> int:
    return _rig_errors("twin", _twin_run)(args)


def _twin_run(args) -> int:
    from graspstate.rig.twin import TwinConfig, load_twin_config, serve_twin

    config = load_twin_config(args.config) if args.config else TwinConfig()
    with _view(args.view) as view:
        stats = serve_twin(config, args.ports_file, args.duration, view=view)
    print("twin stopped: " + ", ".join(f"{k} {v}" for k, v in stats.items()))
    return 0


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv``, only the command named there declares its (config-made) arguments."""
    from graspstate import __version__

    parser = argparse.ArgumentParser(prog="graspstate", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"graspstate {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    named = next((a for a in argv if not a.startswith("-")), None) if argv is not None else None
    for name, help_text, add, fn in _COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        if argv is None or name == named:
            add(p)
        p.set_defaults(_handler=fn)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_handler", None):
        parser.print_help()
        return 2
    try:
        return int(args._handler(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # the one place a user error becomes one line instead of a traceback
        line = describe(err)
        if line is None or os.environ.get("GRASPSTATE_TRACEBACK"):  # a bug, or asked for the traceback
            raise
        print(f"graspstate {args.command}: error: {line}", file=sys.stderr)
        return EXIT_USER_ERROR


if __name__ == "__main__":
    raise SystemExit(main())
