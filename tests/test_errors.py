"""User errors become one line ``graspstate CMD: error: <file>: <problem>`` (exit 2); bugs keep tracebacks."""

from __future__ import annotations

import errno

import pytest

from graspstate import cli
from graspstate.errors import UserError, describe, read_text


def test_user_error_reads_file_then_problem():
    err = UserError("/data/x.csv", "row 3: expected 48 numbers")
    assert str(err) == "/data/x.csv: row 3: expected 48 numbers" and err.file == "/data/x.csv"
    assert isinstance(err, ValueError)


@pytest.mark.parametrize("err, line", [
    (PermissionError(errno.EACCES, "Permission denied", "/out/run"), "/out/run: permission denied"),
    (IsADirectoryError(errno.EISDIR, "Is a directory", "/out/m.onnx"), "/out/m.onnx: is a folder, expected a file"),
    (NotADirectoryError(errno.ENOTDIR, "Not a directory", "/out/file"), "/out/file: is not a folder"),
    (FileNotFoundError("/x/config.json: checkpoint config not found"), "/x/config.json: checkpoint config not found"),
    (ValueError("lr: expected a finite number"), "lr: expected a finite number"),
])
def test_describe_names_the_file(err, line):
    assert describe(err).startswith(line)


def test_describe_leaves_bugs_alone():
    assert describe(TypeError("unsupported operand")) is None
    assert describe(RuntimeError("CUDA kernel failed")) is None


def test_read_text_names_the_file_and_the_byte(tmp_path):
    p = tmp_path / "t.csv"
    p.write_bytes("a,b\n1,caf\xe9\n".encode("latin-1"))
    with pytest.raises(UserError, match=r"t\.csv: not valid UTF-8 text \(byte 0xe9 at offset 9\)"):
        read_text(p)


def _run_raising(monkeypatch, capsys, exc):
    def handler(args):
        raise exc

    parser = cli.build_parser(["info", "somewhere"])
    monkeypatch.setattr(cli, "build_parser", lambda *args: parser)
    parser._subparsers._group_actions[0].choices["info"].set_defaults(_handler=handler)
    code = cli.main(["info", "somewhere"])
    return code, capsys.readouterr()


def test_main_prints_one_line_on_stderr_with_exit_2(monkeypatch, capsys):
    code, out = _run_raising(monkeypatch, capsys, PermissionError(errno.EACCES, "Permission denied", "/ro/out"))
    assert code == 2 and out.out == ""
    assert out.err == "graspstate info: error: /ro/out: permission denied (not readable or not writable by this user)\n"


def test_main_keeps_the_traceback_of_a_bug(monkeypatch, capsys):
    with pytest.raises(TypeError):
        _run_raising(monkeypatch, capsys, TypeError("a bug"))


@pytest.mark.parametrize("command", [
    ["train", "--model", "compact_c3d", "--data", "somewhere"],
    ["simulate", "--objects", "cake_box", "--trials-per-object", "1"],
    ["sweep", "--table", "length", "--data", "somewhere"],
])
def test_output_folder_that_is_a_file_is_refused_before_any_work(tmp_path, capsys, command):
    target = tmp_path / "taken"
    target.write_text("keep me")
    assert cli.main([*command, "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"graspstate {command[0]}: error: {target}: exists and is not a folder") and err.count("\n") == 1
    assert target.read_text() == "keep me"
    assert cli.main([*command, "--out", str(target / "below")]) == 2
    assert f"{target}: is a file, so the" in capsys.readouterr().err


def test_unwritable_output_folder_is_named(tmp_path, capsys, monkeypatch):
    import graspstate.errors as errors

    monkeypatch.setattr(errors.os, "access", lambda path, mode: str(path) != str(tmp_path))
    assert cli.main(["simulate", "--objects", "cake_box", "--out", str(tmp_path / "new")]) == 2
    assert capsys.readouterr().err == (f"graspstate simulate: error: {tmp_path}: not writable by this user "
                                       f"(the dataset folder {tmp_path / 'new'} goes there)\n")


def test_graspstate_traceback_keeps_the_traceback_of_a_user_error(monkeypatch, capsys):
    monkeypatch.setenv("GRASPSTATE_TRACEBACK", "1")
    with pytest.raises(PermissionError):
        _run_raising(monkeypatch, capsys, PermissionError(errno.EACCES, "Permission denied", "/ro/out"))
