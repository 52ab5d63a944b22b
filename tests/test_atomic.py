"""The one atomic-write helper: permissions per umask, nothing half-written, nothing lost on failure."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from graspstate import atomic


@pytest.fixture
def umask():
    """Run a test under a chosen umask and restore the old one afterwards."""
    old = os.umask(0o022)
    yield lambda mask: os.umask(mask)
    os.umask(old)


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077])
def test_files_and_folders_follow_the_umask(tmp_path, umask, mask):
    umask(mask)
    f = atomic.write_text(tmp_path / "a.txt", "x")
    d = atomic.write_dir(tmp_path / "d", lambda tmp: (tmp / "inner.txt").write_text("y"))
    saved = atomic.write_file(tmp_path / "w.bin", lambda tmp: open(tmp, "wb").write(b"z"))
    assert _mode(f) == _mode(saved) == 0o666 & ~mask
    assert _mode(d) == 0o777 & ~mask
    assert _mode(d / "inner.txt") == 0o666 & ~mask


def test_write_replaces_content_and_leaves_no_temporary(tmp_path):
    atomic.write_text(tmp_path / "a.txt", "old")
    atomic.write_json(tmp_path / "a.txt", {"k": 1})
    assert (tmp_path / "a.txt").read_text() == '{\n  "k": 1\n}\n'
    assert _names(tmp_path) == ["a.txt"]


def test_a_failed_file_write_keeps_the_old_file_and_removes_its_temporary(tmp_path):
    target = atomic.write_text(tmp_path / "f.txt", "old")

    def explode(tmp):
        tmp.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic.write_file(target, explode)
    assert target.read_text() == "old" and _names(tmp_path) == ["f.txt"]
    with pytest.raises(ValueError):  # NaN is refused before anything is written
        atomic.write_json(target, {"loss": float("nan")})
    assert target.read_text() == "old" and _names(tmp_path) == ["f.txt"]


def test_a_writer_that_removes_its_file_is_an_error_not_an_empty_output(tmp_path):
    with pytest.raises(FileNotFoundError, match="left no file"):
        atomic.write_file(tmp_path / "x", lambda tmp: tmp.unlink())
    assert _names(tmp_path) == []


def test_a_failed_folder_write_keeps_the_old_folder(tmp_path):
    atomic.write_dir(tmp_path / "best", lambda tmp: (tmp / "w").write_text("good"))

    def half(tmp):
        (tmp / "w").write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic.write_dir(tmp_path / "best", half)
    assert (tmp_path / "best" / "w").read_text() == "good" and _names(tmp_path) == ["best"]


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "rename-aside"])
def test_folder_replace_swaps_whole_folders(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(atomic, "_exchange", lambda a, b: False)
    atomic.write_dir(tmp_path / "d", lambda tmp: (tmp / "old.txt").write_text("1"))
    atomic.write_dir(tmp_path / "d", lambda tmp: (tmp / "new.txt").write_text("2"))
    assert _names(tmp_path / "d") == ["new.txt"] and _names(tmp_path) == ["d"]


def test_rename_aside_puts_the_old_folder_back_when_the_second_rename_fails(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "_exchange", lambda a, b: False)
    atomic.write_dir(tmp_path / "d", lambda tmp: (tmp / "old.txt").write_text("1"))
    real = os.replace
    calls = []

    def flaky(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", flaky)
    with pytest.raises(OSError, match="No space"):
        atomic.write_dir(tmp_path / "d", lambda tmp: (tmp / "new.txt").write_text("2"))
    assert _names(tmp_path / "d") == ["old.txt"] and _names(tmp_path) == ["d"]


def test_replace_false_refuses_an_existing_folder(tmp_path):
    atomic.write_dir(tmp_path / "case", lambda tmp: (tmp / "a").write_text("1"), replace=False)
    with pytest.raises(FileExistsError):
        atomic.write_dir(tmp_path / "case", lambda tmp: (tmp / "b").write_text("2"), replace=False)
    assert _names(tmp_path / "case") == ["a"] and _names(tmp_path) == ["case"]


def test_wrong_kind_of_target_is_refused_before_any_work(tmp_path):
    (tmp_path / "dir").mkdir()
    (tmp_path / "file").write_text("keep")
    ran = []
    with pytest.raises(IsADirectoryError) as err:
        atomic.write_file(tmp_path / "dir", ran.append)
    assert err.value.filename == str(tmp_path / "dir")
    with pytest.raises(FileExistsError):
        atomic.write_dir(tmp_path / "file", ran.append)
    with pytest.raises(NotADirectoryError):
        atomic.write_text(tmp_path / "file" / "x.txt", "x")
    assert ran == [] and (tmp_path / "file").read_text() == "keep"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_unwritable_folder_is_a_permission_error_naming_it(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    with pytest.raises(PermissionError):
        atomic.write_text(ro / "x.txt", "x")


def test_stale_temporaries_of_dead_writers_are_cleaned_live_ones_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead_pid = int(dead.stdout)
    (tmp_path / "obj").mkdir()
    stale_dir = tmp_path / "obj" / f".tmp-case-{dead_pid}-abcd1234"
    stale_dir.mkdir()
    (stale_dir / "0.jpg").write_bytes(b"half")
    stale_file = tmp_path / f".tmp-manifest.json-{dead_pid}-00ff00ff"
    stale_file.write_text("{")
    live = tmp_path / f".tmp-x-{os.getpid()}-deadbeef"
    live.write_text("mine")
    foreign = tmp_path / ".tmp-not-ours"
    foreign.write_text("?")
    removed = atomic.clean_stale_temps(tmp_path)
    assert removed == sorted([stale_dir, stale_file])
    assert live.exists() and foreign.exists() and (tmp_path / "obj").is_dir()


_KILLED_WRITER = textwrap.dedent("""
    import os, sys, time
    from graspstate import atomic
    target = sys.argv[1]
    def slow(tmp):
        with open(tmp, "w") as f:
            f.write("new-half")
            f.flush()
            print("writing", flush=True)
            time.sleep(30)
    atomic.write_file(target, slow)
""")


def test_a_killed_writer_leaves_the_old_file_and_a_hidden_temporary_that_cleanup_removes(tmp_path):
    target = atomic.write_text(tmp_path / "result.json", "old")
    env = {**os.environ, "PYTHONPATH": str(Path(atomic.__file__).parents[1])}
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(target)], stdout=subprocess.PIPE,
                            text=True, env=env)
    assert proc.stdout.readline().strip() == "writing"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert target.read_text() == "old"
    visible = [n for n in _names(tmp_path) if not n.startswith(".")]
    assert visible == ["result.json"]
    assert len(atomic.clean_stale_temps(tmp_path)) == 1 and _names(tmp_path) == ["result.json"]
