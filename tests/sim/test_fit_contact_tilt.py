"""scripts/fit_contact_tilt.py: re-encodes stored true forces through a tilted contact and scores tilts."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from graspstate.sim.sensors import TactileSensorModel

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "fit_contact_tilt.py"


def _script():
    spec = importlib.util.spec_from_file_location("fit_contact_tilt", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _even(load_n: float, rows: int) -> np.ndarray:
    f = np.zeros((rows, 4, 4, 3))
    f[..., 2] = load_n / 16
    return f


def test_a_tilt_concentrates_a_light_load_on_fewer_taxels():
    mod = _script()
    times = np.arange(60) * 15.0
    flat = mod.encode_case(_even(0.4, 60), times, TactileSensorModel.ideal(), np.random.default_rng(0))
    tilted_model = TactileSensorModel(**{**TactileSensorModel.ideal().__dict__, "tilt_mm": 0.4})
    tilted = mod.encode_case(_even(0.4, 60), times, tilted_model, np.random.default_rng(0))
    assert flat.shape == tilted.shape == (60, 4, 4, 3) and flat.dtype == np.uint8
    loaded = lambda px: (px[-1, ..., 0] > 20).sum()  # noqa: E731
    assert loaded(tilted) < loaded(flat) == 16


def test_the_script_scores_every_tilt_and_names_the_best(tmp_path, real_tactile_root, monkeypatch, capsys):
    real = real_tactile_root.parent / "gsa-tactile-raw-3obj"
    if not real.is_dir():
        pytest.skip(f"{real} not found")
    for label, load in ((0, 0.5), (1, 4.0), (2, 25.0)):
        case = tmp_path / "sim" / "cube" / f"40_{3 if label < 2 else 30}_{label}"
        (case / "tactile").mkdir(parents=True)
        np.save(case / "tactile_forces.npy", _even(load, 95).astype(np.float32))
        np.save(case / "tactile" / "tactile_time_list.npy", 1.5e12 + np.arange(95) * 15.2)
    monkeypatch.setattr(sys, "argv", ["fit_contact_tilt.py", str(tmp_path / "sim"), str(real), "--tilts", "0,0.25",
                                      "--means", "0,0.1"])
    _script().main()
    out = capsys.readouterr().out
    assert "tilt 0.000" in out and "tilt 0.250" in out and "best tilt:" in out
    assert "mean 0.000: x_top_share" in out and "mean 0.100: x_top_share" in out and "best mean tilt:" in out
    (tmp_path / "empty").mkdir()
    monkeypatch.setattr(sys, "argv", ["fit_contact_tilt.py", str(tmp_path / "empty"), str(real)])
    with pytest.raises(SystemExit, match="no tactile_forces"):
        _script().main()
