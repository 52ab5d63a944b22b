"""The train / evaluate / sweep sub-commands: flags over the config file, one-line errors."""

from __future__ import annotations

from graspstate.cli import main
from graspstate.training.api import resolve_config


def test_preset_flag_and_overrides(tmp_path):
    cfg = resolve_config(None, tmp_path / "run", False, preset="paper", epochs=3, lr=None, model="compact_c3d")
    assert cfg.lr == 1e-7 and cfg.batch_size == 8 and cfg.epochs == 3 and cfg.model == "compact_c3d"
    (tmp_path / "run.yaml").write_text("epochs: 4\nlr: 0.001\n")
    cfg = resolve_config(tmp_path / "run.yaml", tmp_path / "run", False, epochs=9, lr=None)
    assert cfg.epochs == 9 and cfg.lr == 0.001  # a flag beats the file; an unset flag does not


def test_resume_reads_the_runs_own_config(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("model: compact_c3d\nepochs: 4\n")
    assert resolve_config(None, run, True, epochs=6).model == "compact_c3d"
    assert resolve_config(None, run, True, epochs=6).epochs == 6


def test_unknown_key_is_one_line_on_stderr_with_exit_2(tmp_path, capsys):
    (tmp_path / "run.yaml").write_text("learning_rate: 1\n")
    code = main(["train", "--config", str(tmp_path / "run.yaml"), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2 and "unknown key(s) ['learning_rate']" in err and "valid keys:" in err
    assert "Traceback" not in err


def test_missing_data_root_and_unknown_model(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "run"), "--model", "compact_c3d"]) == 2
    assert "no dataset root given" in capsys.readouterr().err
    assert main(["evaluate", "--run", str(tmp_path / "nothing")]) == 2
    assert "not a training run folder" in capsys.readouterr().err
    assert main(["sweep", "--table", "length", "--data", str(tmp_path), "--out", str(tmp_path / "s"),
                 "--scale", "fast"]) == 2
    assert "--scale: cannot read 'fast'" in capsys.readouterr().err


def test_tactile_redraw_flag_hands_the_simulated_pad_in(tiny_root, tmp_path, capsys):
    # a recorded-style dataset has no manifest: the simulator's pad (handed in by the CLI) names it
    code = main(["train", "--data", str(tiny_root), "--model", "compact_c3d", "--out", str(tmp_path / "run"),
                 "--epochs", "1", "--image-size", "16", "--tactile-redraw", "0.5", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "manifest.json" in err and "graspstate simulate" in err and "Traceback" not in err
