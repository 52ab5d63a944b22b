"""Closed-loop grasp adjustment in the simulator: the paper's section IV-C (Figs. 7-8) made runnable.

One trial: the simulated gripper starts from a preset that slips (``sliding``: the paper's 5 N at a
width just wider than the object, like its 66 mm on a bottle) or crushes (``excessive``: the paper's
32 N with the width target twice the damage limit inside the object, like its 48 mm), lifts, and at
every camera tick the streaming assessor judges the newest window and, once the lift has begun
(``ExperimentConfig.adjust_before_lift``), the controller adjusts the command. The same preset is also run without adjustment (``hold``), as the paper's dashed curves.

Every (object, start) gets ``ExperimentConfig.draws`` trials, each with its own scene and sensor
draw (:func:`session_seed`: the colours, size jitter and the taxel pad's per-trial gains, ratios and
dead channels that the simulator draws per trial); all controllers of one draw share it, so they
are compared on the same grasp. The draws matter: whether the assessor recognises a state can hang
on the pad's draw (docs/control.md, "One draw per seed"), and one seed shared by every trial made a
batch's figures one draw's verdict.

Live frames go through the dataset's JPEG encoding (quality 95, the layout's) before the assessor,
so the model sees what it was trained on. Scores per trial:

- **success** (judged at the end of the trial): the object is carried (lifted by at least half the
  lift), not slipping at the last tick, and squeezed no more than its damage limit;
- **clean**: the stricter physics label of the whole trial is ``appropriate`` (never slipped past the
  simulator's slip threshold, never squeezed past the damage limit, not even before the controller
  caught it);
- **time to appropriate**: seconds from the first camera tick until the true state becomes
  ``appropriate`` and stays so to the end (None if it does not settle);
- **agreement**: share of assessed ticks during lift and hold whose predicted state equals the
  simulator's instantaneous true state (before the lift nothing can slip, so those ticks are not
  scored).
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import torch
from tqdm import tqdm

from graspstate import atomic
from graspstate.control.assessor import AssessorConfig, GraspStateAssessor
from graspstate.config import Config, ConfigError, option
from graspstate.control.policies import AdaptiveConfig, Controller, create_controller
from graspstate.data.layout import jpeg_roundtrip
from graspstate.domain import LABELS, GripperLimits
from graspstate.runs import Run, load_run
from graspstate.sim.generate import trial_seed
from graspstate.sim.objects import load_catalogue
from graspstate.sim.sensors import tactile_to_image
from graspstate.sim.trial import GraspSession, TrialConfig

STARTS = ("sliding", "excessive")
DEFAULT_CONTROLLERS = ("paper", "paper-corrected", "adaptive")
LIFT_PHASES = (2, 3)  # sim.trial.PHASES: approach, close, lift, hold
# trial indices of the closed loop's sessions in sim.generate.trial_seed: far from the generator's
# (trials 0..n, plans 10_000+, calibration 1_000_000+), so a loop trial never replays a training one
_LOOP_INDEX = 2_000_000
_MAX_DRAWS = 1000


def session_seed(seed: int, object_name: str, start: str, draw: int = 0) -> int:
    """The simulator seed of draw ``draw`` of ``start`` on ``object_name``: its own scene and sensor
    draw per (object, start, draw), a pure function of them (shared by every controller of the draw,
    and by ``graspstate live`` on the twin, so both run the same grasps)."""
    if start not in STARTS:
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")
    if not 0 <= draw < _MAX_DRAWS:
        raise ValueError(f"draw must be in 0..{_MAX_DRAWS - 1}, got {draw!r}")
    return trial_seed(seed, object_name, _LOOP_INDEX + _MAX_DRAWS * STARTS.index(start) + draw)


@dataclass(frozen=True)
class ExperimentConfig(Config):
    """Presets, rendering and seeds of the closed-loop trials (``graspstate control --config``)."""

    sliding_force_n: float = option(5.0, "force of the sliding start (N)", gt=0)
    sliding_width_margin_mm: float = option(2.0, "width target of the sliding start: this much wider than the object (mm)")
    excessive_force_n: float = option(32.0, "force of the excessive start (N)", gt=0)
    excessive_squeeze_limits: float = option(
        2.0, "width target of the excessive start: this many damage limits inside the object", gt=0)
    camera_size: int | None = option(None, "camera frame side as rendered, in pixels (default: the model's input size)",
                                     min=8)
    jpeg_quality: int | None = option(95, "JPEG round trip of live frames, as the dataset stores them (null: raw)",
                                      min=1, max=100)
    force_quantum_n: float | None = option(None, "quantise force commands to this step (2 = the older RG2)", gt=0)
    threads: int | None = option(1, "torch threads while the loop runs (null: leave as is)", min=1)
    adjust_before_lift: bool = option(
        False, "act on the assessor from its first window, not only once the lift has begun (docs/control.md)")
    seed: int = option(0, "seed of the simulated trials (each object, start and draw gets its own from it)", min=0)
    draws: int = option(1, "trials per object and start, each with its own scene and sensor draw", min=1,
                        max=_MAX_DRAWS)
    first_draw: int = option(0, "index of the first draw: draws first_draw .. first_draw + draws - 1 (fresh draws "
                             "check a choice made on the first ones)", min=0, max=_MAX_DRAWS - 1)
    adaptive: dict = option(default_factory=dict, help="AdaptiveConfig fields of the adaptive controller "
                            "(e.g. {settle_ticks: 0}); default: its defaults")

    def validate(self) -> None:
        if self.first_draw + self.draws > _MAX_DRAWS:
            raise ConfigError(f"ExperimentConfig: first_draw + draws must be <= {_MAX_DRAWS}, got "
                              f"{self.first_draw} + {self.draws}")
        AdaptiveConfig.from_dict(dict(self.adaptive), source="ExperimentConfig.adaptive")

    @property
    def draw_indices(self) -> range:
        return range(self.first_draw, self.first_draw + self.draws)

    def controller(self, name: str, limits: GripperLimits | None = None) -> Controller:
        """The named controller, the adaptive one with ``adaptive``'s settings."""
        return create_controller(name, limits, **(dict(self.adaptive) if name == "adaptive" else {}))

    def preset(self, spec, start: str) -> tuple[float, float]:
        """(width mm, force N) of a ``sliding`` or ``excessive`` start on object ``spec``."""
        if start == "sliding":
            return spec.width_mm + self.sliding_width_margin_mm, self.sliding_force_n
        if start == "excessive":
            return max(0.0, spec.width_mm - self.excessive_squeeze_limits * spec.damage_limit_mm), self.excessive_force_n
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")


