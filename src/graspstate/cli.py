"""The ``graspstate`` command: a thin argparse layer over functions callable from Python.

Each sub-command lives in its own section: an ``_add_<name>`` function that declares the
arguments and a handler that imports lazily (so ``graspstate --help`` stays fast) and calls the
library function.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import Callable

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
                   help="root of a raw-tactile CSV tree to use instead of the tactile JPGs")


def _add_validate(p: argparse.ArgumentParser) -> None:
    _add_data_root(p)
    p.add_argument("--headers-only", action="store_true",
                   help="read image headers only (faster; misses truncated JPGs)")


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
    """Options common to every model family (left out: each family's default)."""
    p.add_argument("--image-size", type=int, help="visual frame side in pixels (default: each model's, 112)")
    p.add_argument("--seq-len", type=int, help="visual frames per window m; tactile uses 2m (default 5)")
    p.add_argument("--modality", choices=["fusion", "visual", "tactile"], help="inputs used (default fusion)")


def _model_options(args) -> dict:
    pairs = {"image_size": args.image_size, "seq_len": args.seq_len, "modality": args.modality}
    return {k: v for k, v in pairs.items() if v is not None}


def _add_models(p: argparse.ArgumentParser) -> None:
    p.add_argument("names", nargs="*", help="models to profile (default: every registered model)")
    _add_model_options(p)
    p.add_argument("--repeats", type=int, default=5, help="timed runs per measurement (median reported)")
    p.add_argument("--no-timing", action="store_true", help="only parameters and FLOPs")
    p.add_argument("--device", default="cpu", help="device for the timings, e.g. cpu or cuda")
    p.add_argument("--threads", type=int, help="intra-op CPU threads for the timings (default: PyTorch's)")
    p.add_argument("--paper", action="store_true", help="print C3D-VTFN's sizes beside the paper's Tables II, IV, V instead")


@command("models", "table of registered models: parameters, FLOPs per sample, CPU latency and throughput")
@arguments(_add_models)
def _models(args) -> int:
    from graspstate.models.profile import format_paper_sizes, print_models

    if args.paper:
        print(format_paper_sizes())
        return 0
    try:
        return print_models(
            args.names,
            repeats=args.repeats,
            timing=not args.no_timing,
            device=args.device,
            threads=args.threads,
            **_model_options(args),
        )
    except ValueError as exc:
        print(f"graspstate models: {exc}", file=sys.stderr)
        return 2


def _add_export(p: argparse.ArgumentParser) -> None:
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", help="checkpoint directory (model.safetensors + config.json)")
    source.add_argument("--model", help="registered model name, exported with fresh weights")
    p.add_argument("--out", required=True, help="ONNX file to write")
    _add_model_options(p)
    p.add_argument("--opset", type=int, default=17, help="ONNX opset version")
    p.add_argument("--no-verify", action="store_true", help="skip the onnxruntime-vs-PyTorch check")


@command("export", "export a model to ONNX and check onnxruntime against PyTorch")
@arguments(_add_export)
def _export(args) -> int:
    from graspstate.models.export import export_command

    try:
        return export_command(
            args.out, checkpoint=args.checkpoint, name=args.model, opset=args.opset, verify=not args.no_verify, **_model_options(args)
        )
    except (ValueError, FileNotFoundError) as exc:
        print(f"graspstate export: {exc}", file=sys.stderr)
        return 2


# ------------------------------------------------------------------ training: train, evaluate, sweep


def _training_errors(fn: Handler) -> Handler:
    """Bad configs, data and checkpoints end with one clear line (exit 2), not a traceback."""

    def wrapped(args) -> int:
        from graspstate.data.layout import DataFormatError
        from graspstate.training.checkpoints import CheckpointMismatchError
        from graspstate.training.config import ConfigError
        from graspstate.training.loop import DatasetError

        try:
            return fn(args)
        except (ConfigError, DatasetError, CheckpointMismatchError, DataFormatError, FileExistsError,
                FileNotFoundError, ValueError) as err:  # ValueError: e.g. an unknown model name
            print(f"graspstate {args.command}: error: {err}", file=sys.stderr)
            return 2

    wrapped.add = fn.add
    return wrapped


def _add_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", help="dataset root in the GSA layout")
    p.add_argument("--model", help="registered model name (see 'graspstate models')")
    p.add_argument("--out", required=True, help="run folder (checkpoints, logs, split, stats)")
    p.add_argument("--config", help="YAML file of TrainConfig keys; flags override it")
    p.add_argument("--preset", choices=("default", "paper"),
                   help="paper: the paper's values verbatim (Adam lr 1e-7, batch 8, the reference's per-object "
                        "start offsets); default: lr 1e-4, no offset")
    p.add_argument("--interval-mode", choices=("window-step", "frame-step"),
                   help="what --interval steps: window starts (the reference's reading, default) or frames in a window")
    p.add_argument("--resume", action="store_true", help="continue from the run's 'last' checkpoint")
    for flag, kind in (("--epochs", int), ("--batch-size", int), ("--lr", float), ("--seed", int),
                       ("--length", int), ("--interval", int), ("--image-size", int), ("--num-workers", int),
                       ("--patience", int), ("--checkpoint-every-steps", int), ("--data-fraction", float)):
        p.add_argument(flag, type=kind)
    p.add_argument("--device", choices=("auto", "cpu", "cuda"))
    p.add_argument("--cache-dir", help="packed uint8 frame cache (decode each case once)")
    p.add_argument("--test-objects", nargs="+", help="objects held out for test (default: the reference's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


@command("train", "train a model; select on validation, score test once (torchrun for several processes)")
@_training_errors
@arguments(_add_train)
def _train(args) -> int:
    from graspstate.training.api import resolve_config, train

    keys = ("data", "model", "preset", "epochs", "batch_size", "lr", "seed", "length", "interval", "interval_mode",
            "image_size",
            "num_workers", "patience", "checkpoint_every_steps", "data_fraction", "device", "cache_dir", "test_objects")
    config = resolve_config(args.config, args.out, args.resume, **{k: getattr(args, k) for k in keys})
    result = train(config, args.out, resume=args.resume, progress=not args.no_progress)
    if result.test is not None:
        t = result.test
        print(f"{args.out}: best epoch {result.best_epoch} (validation F1 {100 * result.best_val.get('f1', 0):.2f}%); "
              f"test accuracy {100 * t.accuracy:.2f}%, precision {100 * t.precision:.2f}%, "
              f"recall {100 * t.recall:.2f}%, F1 {100 * t.f1:.2f}%"
              + ("; stopped early" if result.stopped_early else ""))
    return 0


def _add_evaluate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", required=True, help="run folder written by 'graspstate train'")
    p.add_argument("--data", help="dataset root (default: the one the run was trained on)")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--no-progress", action="store_true")


@command("evaluate", "score a run's best model: macro P/R/F1, per class, confusion PNG, size, FLOPs, latency")
@_training_errors
@arguments(_add_evaluate)
def _evaluate(args) -> int:
    from pathlib import Path

    from graspstate.training.evaluate import evaluate_run

    evaluate_run(args.run, args.data, args.split, progress=not args.no_progress)
    print((Path(args.run) / f"eval_{args.split}.md").read_text(), end="")
    return 0


def _add_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument("--table", required=True, nargs="+", choices=("length", "interval", "image-size", "modality", "all"))
    p.add_argument("--data", required=True, help="dataset root in the GSA layout")
    p.add_argument("--out", required=True, help="folder for the runs, tables and figures")
    p.add_argument("--model", help="model of every column (default: the config's, else the paper's c3d_vtfn)")
    p.add_argument("--config", help="YAML TrainConfig every column starts from")
    p.add_argument("--scale", default="full",
                   help="full | cpu | tiny, or epochs=N,fraction=F,image_cap=S (printed in every table)")
    p.add_argument("--cache-dir", help="packed uint8 frame cache")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="one column after another here, or every column as a task on a Ray cluster")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local one)")
    p.add_argument("--task-cpus", type=float, default=1, help="CPUs each column's Ray task asks for")
    p.add_argument("--task-gpus", type=float, default=0, help="GPUs each column's Ray task asks for (e.g. 1 or 0.5)")
    p.add_argument("--no-progress", action="store_true")


