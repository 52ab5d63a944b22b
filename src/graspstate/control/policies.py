"""Grasp adjustment controllers: map the assessed grasp state to the next width/force command.

The paper (section IV-C) prints a "rough" rule::

    sliding     -> (w - 1, f + 1)
    appropriate -> (w, f)
    excessive   -> (w + 1, f + 1)      # raises force on a crushing grasp: looks like a typo

Both the rule as printed (``paper``) and the corrected reading (``paper-corrected``: excessive ->
``(w + 1, f - 1)``) exist so the experiments can report what each does. ``adaptive`` is a finer
controller: steps that halve whenever the state flips between sliding and excessive, a hysteresis
that acts only on a state confirmed on consecutive ticks, and the gripper's limits. ``hold`` never
adjusts (the "without adjustment" runs). Every controller clamps to :class:`GripperLimits`
(RG2: 3-40 N, 0-110 mm) and can quantise force to the older RG2's 2 N steps.

A controller is stateful (the adaptive one remembers past states): call :meth:`reset` at the start
of every trial, then :meth:`step` once per assessed camera tick; ``step(None)`` (no assessment this
tick, e.g. the window is still filling) holds the current command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Callable

from graspstate.config import Config, ConfigError, option
from graspstate.domain import APPROPRIATE, EXCESSIVE, LABELS, SLIDING, GraspState, GripperCommand, GripperLimits


def _check_state(state: int | None) -> None:
    if state is not None and state not in tuple(GraspState):
        raise ValueError(f"grasp state must be 0 (sliding), 1 (appropriate), 2 (excessive) or None, got {state!r}")


class Controller:
    """Base: keeps the commanded width/force (unquantised target) and clamps every output."""

    name = "base"

    def __init__(self, limits: GripperLimits | None = None):
        self.limits = limits or GripperLimits()
        self._width = self._force = float("nan")

    def reset(self, width_mm: float, force_n: float) -> GripperCommand:
        """Start a trial at the preset grasp; returns the (clamped) first command."""
        start = self.limits.clamp(width_mm, force_n)
        self._width = start.width_mm
        self._force = min(max(force_n, self.limits.min_force_n), self.limits.max_force_n)
        return self.command

    @property
    def command(self) -> GripperCommand:
        if math.isnan(self._width):
            raise RuntimeError(f"{type(self).__name__}: call reset(width, force) before step()")
        return self.limits.clamp(self._width, self._force)

    def observe_gap(self, gap_mm: float | None) -> None:
        """The gripper's measured opening this tick (mm; None: unknown), given before :meth:`step`.
        The fixed rules ignore it."""

    def step(self, state: int | None) -> GripperCommand:
        """The next command after assessing ``state`` (None = no assessment: hold)."""
        _check_state(state)
        self.command  # raises before reset
        if state is not None:
            dw, df = self._delta(state)
            lim = self.limits
            # the internal target stays inside the limits so it never winds up beyond them
            self._width = min(max(self._width + dw, lim.min_width_mm), lim.max_width_mm)
            self._force = min(max(self._force + df, lim.min_force_n), lim.max_force_n)
        return self.command

    def _delta(self, state: int) -> tuple[float, float]:
        raise NotImplementedError


@dataclass(frozen=True)
class RuleConfig(Config):
    """Fixed (width mm, force N) steps per state; defaults are the paper's rule as printed."""

    sliding: tuple[float, float] = option((-1.0, 1.0), "(width mm, force N) step on a sliding grasp")
    appropriate: tuple[float, float] = option((0.0, 0.0), "(width mm, force N) step on an appropriate grasp")
    excessive: tuple[float, float] = option((1.0, 1.0), "(width mm, force N) step on an excessive grasp")

    def validate(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if len(value) != 2:
                raise ConfigError(f"RuleConfig.{f.name} must be a finite (width_mm, force_n) pair, got {value!r}")
            object.__setattr__(self, f.name, (float(value[0]), float(value[1])))


class RuleController(Controller):
    """The paper's rule: a fixed step per assessed state, every tick."""

    def __init__(self, config: RuleConfig | None = None, limits: GripperLimits | None = None, name: str = "rule"):
        super().__init__(limits)
        self.config = config or RuleConfig()
        self.name = name

    def _delta(self, state: int) -> tuple[float, float]:
        return getattr(self.config, LABELS[state])


class HoldController(Controller):
    """Never adjusts: the paper's "without adjustment" (WoA) runs."""

    name = "hold"

    def _delta(self, state: int) -> tuple[float, float]:
        return 0.0, 0.0


@dataclass(frozen=True)
class AdaptiveConfig(Config):
    """The finer controller's knobs.

    ``width_step_mm`` / ``force_step_n``: initial step magnitudes. Each flip between sliding and
    excessive multiplies them by ``shrink`` (never below the ``min_*`` floors): the grasp is then
    bracketed, so smaller steps converge instead of oscillating. ``confirm_ticks``: a state must be
    assessed on that many consecutive ticks before the controller acts (hysteresis against single
    misclassified windows). ``settle_ticks``: after each release step (excessive: open and lower
    force) the controller holds for that many camera ticks, assessed or not: the window still holds
    frames from before the step, so releasing again on it overshoots into a slip that drops the
    object, which no later step undoes. A tightening step is not held: a slipping object must be
    caught at once, and an overshoot into squeeze is undone by the next release (docs/control.md
    has the measurements). Excessive opens the gripper and lowers force (the corrected rule).

    ``probe_width_mm`` / ``probe_force_n`` (0: off): until the first confirmed slip of a trial, a
    grasp confirmed appropriate is released by this much (grip-force minimisation: a squeeze the
    model cannot tell from an appropriate grasp is still undone, and the first slip stops the
    probing, after which the slip is caught as usual), at most ``probe_max`` times a trial: each
    probe opens the grip, and the simulator's lift is short, so an unbounded search scores well
    there and drops objects in a longer hold (docs/control.md, "Probing an appropriate grasp").
    A probe is a release: it is followed by ``settle_ticks``, and a slip after it counts as a flip.

    ``probe_from_gap``: a force-limited grip stops wider than its width command, and a relaxed foam
    stays squeezed at a lower force, so a probe that opens the *command* by 1 mm moves no finger
    until the command has passed the gap (the crushed bath sponge of the crushing start: 6 probes
    from 33 mm ended at 39 mm, the fingers at 43 mm). While the model has not confirmed an excessive
    grasp, the command still sits at its preset inside the object, so a probe then opens
    ``probe_width_mm`` past the measured gap (``observe_gap``: the simulator's or the RG2's
    reading). After a confirmed excessive grasp the releases have been following the crush, and
    opening from the gap overshoots into slips (measured: docs/control.md, "Probing from the gap").

    ``probe_stop_mm`` (0: off): after the first probe, probing stops once the measured gap stands
    less than this past the width command: the fingers are no longer held open by the object, so
    the squeeze a probe is meant to undo is gone, and a further probe only brings the slip that
    ends the search (a bath sponge released five times fell; docs/control.md, "Stopping the probes
    when the object stops pushing back"). In the simulator the finger servo gives 0.4 mm per
    newton of grip, so 1.25 mm is about 3 N; on a stiff position-controlled gripper the gap meets
    the command as soon as the grip is no longer force-limited, and probing stops there.
    """

    width_step_mm: float = option(2.0, "initial width step (mm)", gt=0)
    force_step_n: float = option(2.0, "initial force step (N)", gt=0)
    shrink: float = option(0.5, "step factor on each sliding/excessive flip", gt=0, max=1)
    min_width_step_mm: float = option(0.25, "smallest width step (mm)", gt=0)
    min_force_step_n: float = option(0.5, "smallest force step (N)", gt=0)
    confirm_ticks: int = option(2, "consecutive ticks a state must be assessed before acting", min=1)
    settle_ticks: int = option(3, "camera ticks held after each release step, while the window catches up with it",
                               min=0)
    probe_width_mm: float = option(1.0, "release (mm) on a confirmed appropriate grasp until the first slip; 0: no probing",
                                   min=0)
    probe_force_n: float = option(1.0, "force released (N) with each probe; 0 with probe_width_mm 0: no probing", min=0)
    probe_from_gap: bool = option(True, "while no excessive grasp is confirmed, a probe on a grip wider than its command "
                                        "opens from the measured gap (observe_gap); false: from the command")
    probe_stop_mm: float = option(1.25, "after the first probe, stop probing once the gap stands less than this past "
                                        "the width command (the object no longer pushes the fingers open); 0: off", min=0)
    probe_max: int = option(6, "most probes per trial (each opens the grip further: an unbounded search ends in a slip "
                               "that a long hold may not catch)", min=0)


class AdaptiveController(Controller):
    """Shrinking steps on state flips, hysteresis, gripper limits (see :class:`AdaptiveConfig`)."""

    name = "adaptive"

    def __init__(self, config: AdaptiveConfig | None = None, limits: GripperLimits | None = None):
        super().__init__(limits)
        self.config = config or AdaptiveConfig()
        self._forget_trial()

    def _forget_trial(self) -> None:
        """The per-trial memory, as at the start of a trial (one list for ``__init__`` and ``reset``)."""
        self._scale = 1.0
        self._run_state: int | None = None
        self._run_length = 0
        self._last_acted: int | None = None
        self._settling = 0
        self._slipped = False
        self._crushed = False
        self._probes = 0
        self._gap: float | None = None

    def reset(self, width_mm: float, force_n: float) -> GripperCommand:
        self._forget_trial()
        return super().reset(width_mm, force_n)

    def observe_gap(self, gap_mm: float | None) -> None:
        """The measured opening lets a probe reach the fingers (``probe_from_gap``)."""
        self._gap = float(gap_mm) if gap_mm is not None and math.isfinite(gap_mm) else None

    def step(self, state: int | None) -> GripperCommand:
        if self._settling > 0:  # the window still shows the grasp before the last release
            _check_state(state)
            self._settling -= 1
            self._run_state, self._run_length = None, 0
            return self.command
        before = self.command
        after = super().step(state)
        if after != before and self._last_acted == EXCESSIVE:
            self._settling = self.config.settle_ticks
        return after

    @property
    def probing(self) -> bool:
        """Whether a confirmed appropriate grasp is still probed: probing on, no confirmed slip yet,
        and the object still pushing the fingers open after the last probe (``probe_stop_mm``)."""
        c = self.config
        push = self._gap_past_command()
        released = c.probe_stop_mm > 0 and self._probes > 0 and push is not None and push < c.probe_stop_mm
        return ((c.probe_width_mm > 0 or c.probe_force_n > 0) and not self._slipped and not released
                and self._probes < c.probe_max)

    @property
    def width_step_mm(self) -> float:
        return max(self.config.width_step_mm * self._scale, self.config.min_width_step_mm)

    @property
    def force_step_n(self) -> float:
        return max(self.config.force_step_n * self._scale, self.config.min_force_step_n)

    def _delta(self, state: int) -> tuple[float, float]:
        self._run_length = self._run_length + 1 if state == self._run_state else 1
        self._run_state = state
        confirmed = self._run_length >= self.config.confirm_ticks
        self._slipped = self._slipped or (state == SLIDING and confirmed)
        self._crushed = self._crushed or (state == EXCESSIVE and confirmed)
        if state == APPROPRIATE and confirmed and self.probing:
            self._run_length = 0  # the next probe needs a fresh confirmation, after the settling
            self._last_acted = EXCESSIVE  # a probe is a release
            self._probes += 1
            return self._probe_width(), -self.config.probe_force_n
        if state == APPROPRIATE or not confirmed:
            return 0.0, 0.0
        if self._last_acted is not None and self._last_acted != state:
            self._scale *= self.config.shrink  # sliding <-> excessive: the grasp is bracketed
        self._last_acted = state
        dw, df = self.width_step_mm, self.force_step_n
        return (-dw, df) if state == SLIDING else (dw, -df)

    def _probe_width(self) -> float:
        """A probe's width step: past the measured gap while no crush is confirmed and the grip is wider than its command."""
        dw, push = self.config.probe_width_mm, self._gap_past_command()
        if self.config.probe_from_gap and not self._crushed and push is not None and push > 0:
            dw += push
        return dw

    def _gap_past_command(self) -> float | None:
        """How far the measured gap stands past the width command (mm; None without a reading)."""
        return None if self._gap is None else self._gap - self._width


CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "hold": lambda limits=None: HoldController(limits),
    "paper": lambda limits=None: RuleController(RuleConfig(), limits, name="paper"),
    "paper-corrected": lambda limits=None: RuleController(
        RuleConfig(excessive=(1.0, -1.0)), limits, name="paper-corrected"
    ),
    "adaptive": lambda limits=None, **kw: AdaptiveController(AdaptiveConfig(**kw), limits),
}


def list_controllers() -> list[str]:
    return list(CONTROLLERS)


def create_controller(name: str, limits: GripperLimits | None = None, **config: Any) -> Controller:
    """A controller by name: ``hold``, ``paper`` (as printed), ``paper-corrected``, ``adaptive``."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}: expected one of {list_controllers()}")
    return CONTROLLERS[name](limits=limits, **config)

