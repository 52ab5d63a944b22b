"""``live`` against the twin: the same decisions as the in-process closed loop, through sockets only; faults."""

from __future__ import annotations

import json
import signal
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graspstate.control.experiments import ExperimentConfig, run_assessor, run_batch
from graspstate.control.policies import HoldController, create_controller
from graspstate.hardware.transport import RigError
from graspstate.rig.devices import Rig
from graspstate.rig.live import run_live, run_trial
from graspstate.sim.trial import TrialConfig
from tests.rig.conftest import OBJECT, SHORT, constant_run, rig_for

REPO = Path(__file__).resolve().parents[2]


def _start_twin_process(tmp_path: Path) -> tuple[subprocess.Popen, dict]:
    cfg = tmp_path / "twin.yaml"
    cfg.write_text(json.dumps({"twin": {"xela_port": 0, "modbus_port": 0, "camera_port": 0, "arm_port": 0,
                                        "image_size": 16, "object": OBJECT, "trial": SHORT}}))
    ports = tmp_path / "ports.json"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    # SIGINT ignored, as for a twin a non-interactive shell starts in the background: SIGTERM must stop it
    proc = subprocess.Popen([sys.executable, "-m", "graspstate", "twin", "--config", str(cfg), "--ports-file", str(ports)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    end = time.monotonic() + 60
    while not ports.exists():
        if proc.poll() is not None or time.monotonic() > end:
            proc.kill()
            raise AssertionError(f"the twin did not start: {proc.stdout.read()}")
        time.sleep(0.05)
    return proc, json.loads(ports.read_text())


class _Ports:
    def __init__(self, ports):
        self.ports = ports


def test_live_against_a_twin_process_decides_as_the_in_process_loop(tmp_path, monkeypatch):
    """Sliding start, hold and the paper's rule, a model that always says "sliding": the same commands
    and nearly the same physics as in-process, with the simulator reached only through sockets."""
    config = ExperimentConfig()
    reference = run_batch("unused", [OBJECT], ["sliding"], ["paper"], tmp_path / "control", config,
                          TrialConfig(**SHORT), progress=False, loaded=constant_run(0))
    proc, ports = _start_twin_process(tmp_path)
    try:
        import graspstate.sim.trial as trial

        def no_shortcut(*args, **kwargs):
            raise AssertionError("live must reach the simulator through the twin's sockets only")

        monkeypatch.setattr(trial.GraspSession, "__init__", no_shortcut)
        monkeypatch.setattr(trial.GraspSession, "step_camera_tick", no_shortcut)
        result = run_live(rig_for(_Ports(ports)), constant_run(0), [OBJECT], ["sliding"], ["paper"],
                          tmp_path / "live", config)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    assert proc.returncode == 0 and "twin stopped:" in proc.stdout.read()  # a clean stop, its stats printed
    ref = {r["controller"]: r for r in reference["trials"]}
    live = {r["controller"]: r for r in result["trials"]}
    assert set(live) == {"hold", "paper"}
    # the target: success counts within one trial (this slice's trials sit near the damage limit,
    # so a trial may land on either side of it); the decisions and their physics must agree closely
    assert abs(sum(r["success"] for r in live.values()) - sum(r["success"] for r in ref.values())) <= 1
    ref_traces = {t["controller"]: t for t in json.loads((tmp_path / "control" / f"{OBJECT}_sliding.json").read_text())}
    live_traces = {t["controller"]: t for t in json.loads((tmp_path / "live" / "live.json").read_text())["traces"]}
    for name in live:
        a, b = live_traces[name], ref_traces[name]
        same = [x == y for x, y in zip(a["command_force_n"], b["command_force_n"])]
        assert len(a["command_force_n"]) == len(b["command_force_n"]) and sum(same) >= 0.9 * len(same), name
        assert a["command_force_n"][-1] == b["command_force_n"][-1] and a["command_width_mm"][-1] == b["command_width_mm"][-1]
        for key in ("final_object_lift_mm", "final_deformation_mm"):
            assert a["outcome"][key] == pytest.approx(b["outcome"][key], abs=1.0), (name, key)
    traces = json.loads((tmp_path / "live" / "live.json").read_text())["traces"]
    paper = next(t for t in traces if t["controller"] == "paper")
    assert paper["command_force_n"][-1] > paper["command_force_n"][0]  # the rule acted on "sliding"
    twin = result["twin"]  # every socket carried the trial
    assert twin["xela_sent"] > 100 and twin["camera_sent"] > 60 and twin["modbus_writes"] >= 2
    assert twin["lifts"] == 2 and twin["resets"] >= 2
    assert result["loop_tick"]["n"] > 50 and (tmp_path / "live" / f"{OBJECT}_sliding.png").is_file()


def test_xela_server_stopping_mid_trial_stops_the_lift_and_holds_the_grasp(twin, capsys):
    rig = Rig(rig_for(twin), 16).connect()
    grips_at_fault = {}

    def kill_xela(n):
        if n == 18:
            grips_at_fault["n"] = rig.gripper.counters["grips"]
            twin.xela.stop()

    try:
        trace, extras = run_trial(rig, run_assessor(constant_run(0)), create_controller("paper"), OBJECT, "sliding",
                                  59.0, 5.0, on_tick=kill_xela)
        assert rig.gripper.counters["grips"] == grips_at_fault["n"]  # no gripper command after the fault
    finally:
        rig.close()
    assert "XELA server" in extras["fault"] and extras["ticks"][-1] < 34
    time.sleep(0.1)
    assert twin.counters["arm_stops"] == 1
    assert "lift stopped, grasp held" in capsys.readouterr().err


def test_stale_tactile_data_holds_the_command(twin, tmp_path):
    from graspstate.rig.view import LiveView

    rig = Rig(rig_for(twin), 16).connect()

    def mute(n):
        twin.mute_tactile = 18 <= n < 24  # 200 ms without tactile data: stale, not yet lost

    try:
        with LiveView(tmp_path / "live.rrd") as view:
            trace, extras = run_trial(rig, run_assessor(constant_run(0)), create_controller("paper"), OBJECT, "sliding",
                                      59.0, 5.0, on_tick=mute, view=view)
    finally:
        rig.close()
    assert extras["fault"] is None and extras["stale_ticks"] >= 2
    stale = [i for i, s in enumerate(extras["status"]) if s == "stale"]
    assert stale and all(trace.predicted[i] == -1 for i in stale)
    held = [trace.command_force_n[i] == trace.command_force_n[i - 1] for i in stale if i > 14]
    assert held and all(held)  # "sliding" every tick would raise the force on each: it did not
    assert trace.command_force_n[-1] > trace.command_force_n[14]  # and it acted again afterwards
    assert (tmp_path / "live.rrd").stat().st_size > 1000


class _GapRecorder(HoldController):
    """Holds, and records the gaps the loop hands it before each step."""

    def __init__(self):
        super().__init__()
        self.gaps = []

    def observe_gap(self, gap_mm):
        self.gaps.append(gap_mm)


def test_the_live_loop_hands_the_controller_the_rg2s_measured_gap(twin):
    """The gap read from the RG2's width register each tick reaches the controller before its step
    (a probe of the adaptive controller opens from it): the same values the trace records."""
    rig = Rig(rig_for(twin), 16).connect()
    controller = _GapRecorder()
    try:
        trace, extras = run_trial(rig, run_assessor(constant_run(0)), controller, OBJECT, "sliding", 59.0, 5.0)
    finally:
        rig.close()
    assert extras["fault"] is None and controller.gaps == trace.gap_mm
    assert max(trace.gap_mm) - min(trace.gap_mm) > 5  # the fingers closed on the object: a real reading


def test_rg2_busy_or_unreachable_at_start_fails_before_any_motion(twin):
    twin.busy_override = True
    with pytest.raises(RigError, match="still busy"):
        Rig(rig_for(twin), 16).connect()
    twin.busy_override = False
    cfg = rig_for(twin)
    from dataclasses import replace

    from graspstate.rig.twin_servers import free_port

    with pytest.raises(RigError, match="unreachable"):
        Rig(replace(cfg, rg2=replace(cfg.rg2, port=free_port("127.0.0.1"), timeout_s=0.3)), 16).connect()
    assert twin.counters["grips"] == 0 and twin.counters["lifts"] == 0


def test_ctrl_c_stops_the_arm_keeps_the_grasp_and_closes_the_files(twin, tmp_path):
    def interrupt(n):
        if n == 20:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_live(rig_for(twin), constant_run(0), [OBJECT], ["sliding"], ["paper"], tmp_path, on_tick=interrupt)
    time.sleep(0.15)
    result = json.loads((tmp_path / "live.json").read_text())  # complete JSON: written and closed
    assert result["interrupted"] and twin.counters["arm_stops"] == 1
    (partial,) = result["traces"]
    assert partial["loop"]["interrupted"] and len(partial["time_s"]) == 21
    assert result["transports"]["gripper"]["grips"] == 1  # the grasp: closed once, never opened
    assert not list(tmp_path.glob(".*.tmp"))