@command("sweep", "the paper's ablation Tables II-V: train every setting, tables beside the paper's numbers")
@_training_errors
@arguments(_add_sweep)
def _sweep(args) -> int:
    from graspstate.training.api import resolve_config
    from graspstate.training.sweep import SweepScale, sweep

    scale = SweepScale.parse(args.scale)
    base = resolve_config(args.config, args.out, False, data=args.data, model=args.model, cache_dir=args.cache_dir)
    for path in sweep(base, args.table, args.out, scale, progress=not args.no_progress, executor=args.executor,
                      address=args.address, task_cpus=args.task_cpus, task_gpus=args.task_gpus).values():
        print(path.read_text())
    return 0


# ------------------------------------------------------------------ sim: simulate

def _add_simulate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="dataset root to write (or resume) in the GSA layout")
    p.add_argument("--objects", nargs="+", default=None, help="catalogue object names (default: all 16)")
    p.add_argument("--trials-per-object", type=int, default=60)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1,
                   help="parallel worker processes (with --executor ray and no --address: the local cluster's CPUs)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local processes, or the trials spread over a Ray cluster's workers (same bytes)")
    p.add_argument("--address", default=None, help="Ray cluster address (ray start --head prints it; 'auto')")
    p.add_argument("--image-size", type=int, default=112, help="wrist-camera frame size in pixels (square)")
    p.add_argument("--held-out", nargs="*", default=None,
                   help="objects kept out of training (default: the catalogue's three)")
    p.add_argument("--catalogue", default=None, help="object catalogue YAML (default: the packaged one)")
    p.add_argument("--trial-config", default=None, help="YAML of TrialConfig fields (timing, thresholds)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


@command("simulate", "generate (or resume) a simulated GSA dataset with physics labels")
@arguments(_add_simulate)
def _simulate(args) -> int:
    from graspstate.sim.generate import GenerateOptions, format_summary, simulate
    from graspstate.sim.objects import load_catalogue
    from graspstate.sim.trial import TrialConfig

    options = GenerateOptions(
        trials_per_object=args.trials_per_object, seed=args.seed, workers=args.workers,
        image_size=args.image_size, held_out=None if args.held_out is None else tuple(args.held_out),
        progress=not args.no_progress, executor=args.executor, address=args.address,
    )
    config = TrialConfig.from_yaml(args.trial_config) if args.trial_config else TrialConfig()
    rows = simulate(args.out, args.objects, options, config, load_catalogue(args.catalogue))
    print(format_summary(rows))
    return 0


# ------------------------------------------------------------------ control: control, demo

def _add_control(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", required=True, help="training run folder (best/, stats.json, split.json)")
    p.add_argument("--object", help="one catalogue object; omit for the batch over the run's held-out objects")
    p.add_argument("--start", choices=["sliding", "excessive"], help="preset (default: both in batch mode)")
    p.add_argument("--controller", action="append", choices=["hold", "paper", "paper-corrected", "adaptive"],
                   help="repeatable; default: adaptive for one object, paper, paper-corrected and adaptive in batch mode")
    p.add_argument("--out", help="output folder (default: RUN/control)")
    p.add_argument("--force-quantum", type=float, help="quantise force commands (2 = the older RG2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--view", metavar="F.rrd|spawn|URL", help="live view to Rerun: a .rrd file, a spawned viewer or a gRPC URL")


@command("control", "closed-loop grasp adjustment in the simulator, with and without adjustment (PNG + JSON)")
@arguments(_add_control)
def _control(args) -> int:
    from graspstate.control.experiments import ExperimentConfig

    try:
        return _control_run(args, ExperimentConfig(force_quantum_n=args.force_quantum, seed=args.seed))
    except (ValueError, KeyError, FileNotFoundError) as exc:
        print(f"graspstate control: {exc}", file=sys.stderr)
        return 2


def _control_run(args, config) -> int:
    from graspstate.control.experiments import DEFAULT_CONTROLLERS, STARTS, run_batch, run_control, summary_markdown

    if args.object:
        if not args.start:
            print("--start sliding|excessive is required with --object", file=sys.stderr)
            return 2
        if args.controller and len(args.controller) > 1:
            print("one --controller with --object (its run is drawn against the one without adjustment)", file=sys.stderr)
            return 2
        with _view(args.view) as view:
            result = run_control(args.run, args.object, args.start, (args.controller or ["adaptive"])[0], args.out,
                                 config, view=view)
        for row in result["scores"]:
            print(row)
        print(f"plot: {result['png']}\ntraces: {result['json']}")
        return 0
    starts = [args.start] if args.start else list(STARTS)
    with _view(args.view) as view:
        result = run_batch(args.run, None, starts, args.controller or list(DEFAULT_CONTROLLERS), args.out, config,
                           view=view)
    print(summary_markdown(result["summary"]))
    print(f"plots: {', '.join(result['pngs'])}")
    return 0


def _add_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", help="output folder (default runs/demo)")
    p.add_argument("--config", help="YAML of DemoConfig keys (scale of the job)")


@command("demo", "the main job: simulate, train, evaluate, closed loop, one report")
@arguments(_add_demo)
def _demo(args) -> int:
    from graspstate.app.demo import DemoConfig, run_demo

    overrides = {"out": args.out} if args.out else {}
    try:
        config = DemoConfig.from_yaml(args.config, **overrides) if args.config else DemoConfig(**overrides)
    except ValueError as exc:
        print(f"graspstate demo: {exc}", file=sys.stderr)
        return 2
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
            print(f"graspstate {name}: {exc}", file=sys.stderr)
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
    p.add_argument("--object", action="append", help="repeatable; default: the run's held-out objects")
    p.add_argument("--start", choices=["sliding", "excessive"], help="preset (default: both)")
    p.add_argument("--controller", action="append", choices=["hold", "paper", "paper-corrected", "adaptive"],
                   help="repeatable; default paper, paper-corrected and adaptive (each drawn against hold)")
    p.add_argument("--out", help="output folder (default RUN/live)")
    p.add_argument("--seed", type=int, default=0, help="the twin's scene seed (as graspstate control's)")
    p.add_argument("--view", metavar="F.rrd|spawn|URL", help="live view to Rerun: a .rrd file, a spawned viewer or a gRPC URL")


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
    p.add_argument("--image-size", type=int, default=112, help="camera frames are cropped and resized to this (default 112)")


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
    p.add_argument("--config", help="twin.yaml (its twin: mapping; default: TwinConfig's defaults)")
    p.add_argument("--ports-file", help="write the bound ports here as JSON (useful with port 0)")
    p.add_argument("--duration", type=float, help="serve this many seconds, then exit (default: until Ctrl-C)")
    p.add_argument("--view", metavar="F.rrd|spawn|URL", help="log the twin's camera, taxels and true state to Rerun")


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



def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="graspstate", description=__doc__.splitlines()[0])
    from graspstate import __version__

    parser.add_argument("--version", action="version", version=f"graspstate {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text, add, fn in _COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        add(p)
        p.set_defaults(_handler=fn)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_handler", None):
        parser.print_help()
        return 2
    try:
        return int(args._handler(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
