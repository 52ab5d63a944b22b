"""``record`` against the twin: GSA cases with time lists, resumable, nothing half-written after a kill."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from graspstate.data.layout import list_cases, read_case
from graspstate.rig.record import load_presets, record
from tests.rig.conftest import OBJECT, rig_for

REPO = Path(__file__).resolve().parents[2]


def _presets(tmp_path: Path, entries: list[dict]) -> Path:
    path = tmp_path / "presets.yaml"
    path.write_text(json.dumps({"seed": 0, "objects": {OBJECT: entries}}))
    return path


def test_record_writes_gsa_cases_with_time_lists_and_resumes(twin, tmp_path):
    presets = _presets(tmp_path, [{"width_mm": 59.0, "force_n": 5.0, "label": "sliding"}, {"width_mm": 52.0, "force_n": 12.0}])
    out = tmp_path / "data"
    rows = record(rig_for(twin), presets, out, image_size=16)
    assert [r["skipped"] for r in rows] == [None, None]
    cases = list_cases(out)
    assert len(cases) == 2 and {c.name.force for c in cases} == {5, 12}
    case = read_case(cases[0].path)
    assert case.visual.shape[1:] == (16, 16, 3) and len(case.visual) == 35 and not case.nominal_times
    assert len(case.tactile) >= 60 and np.all(np.diff(case.tactile_times) > 0)
    assert abs(np.median(np.diff(case.visual_times)) - 1000 / 30) < 1 and case.visual_times[0] > 1.5e12  # epoch ms
    assert case.extras["state_per_visual_frame"].shape[0] == 35  # the twin's ground truth
    again = record(rig_for(twin), _presets(tmp_path, [{"width_mm": 59.0, "force_n": 5.0, "label": "sliding"}]), out, 16)
    assert again[0]["skipped"] == "exists"


@pytest.mark.parametrize("entry, match", [
    ({"width_mm": 50}, r"objects.yogurt_cup\[0\]: expected"),
    ({"width_mm": 50, "force_n": 5, "label": "gripped"}, "label: expected one of"),
    ({"width_mm": 500, "force_n": 5}, "outside the RG2"),
])
def test_presets_errors_name_the_entry(tmp_path, entry, match):
    with pytest.raises(ValueError, match=match):
        load_presets(_presets(tmp_path, [entry]))


def test_a_killed_record_leaves_no_half_written_case(twin, tmp_path):
    rig_yaml = tmp_path / "rig.yaml"
    cfg = rig_for(twin)
    rig_yaml.write_text(json.dumps({
        "xela": {"url": cfg.xela.url}, "rg2": {"host": cfg.rg2.host, "port": cfg.rg2.port},
        "arm": {"kind": "twin", "host": cfg.arm.host, "port": cfg.arm.port},
        "camera": {"source": cfg.camera.source, "jpeg_quality": None, "stamps": "nominal"},
        "protocol": {"lift_mm": 6.0, "hold_s": 0.1}}))
    presets = _presets(tmp_path, [{"width_mm": 59.0, "force_n": f, "label": "sliding"} for f in (4.0, 5.0, 6.0)])
    out = tmp_path / "data"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.Popen([sys.executable, "-m", "graspstate", "record", "--rig", str(rig_yaml), "--presets",
                             str(presets), "--out", str(out), "--image-size", "16"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    obj = out / OBJECT
    end = time.monotonic() + 90
    killed_during_write = False
    while proc.poll() is None and time.monotonic() < end:
        names = [p.name for p in obj.iterdir()] if obj.is_dir() else []
        if any(n.startswith(".tmp-") for n in names):  # inside write_case: kill it there
            killed_during_write = True
            break
        if any(not n.startswith(".") for n in names):  # one case done: kill during the next trial
            break
        time.sleep(0.001)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()
    for case in list_cases(out):  # whatever is under a real name is complete
        rec = read_case(case.path)
        assert len(rec.visual) == 35 and len(rec.visual_times) == 35
    visible = [p for p in obj.iterdir() if not p.name.startswith(".")] if obj.is_dir() else []
    assert len(visible) == len(list_cases(out))
    print("killed during write" if killed_during_write else "killed between cases")


def test_record_cli_with_an_unreachable_gripper_is_one_clear_line(tmp_path, capsys):
    from graspstate.cli import main
    from graspstate.rig.twin_servers import free_port

    rig_yaml = tmp_path / "rig.yaml"
    rig_yaml.write_text(json.dumps({"rg2": {"host": "127.0.0.1", "port": free_port("127.0.0.1"), "timeout_s": 0.3}}))
    presets = _presets(tmp_path, [{"width_mm": 59.0, "force_n": 5.0, "label": "sliding"}])
    assert main(["record", "--rig", str(rig_yaml), "--presets", str(presets), "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("graspstate record: error: RG2 at 127.0.0.1:") and "unreachable" in err[0]
    assert not (tmp_path / "d").exists()
