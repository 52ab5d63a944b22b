"""``graspstate live``: the paper's delicate-grasp experiment (Figs. 7-8) on a rig, real or twin.

One trial, timed by camera ticks from the trial's first frame (``protocol``): grip at the preset
width/force at ``close_at_s`` (control 16, after the RG2 is idle), start the arm's lift at
``lift_at_s``, and at every camera frame drain the tactile readings into the streaming assessor,
assess, let the controller adjust (once the lift has begun, as in the simulator's closed loop) and
send the new grip when it changed, until the lift and the hold are over.

Faults (each tested, docs/rig.md):

- tactile or camera data older than ``safety.stale_s``: the tick holds the command (no adjustment
  on stale data), counted as ``stale_ticks``;
- the XELA server gone (connection closed) or no data for ``safety.lost_s``: stop the lift, hold
  the grasp (no further gripper command), say so on stderr and in the trace's ``fault``;
- Ctrl-C: stop the arm, keep the grasp, write what was recorded, close every file and socket;
- an RG2 unreachable or busy at start: :class:`~graspstate.hardware.transport.RigError` from
  :meth:`Rig.connect`, before anything moved.

Against the twin the trace also gets the simulator's true state per tick and the trial's outcome,
so the trials are scored exactly as ``graspstate control`` scores its in-process ones.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from graspstate import atomic
from graspstate.control.assessor import GraspStateAssessor
from graspstate.control.experiments import (
    DEFAULT_CONTROLLERS, STARTS, ExperimentConfig, TrialTrace, plot_traces, rounded_probabilities, run_assessor,
    session_seed, summarise, summary_markdown,
)
from graspstate.control.policies import Controller
from graspstate.data.layout import jpeg_roundtrip
from graspstate.domain import GripperLimits
from graspstate.hardware.transport import RigError
from graspstate.rig.config import RigConfig
from graspstate.rig.devices import Rig


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a trial, carrying what the trial recorded up to then."""

    def __init__(self, trace: TrialTrace, extras: dict):
        super().__init__("interrupted")
        self.trace, self.extras = trace, extras


def _fault(rig: Rig, trace: TrialTrace, extras: dict, message: str) -> None:
    """Stop the lift, hold the grasp (no gripper command follows), say so."""
    extras["fault"] = message
    try:
        rig.arm.stop()
        extras["events"].append("arm stopped")
    except Exception as exc:  # noqa: BLE001 - report, the grasp is held either way
        extras["events"].append(f"arm stop failed: {exc}")
    print(f"graspstate live: {trace.object} / {trace.controller}: {message}; lift stopped, grasp held",
          file=sys.stderr)