@dataclass
class TrialTrace:
    """Everything one closed-loop trial did, tick by tick, and its scores."""

    object: str
    start: str
    controller: str
    seed: int | None = None  # the simulator seed of the session (session_seed; None: not a simulated trial)
    draw: int = 0
    time_s: list[float] = field(default_factory=list)
    command_width_mm: list[float] = field(default_factory=list)
    command_force_n: list[float] = field(default_factory=list)
    gap_mm: list[float] = field(default_factory=list)
    predicted: list[int] = field(default_factory=list)  # -1: no assessment this tick
    probabilities: list[list[float] | None] = field(default_factory=list)  # the assessment's, None: no assessment
    true_state: list[int] = field(default_factory=list)
    phase: list[int] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)
    tick_ms: list[float] = field(default_factory=list)  # sensor data in -> command sent, per tick
    outcome: dict = field(default_factory=dict)
    lift_mm: float = 20.0

    @property
    def adjusted(self) -> bool:
        return self.controller != "hold"

    @property
    def success(self) -> bool:
        o = self.outcome
        carried = o["final_object_lift_mm"] >= 0.5 * self.lift_mm
        return bool(carried and self.true_state and self.true_state[-1] != 0
                    and o["final_deformation_mm"] <= o["damage_limit_mm"])

    @property
    def clean(self) -> bool:
        return int(self.outcome["label"]) == 1

    @property
    def time_to_appropriate_s(self) -> float | None:
        states = np.asarray(self.true_state)
        if not len(states) or states[-1] != 1:
            return None
        bad = np.flatnonzero(states != 1)
        first = bad[-1] + 1 if len(bad) else 0
        return float(self.time_s[first] - self.time_s[0])

    @property
    def agreement(self) -> float | None:
        pred, true, phase = (np.asarray(x) for x in (self.predicted, self.true_state, self.phase))
        scored = (pred >= 0) & np.isin(phase, LIFT_PHASES)
        return float(np.mean(pred[scored] == true[scored])) if scored.any() else None

    def scores(self) -> dict:
        lat = [x for x in self.latency_ms if not math.isnan(x)]
        return {"object": self.object, "start": self.start, "controller": self.controller,
                "seed": self.seed, "draw": self.draw, "success": self.success, "clean": self.clean,
                "time_to_appropriate_s": self.time_to_appropriate_s,
                "agreement": self.agreement, "median_latency_ms": float(np.median(lat)) if lat else None,
                "final_width_mm": self.command_width_mm[-1], "final_force_n": self.command_force_n[-1],
                "label": LABELS[int(self.outcome["label"])]}

    def to_dict(self) -> dict:
        return {**asdict(self), "scores": self.scores()}


