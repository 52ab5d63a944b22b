"""Errors a user can fix (a bad file, a bad value), and the one line the CLI prints for each.

Anything that is the user's to fix raises :class:`UserError` (or a subclass) carrying the file and
the problem; ``cli.main`` turns it into ``graspstate CMD: error: <file>: <problem>`` on stderr with
exit status 2. Operating-system errors about a named path (missing, not writable, a folder where a
file was expected) get the same treatment through :func:`describe`. Everything else is a bug and
keeps its traceback.
"""

from __future__ import annotations

import os
from pathlib import Path

EXIT_USER_ERROR = 2


class UserError(ValueError):
    """``file`` (a path, or a setting's name) and what is wrong with it; ``str()`` is ``file: problem``.

    A ``ValueError`` so that code that already catches ``ValueError`` for bad input keeps working.
    """

    def __init__(self, file: os.PathLike | str | None, problem: str):
        self.file = None if file is None else str(file)
        self.problem = problem
        super().__init__(f"{self.file}: {problem}" if self.file else problem)

    def __str__(self) -> str:  # not KeyError's quoted repr in subclasses that are also KeyErrors
        return str(self.args[0])


def _os_problem(err: OSError) -> str:
    if isinstance(err, PermissionError):
        return "permission denied (not readable or not writable by this user)"
    if isinstance(err, IsADirectoryError):
        return "is a folder, expected a file"
    if isinstance(err, NotADirectoryError):
        return "is not a folder"
    if isinstance(err, FileNotFoundError):
        return "no such file or folder"
    if isinstance(err, FileExistsError):
        return err.strerror or "already exists"
    return err.strerror or str(err)


def describe(err: BaseException) -> str | None:
    """The ``<file>: <problem>`` line for a user-fixable error, or None for a bug (keep the traceback)."""
    if isinstance(err, UserError):
        return str(err)
    if isinstance(err, UnicodeDecodeError):
        return f"input is not valid UTF-8 text (byte {err.object[err.start]:#04x} at offset {err.start})"
    if isinstance(err, OSError):
        if err.filename is None:  # the project's own OSErrors carry "<file>: <problem>" as message
            return str(err)
        line = f"{Path(os.fsdecode(err.filename))}: {_os_problem(err)}"
        if err.filename2 is not None:
            line += f" (while renaming to {os.fsdecode(err.filename2)})"
        return line
    if isinstance(err, ValueError):
        return str(err)  # the project's own ValueErrors read "<file or field>: <problem>"
    return None


def decode_utf8(data: bytes, path: os.PathLike | str) -> str:
    """``data`` as UTF-8 text; a bad byte is a :class:`UserError` naming ``path`` and the offset."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise UserError(path, f"not valid UTF-8 text (byte {data[err.start]:#04x} at offset {err.start}); "
                              "save the file as UTF-8") from err


def read_text(path: os.PathLike | str) -> str:
    """A text file read as UTF-8, with a bad byte reported as a :class:`UserError` naming the file."""
    return decode_utf8(Path(path).read_bytes(), path)


def check_output_folder(path: os.PathLike | str, what: str = "output folder") -> Path:
    """Refuse, before any work, an output folder path that cannot be one (a file, below a file) or
    that this user cannot write (the nearest existing folder is checked)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(path, f"exists and is not a folder (expected the {what})")
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise UserError(probe, f"is a file, so the {what} {path} cannot be created below it")
    if probe.exists() and not os.access(probe, os.W_OK | os.X_OK):
        raise UserError(probe, f"not writable by this user (the {what} {path} goes there)")
    return path


def check_output_file(path: os.PathLike | str, what: str = "output file") -> Path:
    """Refuse, before any work, an output file path that is a folder or cannot be created."""
    path = Path(path)
    if path.is_dir():
        raise UserError(path, f"is a folder, expected the {what}")
    check_output_folder(path.parent, f"folder of the {what}")
    return path