def run_trial(rig: Rig, assessor: GraspStateAssessor | None, controller: Controller, object_name: str, start: str,
              width_mm: float, force_n: float, seed: int = 0, view=None,
              on_tick: Callable[[int], None] | None = None, recorder=None) -> tuple[TrialTrace, dict]:
    """One grasp-and-lift trial with ``controller``; returns its trace and the loop's own record
    (stale ticks, events, fault); ``trace.tick_ms`` times each tick from the frame's arrival
    (sensor read) to the grip sent.

    ``assessor=None`` runs the protocol without assessing (``record``); ``recorder`` then gets
    every frame: ``recorder.tactile(pixels, stamp_s)`` and ``recorder.visual(frame, stamp_s)``."""
    cfg = rig.config
    proto, safety = cfg.protocol, cfg.safety
    close_tick, lift_tick, end_tick = proto.tick(proto.close_at_s), proto.tick(proto.lift_at_s), proto.end_tick
    trace = TrialTrace(object_name, start, controller.name, lift_mm=proto.lift_mm)
    extras: dict = {"stale_ticks": 0, "sync_timeouts": 0, "deferred_busy": 0, "events": [], "fault": None,
                    "interrupted": False, "ticks": [], "status": [], "capture_s": [], "stamp_s": []}
    command = controller.reset(width_mm, force_n)
    if assessor is not None:
        assessor.reset()
    t0 = rig.prepare(object_name, seed)
    rig.camera.skip_pending()
    rig.tactile.drain()
    first_index, first_stamp, gripped, lifted, sent = None, None, False, False, None
    last_frame_wall = time.monotonic()
    try:
        while True:
            frame = rig.camera.next_frame(timeout_s=safety.stale_s)
            if frame is None:
                extras["stale_ticks"] += 1  # no camera frame within stale_s: hold
                if time.monotonic() - last_frame_wall > safety.lost_s:
                    _fault(rig, trace, extras, f"camera {cfg.camera.source!r}: no frame for {safety.lost_s:.2f} s")
                    break
                continue
            if t0 is not None and frame.time_s < t0 - 0.005:
                continue  # still the previous session's stream
            started = time.perf_counter()
            last_frame_wall = time.monotonic()
            if first_index is None:
                first_index, first_stamp = frame.index, (t0 if t0 is not None else frame.time_s)
                if assessor is not None:  # a reference frame (WindowSpec.reference): the view at the lift start
                    assessor.set_reference_time((first_stamp + proto.lift_at_s) * 1000.0)
            n = frame.index - first_index
            stamp = frame.time_s if cfg.camera.stamps == "receipt" else first_stamp + n / proto.camera_hz
            # the pad's sample just before this frame may still be on its way (another socket)
            if not rig.tactile.wait_for_stamp(stamp - 1.0 / proto.tactile_hz, safety.sync_s):
                extras["sync_timeouts"] += 1
            for reading in rig.tactile.drain():
                pixels = rig.decoder(reading)
                if pixels is None:
                    continue
                if recorder is not None:
                    recorder.tactile(pixels, reading.time_s)
                if assessor is not None:
                    assessor.push_tactile(jpeg_roundtrip(pixels, cfg.tactile_jpeg_quality), reading.time_s * 1000.0)
            if not rig.tactile.connected or rig.tactile.age_s() > safety.lost_s:
                why = "connection closed" if not rig.tactile.connected else f"no reading for {rig.tactile.age_s():.2f} s"
                _fault(rig, trace, extras, f"XELA server {cfg.xela.url}: {why}")
                break
            if recorder is not None:
                recorder.visual(frame.frame, stamp)
            decision = None if assessor is None else \
                assessor.push_visual(jpeg_roundtrip(frame.frame, cfg.camera.jpeg_quality), stamp * 1000.0)
            stale = rig.tactile.age_s() > safety.stale_s or time.monotonic() - frame.received > safety.stale_s
            extras["stale_ticks"] += int(stale)
            state = decision.state if decision is not None and not stale else None
            acting = lifted and n >= lift_tick
            gap = rig.gripper.state().gap_mm
            controller.observe_gap(gap)  # before the step: a probe opens from it (AdaptiveConfig.probe_from_gap)
            previous, command = command, controller.step(state if acting else None)
            if assessor is not None and acting and command != previous:
                assessor.retake_reference_after(stamp * 1000.0)
            if not gripped and n >= close_tick:
                if not rig.gripper.grip(command, wait_s=cfg.rg2.busy_timeout_s):
                    raise RigError(f"{rig.gripper.address}: busy for {cfg.rg2.busy_timeout_s} s, the grip was not accepted")
                gripped, sent = True, command
            elif gripped and command != sent:
                if rig.gripper.grip(command):
                    sent = command
                else:
                    extras["deferred_busy"] += 1  # a busy RG2 ignores grips: send it next tick
            trace.tick_ms.append((time.perf_counter() - started) * 1000.0)
            if gripped and not lifted and n >= lift_tick - 1:
                # lift_at_s falls between two ticks: sent one tick ahead with its start time on the
                # trial clock, the lift starts when the protocol says (the simulator's lift_start_s)
                rig.arm.lift(proto.lift_mm, proto.lift_speed_mm_s, at=first_stamp + proto.lift_at_s)
                lifted = True
                extras["events"].append(f"lift sent at tick {n}")
            trace.time_s.append(n / proto.camera_hz)
            trace.command_width_mm.append(command.width_mm)
            trace.command_force_n.append(command.force_n)
            trace.gap_mm.append(gap)
            trace.predicted.append(-1 if decision is None or stale else decision.state)
            trace.probabilities.append(None if stale else rounded_probabilities(decision))
            trace.latency_ms.append(decision.latency_s * 1000.0 if decision else float("nan"))
            extras["ticks"].append(n)
            extras["status"].append("stale" if stale else assessor.status if assessor is not None else "recording")
            extras["capture_s"].append(frame.time_s)
            extras["stamp_s"].append(stamp)
            if view is not None:
                view.log_tick(stamp, frame.frame, assessor_tactile(assessor) if assessor else None, decision, command, gap)
            if on_tick is not None:
                on_tick(n)
            if n >= end_tick:
                break
    except KeyboardInterrupt:
        extras["interrupted"] = True
        _fault(rig, trace, extras, "interrupted (Ctrl-C)")
        _truth_or_note(rig, trace, extras)
        raise Interrupted(trace, extras) from None
    _truth_or_note(rig, trace, extras)
    return trace, extras


def _truth_or_note(rig: Rig, trace: TrialTrace, extras: dict) -> None:
    try:
        _attach_truth(rig, trace, extras)
    except Exception as exc:  # noqa: BLE001 - a lost twin must not hide the trial's own outcome
        extras["events"].append(f"no ground truth: {exc}")


