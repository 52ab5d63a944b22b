"""The dataset generator: GSA layout round trip, manifest, resume, presets, CLI."""

import json
import shutil

import numpy as np
import pytest

from graspstate.cli import main
from graspstate.data.layout import list_cases, read_case
from graspstate.sim.generate import (
    CALIBRATION_JSON, MANIFEST_CSV, MANIFEST_JSON, OUTCOME_FIELDS, Calibration, GenerateOptions,
    plan_object, simulate,
)
from graspstate.sim.sensors import tactile_to_image
from graspstate.sim.trial import APPROPRIATE, EXCESSIVE, SLIDING, STATE_COLUMNS, TrialConfig

OPTIONS = GenerateOptions(trials_per_object=3, image_size=16, progress=False)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("simdata")
    rows = simulate(root, ["cake_box"], OPTIONS)
    return root, rows


def test_output_round_trips_through_read_case(generated, catalogue):
    root, rows = generated
    refs = list_cases(root)
    assert sorted(r.folder for r in refs) == sorted(r["case"] for r in rows) and len(refs) == 3
    cfg = TrialConfig()
    for ref in refs:
        rec = read_case(ref.path)
        first = int(np.ceil(cfg.record_start_s * cfg.camera_hz - 1e-9))  # recorded from just before the lift
        assert rec.visual.shape == (int(cfg.duration_s * cfg.camera_hz) + 1 - first, 16, 16, 3)
        assert not rec.nominal_times
        assert np.all(np.diff(rec.visual_times) > 0) and np.all(np.diff(rec.tactile_times) > 0)
        forces = rec.extras["tactile_forces"]
        assert forces.shape == (len(rec.tactile), 4, 4, 3) and forces.dtype == np.float32
        # the tactile JPG encodes the pad's reading of the true forces: x follows the normal load
        # (quality-100 JPEGs keep every taxel within a count or two)
        x, normal = rec.tactile[..., 0].astype(float).mean(axis=(1, 2)), forces[..., 2].sum(axis=(1, 2))
        if (normal > 1.0).any():
            assert x[normal > 1.0].min() > 20  # a clear load reads clearly on x
        if (normal < 0.01).any():
            assert np.median(x[normal < 0.01]) < 15  # no load: x at the floor (up to noise and the pad's lag)
        assert rec.extras["state_per_visual_frame"].shape == (len(rec.visual), len(STATE_COLUMNS))
        outcome = dict(zip(OUTCOME_FIELDS, rec.extras["trial_outcome"]))
        assert int(outcome["label"]) == ref.label
    assert not list(root.glob("*/.tmp-*"))


def test_manifest_records_presets_outcomes_and_split(generated, catalogue):
    root, rows = generated
    doc = json.loads((root / MANIFEST_JSON).read_text())
    assert doc["split"]["test"] == list(catalogue.held_out) and len(doc["split"]["train"]) == 13
    assert [r["case"] for r in doc["trials"]] == [r["case"] for r in rows]
    assert [r["target_label"] for r in rows] == [0, 1, 2]
    for r in rows:
        assert r["case"].startswith(f"{r['width_mm']:g}_{r['force_n']}_".replace(".0_", "_"))
        assert r["case"].endswith(f"_{r['label']}")
    lines = (root / MANIFEST_CSV).read_text().strip().splitlines()
    assert len(lines) == 4 and lines[0].startswith("object,trial,case")
    assert "cake_box" in json.loads((root / CALIBRATION_JSON).read_text())


def test_generator_resumes_and_skips_finished_cases(generated):
    root, rows = generated
    obj = root / "cake_box"
    gone = [obj / r["case"] for r in rows[:2]]
    kept = obj / rows[2]["case"]
    before = {p.name: np.load(p / "tactile_forces.npy") for p in gone}
    kept_mtime = kept.stat().st_mtime_ns
    for p in gone:
        shutil.rmtree(p)
    (obj / ".tmp-9_9_1-killed").mkdir()  # what a killed writer leaves behind: ignored
    again = simulate(root, ["cake_box"], GenerateOptions(trials_per_object=3, image_size=16, workers=2, progress=False))
    assert [r["case"] for r in again] == [r["case"] for r in rows]
    assert kept.stat().st_mtime_ns == kept_mtime
    for name, forces in before.items():
        np.testing.assert_array_equal(np.load(obj / name / "tactile_forces.npy"), forces)
    assert len(list_cases(root)) == 3


