"""Atomic writes of files and folders: the one way graspstate puts anything on disk.

Every output is first written under a hidden temporary name beside its target
(``.tmp-<name>-<pid>-<random>``, so readers that skip dot-entries never see it), flushed to disk
(``fsync`` of each file, then of the folder), and renamed into place in one step. So:

- a reader sees the old content or the new one, never half of either;
- a write that fails (an exception, a full disk, Ctrl-C) removes its temporary and leaves what was
  there untouched; a killed writer leaves only a hidden temporary, which :func:`clean_stale_temps`
  removes later (its process id says whether its writer is still alive);
- permissions follow the umask, as for any ``open()``: files ``0666 & ~umask`` and folders
  ``0777 & ~umask`` (``tempfile.mkstemp``'s 0600 / ``mkdtemp``'s 0700 would hide outputs from the
  other users of a shared machine).

A folder replaces an existing one with Linux's ``renameat2(RENAME_EXCHANGE)`` when the system
offers it (the swap is atomic), otherwise by renaming the old one aside first and back on failure.
"""

from __future__ import annotations

import ctypes
import errno
import json
import os
import secrets
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

TMP_PREFIX = ".tmp-"


def _umask() -> int:
    """The process umask, read without changing it where Linux allows (``os.umask`` sets it briefly)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temp_name(target: os.PathLike | str) -> Path:
    """A fresh hidden name beside ``target`` that records the writer's process id."""
    target = Path(target)
    return target.with_name(f"{TMP_PREFIX}{target.name}-{os.getpid()}-{secrets.token_hex(4)}")


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(root: Path) -> None:
    """Flush every file and folder under ``root`` (folders last, so their entries are durable)."""
    for dirpath, _dirs, files in os.walk(root, topdown=False):
        for name in files:
            p = Path(dirpath) / name
            if not p.is_symlink():
                _fsync_path(p)
        _fsync_path(Path(dirpath))


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            path.unlink()
        except FileNotFoundError:
            pass


def _check_target(target: Path, want_dir: bool) -> None:
    """Refuse early (before any work) a target whose kind is wrong or whose folder is not writable."""
    if target.exists() or target.is_symlink():
        if want_dir and not target.is_dir():
            raise FileExistsError(errno.EEXIST, "exists and is not a folder", str(target))
        if not want_dir and target.is_dir():
            raise IsADirectoryError(errno.EISDIR, "is a folder, expected a file path", str(target))
    parent = target.parent
    if parent.exists() and not parent.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "is not a folder", str(parent))


@contextmanager
def temp_file(target: os.PathLike | str) -> Iterator[Path]:
    """Yield a temporary path to write; on a clean exit it is flushed and renamed onto ``target``.

    The temporary is created (empty, mode per umask) before the body runs, so writers that open the
    path themselves (``torch.save``, ``savefig``, ONNX export) keep that mode.
    """
    target = Path(target)
    _check_target(target, want_dir=False)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(target)
    os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
    try:
        yield tmp
        if not tmp.is_file():
            raise FileNotFoundError(errno.ENOENT, "the writer left no file to rename into place", str(tmp))
        # Some writers (safetensors) replace the file with their own 0600 one: apply the umask again.
        os.chmod(tmp, 0o666 & ~_umask())
        _fsync_path(tmp)
        os.replace(tmp, target)
        _fsync_path(target.parent)
    except BaseException:
        _remove(tmp)
        raise


def write_file(target: os.PathLike | str, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp_path)``, then rename the result onto ``target`` (see :func:`temp_file`)."""
    with temp_file(target) as tmp:
        write(tmp)
    return Path(target)


def write_bytes(target: os.PathLike | str, data: bytes) -> Path:
    return write_file(target, lambda tmp: tmp.write_bytes(data))


def write_text(target: os.PathLike | str, text: str, encoding: str = "utf-8") -> Path:
    return write_file(target, lambda tmp: tmp.write_text(text, encoding=encoding))


def write_json(target: os.PathLike | str, data: Any, indent: int | None = 2) -> Path:
    """Indented JSON with a final newline; non-finite floats are refused, not written as NaN."""
    return write_text(target, json.dumps(data, indent=indent, allow_nan=False) + "\n")


def copy_file(src: os.PathLike | str, target: os.PathLike | str) -> Path:
    return write_file(target, lambda tmp: shutil.copyfile(src, tmp))


# --------------------------------------------------------------------------- folders

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths atomically (Linux ``renameat2``); False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap_in(tmp: Path, target: Path) -> None:
    """Put folder ``tmp`` at ``target``, replacing what is there; on failure ``target`` is untouched."""
    if not (target.exists() or target.is_symlink()):
        os.replace(tmp, target)
        return
    if _exchange(tmp, target):
        _remove(tmp)  # ``tmp`` now holds the old content
        return
    old = temp_name(target)
    os.replace(target, old)
    try:
        os.replace(tmp, target)
    except BaseException:
        os.replace(old, target)
        raise
    _remove(old)


@contextmanager
def temp_dir(target: os.PathLike | str, *, replace: bool = True) -> Iterator[Path]:
    """Yield an empty temporary folder; on a clean exit it is flushed and swapped in as ``target``.

    ``replace=False`` refuses (``FileExistsError``) when ``target`` already exists, checked both before
    the body runs and at the rename, so two writers never overwrite each other's folder.
    """
    target = Path(target)
    _check_target(target, want_dir=True)
    if not replace and target.exists():
        raise FileExistsError(errno.EEXIST, "already exists", str(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(target)
    os.mkdir(tmp, 0o777)
    try:
        yield tmp
        _fsync_tree(tmp)
        if replace:
            _swap_in(tmp, target)
        else:
            os.rename(tmp, target)  # fails on an existing non-empty folder
        _fsync_path(target.parent)
    except BaseException:
        _remove(tmp)
        raise


def write_dir(target: os.PathLike | str, fill: Callable[[Path], Any], *, replace: bool = True) -> Path:
    """Call ``fill(tmp_folder)``, then swap the folder in as ``target`` (see :func:`temp_dir`)."""
    with temp_dir(target, replace=replace) as tmp:
        fill(tmp)
    return Path(target)


# --------------------------------------------------------------------------- clean-up


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _writer_pid(name: str) -> int | None:
    """The process id recorded in a temporary's name, or None for names not made by this module."""
    parts = name[len(TMP_PREFIX):].rsplit("-", 2)
    if len(parts) != 3 or not parts[1].isdigit():
        return None
    return int(parts[1])


def clean_stale_temps(folder: os.PathLike | str, *, depth: int = 1) -> list[Path]:
    """Remove temporaries left by killed writers in ``folder`` and ``depth`` levels of sub-folders.

    Writers still alive (their process id answers) keep their temporaries.
    """
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    stack = [(folder, 0)]
    while stack:
        d, level = stack.pop()
        try:
            entries = list(os.scandir(d))
        except OSError:
            continue
        for e in entries:
            if e.name.startswith(TMP_PREFIX):
                pid = _writer_pid(e.name)
                if pid is not None and not _alive(pid):
                    _remove(Path(e.path))
                    removed.append(Path(e.path))
            elif level < depth and e.is_dir(follow_symlinks=False) and not e.name.startswith("."):
                stack.append((Path(e.path), level + 1))
    return sorted(removed)