def assessor_tactile(assessor: GraspStateAssessor) -> np.ndarray | None:
    """The newest tactile frame the assessor holds (for the live view)."""
    frames = assessor._tactile.frames  # noqa: SLF001 - read-only peek for display
    return frames[-1] if frames else None


def _attach_truth(rig: Rig, trace: TrialTrace, extras: dict) -> None:
    """Against the twin: true state and phase per tick, and the outcome at the last tick."""
    if not extras["ticks"]:
        return
    truth = rig.truth(upto=extras["ticks"][-1])
    if truth is None:
        return
    cols = truth["columns"]
    rows = truth["rows"]
    state_col, phase_col = cols.index("state"), cols.index("phase")
    extras["truth_rows"] = []
    for n in extras["ticks"]:
        row = rows[min(n, len(rows) - 1)]
        trace.true_state.append(int(row[state_col]))
        trace.phase.append(int(row[phase_col]))
        extras["truth_rows"].append(row[1:])  # the simulator's STATE_COLUMNS (without the publish time)
    trace.outcome = truth["outcome"] or {}


def _tick_stats(values: Sequence[float]) -> dict | None:
    if not values:
        return None
    a = np.asarray(values)
    return {"n": int(a.size), "median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)),
            "max_ms": float(a.max())}


def run_live(rig_config: RigConfig, loaded, objects: Sequence[str] | None = None,
             starts: Sequence[str] = STARTS, controllers: Sequence[str] = DEFAULT_CONTROLLERS,
             out: Path | str = "runs/live", config: ExperimentConfig = ExperimentConfig(),
             view=None, on_tick: Callable[[int], None] | None = None, rig: Rig | None = None) -> dict:
    """Every object x start x (``hold`` + controllers) on the rig; PNG + JSON per object and start,
    ``live.json``/``live.md`` with the summary. ``loaded``: a :class:`graspstate.runs.Run` (``load_run``).
    The twin runs each object and start on draw 0 of ``graspstate control`` (``session_seed``)."""
    from graspstate.control.experiments import _torch_threads
    from graspstate.sim.objects import load_catalogue

    if config.draws != 1:
        raise ValueError(f"ExperimentConfig.draws={config.draws}: graspstate live runs one trial per object and start "
                         "(draw first_draw on the twin); expected 1")
    out = Path(out)
    catalogue = load_catalogue()
    names = list(objects) if objects else list(loaded.test_objects)
    limits = GripperLimits(force_quantum_n=rig_config.rg2.force_quantum_n)
    image_size = getattr(getattr(loaded.model, "cfg", None), "image_size", None)
    own_rig = rig is None
    rig = rig or Rig(rig_config, image_size).connect()
    rows, pngs, traces_all, ticks = [], [], [], []
    result = {"objects": names, "starts": list(starts), "controllers": ["hold", *controllers],
              "config": asdict(config), "interrupted": False}
    try:
        with _torch_threads(config.threads):
            for name in names:
                spec = catalogue.get(name)
                for start in starts:
                    width, force = config.preset(spec, start)
                    traces = []
                    for cname in ("hold", *[c for c in controllers if c != "hold"]):
                        try:
                            trace, extras = run_trial(rig, run_assessor(loaded), config.controller(cname, limits), name,
                                                      start, width, force,
                                                      session_seed(config.seed, name, start, config.first_draw),
                                                      view, on_tick)
                        except Interrupted as stop:
                            result["interrupted"] = True
                            traces_all.append({**asdict(stop.trace), "loop": stop.extras})
                            raise
                        traces.append(trace)
                        ticks += trace.tick_ms
                        scores = trace.scores() if trace.outcome else None
                        if scores is not None:
                            rows.append(scores)
                        traces_all.append({**trace.to_dict(), "loop": extras} if scores else
                                          {**asdict(trace), "loop": extras})
                    stem = f"{name}_{start}"
                    if all(t.true_state for t in traces):
                        plot_traces(traces, out / f"{stem}.png", f"{name}, {start} start on the rig "
                                    f"(preset {width:.1f} mm, {force:.0f} N)")
                        pngs.append(str(out / f"{stem}.png"))
                    atomic.write_text(out / f"{stem}.json", json.dumps(traces_all[-len(traces):], indent=1, default=float))
    finally:
        result.update({"trials": rows, "summary": summarise(rows) if rows else [], "pngs": pngs,
                       "loop_tick": _tick_stats(ticks), "transports": rig.counters(),
                       "twin": rig.arm.request("stats")["stats"] if rig.is_twin else None})
        atomic.write_text(out / "live.json", json.dumps({**result, "traces": traces_all}, indent=1, default=float))
        if result["summary"]:
            atomic.write_text(out / "live.md", "# Closed loop on the rig\n\n" + summary_markdown(result["summary"]))
        if own_rig:
            rig.close()
    return result