def test_output_passes_graspstate_validate(generated, capsys):
    root, _ = generated
    assert main(["validate", str(root)]) == 0
    out = capsys.readouterr().out
    assert "OK: 3 case(s)" in out and "warning" in out


def test_cli_simulate_resumes_with_nothing_to_do(generated, capsys):
    root, _ = generated
    code = main(["simulate", "--out", str(root), "--objects", "cake_box", "--trials-per-object", "3",
                 "--image-size", "16", "--no-progress"])
    assert code == 0
    assert "cake_box" in capsys.readouterr().out


def test_resume_with_other_settings_is_refused(generated, tmp_path, capsys):
    root, _ = generated
    cfg = tmp_path / "trial.yaml"
    cfg.write_text("lift_speed_mm_s: 20\n")
    code = main(["simulate", "--out", str(root), "--objects", "cake_box", "--trials-per-object", "3",
                 "--image-size", "16", "--no-progress", "--trial-config", str(cfg)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith(f"graspstate simulate: error: {root / 'manifest.json'}: ")
    assert "different trial config (lift_speed_mm_s: 10.0 there, 20.0 now)" in err
    code = main(["simulate", "--out", str(root), "--objects", "cake_box", "--trials-per-object", "3",
                 "--image-size", "16", "--no-progress", "--seed", "7"])
    assert code == 2 and "different seed (0 there, 7 now)" in capsys.readouterr().err
    with pytest.raises(ValueError, match="different image_size"):
        simulate(root, ["cake_box"], GenerateOptions(trials_per_object=3, image_size=24, progress=False))
    with pytest.raises(ValueError, match="planned with near_limit_share 0.0, not 0.5"):
        simulate(root, ["cake_box"], GenerateOptions(trials_per_object=3, image_size=16, progress=False,
                                                     near_limit_share=0.5))


def test_unknown_held_out_object_fails_before_any_work(tmp_path):
    with pytest.raises(KeyError, match="nope"):
        simulate(tmp_path, ["cake_box"], GenerateOptions(trials_per_object=1, held_out=("nope",), progress=False))
    assert not (tmp_path / CALIBRATION_JSON).exists()


def _calibration(slip: float, damage: float) -> Calibration:
    forces = (3.0, 5.0, 8.0, 11.0, 15.0, 20.0, 27.0, 40.0)
    return Calibration("cake_box", slip, damage, 1.3, forces, tuple(20.0 if f < slip else 0.2 for f in forces),
                       tuple(1.0 + f / 1.3 for f in forces))


def test_presets_aim_at_each_label_and_are_distinct(catalogue):
    spec = catalogue.get("cake_box")
    cal = _calibration(6.5, 13.0)
    plans = plan_object(spec, cal, 30, seed=1)
    assert [p.target_label for p in plans[:6]] == [0, 1, 2, 0, 1, 2]
    assert len({(p.width_mm, p.force_n) for p in plans}) == 30
    assert all(3 <= p.force_n <= 40 and 0 <= p.width_mm <= 110 for p in plans)
    for p in plans:
        assert not (p.target_label == SLIDING and p.mechanism == "force")  # sliding: a loose width
        if p.target_label == EXCESSIVE:
            assert p.force_n > cal.damage_force_n and p.width_mm < spec.width_mm - spec.damage_limit_mm
        if p.mechanism == "width" and p.target_label == SLIDING:
            assert spec.width_mm - 1.5 <= p.width_mm <= spec.width_mm + 1.5  # barely closing on it
        elif p.mechanism == "width":
            assert p.width_mm < spec.width_mm
    assert plans == plan_object(spec, cal, 30, seed=1)
    close = plan_object(spec, _calibration(10.0, 12.0), 30, seed=1)  # thresholds too close for margins
    assert {p.force_n for p in close if p.target_label == 1 and p.mechanism == "force"} == {11}
    with pytest.raises(ValueError, match="no room|do not"):
        plan_object(spec, _calibration(20.0, 12.0), 3, seed=1)


def test_near_limit_excessive_trials_stop_just_past_the_damage_limit(catalogue):
    spec = catalogue.get("cake_box")
    cal = _calibration(6.5, 13.0)
    plans = plan_object(spec, cal, 30, seed=1)
    assert plan_object(spec, cal, 30, seed=1, near_limit_share=0.0) == plans  # the default changes nothing
    near = plan_object(spec, cal, 30, seed=1, near_limit_share=1.0)
    assert [p for p in near if p.target_label != EXCESSIVE] == [p for p in plans if p.target_label != EXCESSIVE]
    excessive = [p for p in near if p.target_label == EXCESSIVE]
    assert excessive and all(p.mechanism == "width" for p in excessive)
    for p in excessive:  # a width target 1.1-1.7 damage limits in (plus the finger servo's give), a high force
        assert spec.width_mm - 2.5 * spec.damage_limit_mm < p.width_mm < spec.width_mm - 1.1 * spec.damage_limit_mm
        assert p.force_n >= min(1.5 * cal.damage_force_n, 40) - 0.5
    half = plan_object(spec, cal, 300, seed=1, near_limit_share=0.5)
    share = np.mean([p.mechanism == "width" for p in half if p.target_label == EXCESSIVE])
    assert 0.35 < share < 0.65
    with pytest.raises(ValueError, match="near_limit_share"):
        GenerateOptions(near_limit_share=1.5)


def test_options_are_validated():
    with pytest.raises(ValueError, match="workers"):
        GenerateOptions(workers=0)
    with pytest.raises(ValueError, match="image_size"):
        GenerateOptions(image_size=4)
    with pytest.raises(ValueError, match="executor: expected one of local, ray"):
        GenerateOptions(executor="dask")
    with pytest.raises(ValueError, match="only used with executor 'ray'"):
        GenerateOptions(address="10.0.0.1:6379")


# ------------------------------------------------------------------ mixed and foreign datasets


def _listing(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _copy(generated, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(generated[0], root)
    return root


def test_manifest_carries_the_generating_config_hash(generated):
    from graspstate.data.manifest import config_hash

    doc = json.loads((generated[0] / MANIFEST_JSON).read_text())
    assert doc["config_hash"] == config_hash(doc["settings"]) and len(doc["config_hash"]) == 64
    assert set(doc["settings"]["objects"]) == {"cake_box"}


def test_simulate_refuses_a_folder_holding_another_dataset(tmp_path, capsys):
    from tests.factories import write_tiny_dataset

    other = write_tiny_dataset(tmp_path / "other", objects=("cake_box",), cases_per_label=1, image_size=48)
    before = _listing(other)
    code = main(["simulate", "--out", str(other), "--objects", "cake_box", "--trials-per-object", "3",
                 "--image-size", "32", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert err.startswith(f"graspstate simulate: error: {other}: holds 1 entry (e.g. 'cake_box') but no manifest.json")
    assert _listing(other) == before  # nothing added, nothing removed


def test_simulate_refuses_a_changed_catalogue(generated, tmp_path, capsys):
    from graspstate.sim.objects import CATALOGUE_PATH

    root = _copy(generated, tmp_path)
    before = _listing(root)
    import yaml

    doc = yaml.safe_load(CATALOGUE_PATH.read_text())
    doc["objects"]["cake_box"]["mass_kg"] = float(doc["objects"]["cake_box"]["mass_kg"]) * 1.5  # a changed entry
    (tmp_path / "cat.yaml").write_text(yaml.safe_dump(doc))
    code = main(["simulate", "--out", str(root), "--objects", "cake_box", "--trials-per-object", "3",
                 "--image-size", "16", "--no-progress", "--catalogue", str(tmp_path / "cat.yaml")])
    err = capsys.readouterr().err
    assert code == 2 and "object 'cake_box' was generated from a different catalogue entry" in err
    assert _listing(root) == before


def test_rerun_cleans_the_temporaries_of_a_killed_simulate(generated, tmp_path):
    root = _copy(generated, tmp_path)
    before = _listing(root)
    (root / "cake_box" / ".tmp-0.5_3_0-k1ll3d").mkdir()
    (root / "cake_box" / ".tmp-0.5_3_0-k1ll3d" / "visual").mkdir()
    (root / ".tmp-manifest.json-99999999-abcd0123").write_text("{half")
    simulate(root, ["cake_box"], OPTIONS)  # nothing left to simulate: a resume that finds all cases
    assert _listing(root) == before


def test_a_second_simulate_into_the_same_folder_is_refused(generated, tmp_path):
    import fcntl

    from graspstate.errors import UserError
    from graspstate.sim.generate import LOCK_FILE

    root = _copy(generated, tmp_path)
    with open(root / LOCK_FILE, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        with pytest.raises(UserError, match="another graspstate simulate is writing into this folder"):
            simulate(root, ["cake_box"], OPTIONS)


def test_validate_checks_the_manifest_against_the_folders(generated, tmp_path, capsys):
    from graspstate.data.layout import write_case
    from tests.factories import case_name, make_recording

    root = _copy(generated, tmp_path)
    assert main(["validate", str(root)]) == 0
    capsys.readouterr()
    foreign = write_case(root, "cake_box", case_name(1, 7), make_recording(1, n_visual=40, image_size=32))
    missing = sorted(p for p in (root / "cake_box").iterdir() if p.name != foreign.name)[0]
    shutil.rmtree(missing)
    doc = json.loads((root / MANIFEST_JSON).read_text())
    doc["settings"]["seed"] = 5
    (root / MANIFEST_JSON).write_text(json.dumps(doc))
    assert main(["validate", str(root)]) == 1
    out = capsys.readouterr().out
    assert f"{foreign}: case folder not listed in manifest.json" in out
    assert f"{foreign}: visual frames are 32x32 but manifest.json says image_size 16" in out
    assert f"{missing}: listed in manifest.json but missing on disk" in out
    assert f"{root / MANIFEST_JSON}: config_hash does not match its settings" in out


def test_appropriate_presets_sit_near_the_least_holding_force(catalogue):
    """Like every real appropriate recording (force-limited at the RG2's 3-6 N, ~1-2x what holds):
    force-limited appropriate grips between 1.05x and 1.5x the slip force (+ margins), few width-limited."""
    spec = catalogue.get("cake_box")
    cal = _calibration(3.0, 13.0)
    plans = [p for p in plan_object(spec, cal, 300, seed=2) if p.target_label == APPROPRIATE]
    forced = [p.force_n for p in plans if p.mechanism == "force"]
    assert forced and min(forced) >= 3 and max(forced) <= 6  # 3.45-6.0 N, rounded to whole newtons
    share = sum(p.mechanism == "width" for p in plans) / len(plans)
    assert 0.05 < share < 0.3, share


def test_a_worker_that_dies_is_reported_not_waited_for_forever():
    """A worker killed mid-trial (out of memory, a signal) ends the run with an error naming the
    stage; a multiprocessing.Pool would replace the worker and wait for its lost trial forever."""
    import subprocess
    import sys

    code = ("import os\nfrom graspstate.sim.generate import WorkerDied, _pool_map\n"
            "try:\n    list(_pool_map(os._exit, [3, 3, 3], 2, 'simulate', False))\n"
            "except WorkerDied as exc:\n    print('reported:', exc)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "reported: simulate: a worker process died" in out.stdout and "resumes" in out.stdout
