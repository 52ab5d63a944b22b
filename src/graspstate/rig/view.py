"""Live view: camera, taxel map, predicted and true state, width and force, to Rerun or a ``.rrd`` file.

``LiveView("file.rrd")`` records to a file (open it later with ``rerun file.rrd``);
``LiveView("rerun+http://host:9876/proxy")`` streams to a running viewer (``connect_grpc``);
``LiveView("spawn")`` starts a local viewer. ``rerun-sdk`` is imported in the constructor: it is an
optional dependency (the ``[rig]`` extra), and a loop without a view must not need it.
Used by ``graspstate live --view``, ``graspstate twin --view`` and ``graspstate control --view``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspstate.domain import LABELS


def taxel_map(pixels: np.ndarray, scale: int = 16) -> np.ndarray:
    """A 4x4x3 tactile frame as an image (each taxel ``scale`` pixels wide) for display."""
    return np.repeat(np.repeat(np.asarray(pixels, dtype=np.uint8), scale, axis=0), scale, axis=1)


class LiveView:
    """One Rerun recording; :meth:`log_tick` once per camera tick."""

    def __init__(self, target: str | Path, application: str = "graspstate"):
        try:
            import rerun as rr
        except ImportError as exc:
            raise RuntimeError("the live view needs rerun-sdk (pip install 'graspstate[rig]')") from exc
        self.rr = rr
        self.rec = rr.RecordingStream(application)
        target = str(target)
        if target == "spawn":
            self.rec.spawn()
        elif target.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            self.rec.connect_grpc(target)
        else:
            Path(target).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(target)
        self.target = target
        self.ticks = 0

    def log_tick(self, time_s: float, frame: np.ndarray | None, tactile: np.ndarray | None, decision,
                 command, gap_mm: float | None, true_state: int | None = None) -> None:
        rr, rec = self.rr, self.rec
        rr.set_time("time", timestamp=float(time_s), recording=rec)
        if frame is not None:
            rr.log("camera", rr.Image(np.asarray(frame, dtype=np.uint8)), recording=rec)
        if tactile is not None:
            rr.log("tactile/taxels", rr.Image(taxel_map(tactile)), recording=rec)
        if decision is not None:
            rr.log("state/predicted", rr.Scalars(float(decision.state)), recording=rec)
            for k, p in enumerate(np.asarray(decision.probabilities, dtype=float)):
                rr.log(f"state/p_{LABELS[k]}", rr.Scalars(float(p)), recording=rec)
        if true_state is not None:
            rr.log("state/true", rr.Scalars(float(true_state)), recording=rec)
        if command is not None:
            rr.log("gripper/command_width_mm", rr.Scalars(float(command.width_mm)), recording=rec)
            rr.log("gripper/command_force_n", rr.Scalars(float(command.force_n)), recording=rec)
        if gap_mm is not None:
            rr.log("gripper/width_mm", rr.Scalars(float(gap_mm)), recording=rec)
        self.ticks += 1

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