@contextlib.contextmanager
def _torch_threads(threads: int | None):
    """Run with ``threads`` torch threads, restoring the caller's setting afterwards."""
    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def rounded_probabilities(decision) -> list[float] | None:
    """A decision's class probabilities for a trace (5 decimals keep the JSON small); None: no decision."""
    return None if decision is None else [round(float(p), 5) for p in decision.probabilities]


def run_closed_loop(spec, assessor: GraspStateAssessor, controller: Controller, start: str,
                    config: ExperimentConfig = ExperimentConfig(), trial_config=None, view=None,
                    draw: int | None = None) -> TrialTrace:
    """One trial of ``controller`` from the ``start`` preset on object ``spec``; ``hold`` = no adjustment.
    ``draw``: the session seed is ``session_seed(config.seed, object, start, draw)``; None: ``config.seed``
    itself (a session replayed by its seed, e.g. a generated case's). ``view``: a live view
    (``graspstate.rig.view.LiveView``) that gets every tick."""
    width, force = config.preset(spec, start)
    command = controller.reset(width, force)
    assessor.reset()
    size = config.camera_size or assessor.preprocess.image_size
    trial_config = trial_config or TrialConfig()
    # a reference frame (WindowSpec.reference) is the view at the lift start, where training windows start
    assessor.set_reference_time(trial_config.time_base_ms + 1000.0 * trial_config.lift_start_s)
    seed = config.seed if draw is None else session_seed(config.seed, spec.name, start, draw)
    trace = TrialTrace(spec.name, start, controller.name, seed=seed, draw=draw or 0, lift_mm=trial_config.lift_mm)
    with _torch_threads(config.threads), GraspSession(
            spec, command.width_mm, command.force_n, seed=seed, image_size=size, config=trial_config) as session:
        while not session.done:
            tick = session.step_camera_tick()
            started = time.perf_counter()
            pixels = tactile_to_image(tick.tactile)
            for frame, t in zip(pixels, tick.tactile_times_ms):
                assessor.push_tactile(jpeg_roundtrip(frame, config.jpeg_quality), t)
            decision = assessor.push_visual(jpeg_roundtrip(tick.frame, config.jpeg_quality), tick.time_ms)
            state = decision.state if decision is not None else None
            acting = config.adjust_before_lift or tick.state.phase in LIFT_PHASES
            controller.observe_gap(tick.state.width_mm)
            previous, command = command, controller.step(state if acting else None)
            session.command(command.width_mm, command.force_n)
            if acting and command != previous:
                assessor.retake_reference_after(tick.time_ms)
            trace.tick_ms.append((time.perf_counter() - started) * 1000.0)
            s = tick.state
            trace.time_s.append((tick.time_ms - session.config.time_base_ms) / 1000.0)
            trace.command_width_mm.append(command.width_mm)
            trace.command_force_n.append(command.force_n)
            trace.gap_mm.append(s.width_mm)
            trace.predicted.append(-1 if state is None else state)
            trace.probabilities.append(rounded_probabilities(decision))
            trace.true_state.append(s.state)
            trace.phase.append(s.phase)
            trace.latency_ms.append(decision.latency_s * 1000.0 if decision else float("nan"))
            if view is not None:
                view.log_tick(tick.time_ms / 1000.0, tick.frame, pixels[-1] if len(pixels) else None, decision,
                              command, s.width_mm, true_state=s.state)
        trace.outcome = session.outcome().as_dict()
    return trace


# ---------------------------------------------------------------------- a trained run


def run_assessor(run: Run) -> GraspStateAssessor:
    """A streaming assessor for a trained run's best model, on epoch-millisecond time stamps."""
    return GraspStateAssessor(run.model, run.stats, run.spec, AssessorConfig(time_units_per_second=1000.0))


# ---------------------------------------------------------------------- plots and tables


def plot_traces(traces: Sequence[TrialTrace], path: Path | str, title: str) -> Path:
    """Width, force, predicted and true state against time (solid: adjusted, dashed: not), atomically."""
    # lazy: choosing the headless backend is a process-wide setting, made only when a plot is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 7.5), sharex=True)
    for k, tr in enumerate(traces):
        style = "-" if tr.adjusted else "--"
        colour = f"C{k}"
        width = max(3.0 - 0.6 * k, 1.0)  # earlier curves wider, so identical ones stay visible
        label = tr.controller if tr.adjusted else "without adjustment"
        t = np.asarray(tr.time_s)
        pred = np.where(np.asarray(tr.predicted) < 0, np.nan, tr.predicted)
        axes[0].plot(t, tr.command_width_mm, style, color=colour, label=label, lw=width)
        axes[1].plot(t, tr.command_force_n, style, color=colour, lw=width)
        axes[2].step(t, pred, style, color=colour, where="post", lw=width)
        axes[3].step(t, tr.true_state, style, color=colour, where="post", lw=width)
    for ax, name in zip(axes, ("width (mm)", "force (N)", "predicted state", "true state")):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    for ax in axes[2:]:
        ax.set_yticks([0, 1, 2])
        ax.set_yticklabels(["(0) sliding", "(1) appropriate", "(2) excessive"], fontsize=7)
        ax.set_ylim(-0.3, 2.3)
    axes[0].legend(fontsize=7, loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    try:
        atomic.write_file(path, lambda tmp: fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png"))
    finally:
        plt.close(fig)
    return path


def summarise(scores: Iterable[dict]) -> list[dict]:
    """Per (controller, start): success rate, mean time to appropriate, mean agreement, trials (every draw)."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for row in scores:
        groups.setdefault((row["controller"], row["start"]), []).append(row)
    out = []
    for (controller, start), rows in sorted(groups.items()):
        times = [r["time_to_appropriate_s"] for r in rows if r["time_to_appropriate_s"] is not None]
        agree = [r["agreement"] for r in rows if r["agreement"] is not None]
        out.append({"controller": controller, "start": start, "trials": len(rows),
                    "success_rate": float(np.mean([r["success"] for r in rows])),
                    "clean_rate": float(np.mean([r["clean"] for r in rows])),
                    "settled": len(times), "mean_time_to_appropriate_s": float(np.mean(times)) if times else None,
                    "mean_agreement": float(np.mean(agree)) if agree else None})
    return out


def summary_markdown(summary: Sequence[dict]) -> str:
    def fmt(v, pct=False):
        if v is None:
            return "–"
        return f"{100 * v:.0f} %" if pct else f"{v:.2f}"

    lines = ["| controller | start | trials | success | clean | settled | time to appropriate (s) | predicted = true |",
             "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['controller']} | {r['start']} | {r['trials']} | {fmt(r['success_rate'], True)} | "
              f"{fmt(r['clean_rate'], True)} | "
              f"{r['settled']}/{r['trials']} | {fmt(r['mean_time_to_appropriate_s'])} | {fmt(r['mean_agreement'], True)} |"
              for r in summary]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- experiments


def trial_stem(object_name: str, start: str, draw: int = 0) -> str:
    """File stem of one draw's PNG/JSON: ``<object>_<start>``, then ``<object>_<start>_<draw>``."""
    return f"{object_name}_{start}" if draw == 0 else f"{object_name}_{start}_{draw}"


def compare_on_object(run: Run, spec, start: str, controllers: Sequence[str], out: Path,
                      config: ExperimentConfig = ExperimentConfig(), trial_config=None, view=None,
                      draw: int = 0) -> list[TrialTrace]:
    """``hold`` plus each controller from one preset on one object, on draw ``draw``: traces JSON and one PNG."""
    limits = GripperLimits(force_quantum_n=config.force_quantum_n)
    assessor = run_assessor(run)
    traces = [run_closed_loop(spec, assessor, config.controller(name, limits), start, config, trial_config, view,
                              draw=draw)
              for name in ("hold", *[c for c in controllers if c != "hold"])]
    stem = trial_stem(spec.name, start, draw)
    plot_traces(traces, out / f"{stem}.png",
                f"{spec.name}, {start} start (preset {config.preset(spec, start)[0]:.1f} mm, "
                f"{config.preset(spec, start)[1]:.0f} N)" + (f", draw {draw}" if config.draws > 1 else ""))
    atomic.write_text(out / f"{stem}.json", json.dumps([t.to_dict() for t in traces], indent=1))
    return traces


def run_control(run: Path | str, object_name: str, start: str, controller: str = "adaptive",
                out: Path | str | None = None, config: ExperimentConfig = ExperimentConfig(),
                trial_config: TrialConfig | None = None, view=None) -> dict:
    """``graspstate control --object``: one object and start, with and without adjustment (every draw)."""
    loaded = load_run(run)
    spec = load_catalogue().get(object_name)
    out = Path(out) if out is not None else loaded.path / "control"
    traces = [t for d in config.draw_indices
              for t in compare_on_object(loaded, spec, start, [controller], out, config, trial_config, view=view, draw=d)]
    stem = trial_stem(spec.name, start, config.first_draw)
    return {"png": str(out / f"{stem}.png"), "json": str(out / f"{stem}.json"), "scores": [t.scores() for t in traces]}


def run_batch(run: Path | str, objects: Sequence[str] | None = None, starts: Sequence[str] = STARTS,
              controllers: Sequence[str] = DEFAULT_CONTROLLERS, out: Path | str | None = None,
              config: ExperimentConfig = ExperimentConfig(), trial_config=None, progress: bool = True,
              loaded: Run | None = None, view=None) -> dict:
    """Every held-out object (default: the run's test split) x start x controller, plus ``hold``."""
    loaded = loaded or load_run(run)
    catalogue = load_catalogue()
    names = list(objects) if objects else list(loaded.test_objects)
    if not names:
        raise ValueError(f"{loaded.path}: the run has no test objects; pass objects explicitly")
    for s in starts:
        if s not in STARTS:
            raise ValueError(f"start must be one of {STARTS}, got {s!r}")
    specs = [catalogue.get(n) for n in names]
    out = Path(out) if out is not None else loaded.path / "control"
    rows, pngs = [], []
    jobs = [(spec, start, draw) for spec in specs for start in starts for draw in config.draw_indices]
    for spec, start, draw in tqdm(jobs, desc="closed loop", unit="preset", disable=not progress):
        traces = compare_on_object(loaded, spec, start, controllers, out, config, trial_config, view, draw=draw)
        rows += [t.scores() for t in traces]
        pngs.append(str(out / f"{trial_stem(spec.name, start, draw)}.png"))
    summary = summarise(rows)
    result = {"objects": names, "starts": list(starts), "controllers": ["hold", *controllers],
              "config": asdict(config), "trials": rows, "summary": summary, "pngs": pngs}
    atomic.write_text(out / "batch.json", json.dumps(result, indent=1))
    atomic.write_text(out / "batch.md", "# Closed-loop grasp adjustment\n\n" + summary_markdown(summary))
    return result
