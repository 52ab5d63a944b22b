"""Check a GSA-layout dataset and list every problem at once (``graspstate validate``).

The loaders run the same per-case check (:func:`check_case`) and refuse a broken case with the
same message, so what ``validate`` prints is exactly what loading would complain about.
Each problem names the file or folder and what was expected.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from graspstate.data.manifest import MANIFEST_JSON, manifest_problems, read_manifest
from graspstate.data.layout import (
    NOMINAL_TACTILE_HZ,
    NOMINAL_VISUAL_HZ,
    TACTILE_DIR,
    TACTILE_TIMES,
    VISUAL_DIR,
    VISUAL_TIMES,
    CaseName,
    DataFormatError,
    case_csv_path,
    colour_problem,
    read_image,
    read_tactile_csv,
    times_problem,
)
from graspstate.domain import TAXEL_GRID


@dataclass(frozen=True)
class Problem:
    """One thing wrong (or, with ``warning``, worth knowing) about a file or folder."""

    path: Path
    message: str
    warning: bool = False

    def __str__(self) -> str:
        return f"{'warning: ' if self.warning else ''}{self.path}: {self.message}"

    def error(self) -> DataFormatError:
        return DataFormatError(self.path, self.message)


class BrokenCaseError(DataFormatError):
    """A case that failed its check; the message is the first problem, ``problems`` has them all."""

    def __init__(self, problems: list[Problem]):
        self.problems = problems
        first = problems[0]
        more = f" (and {len(problems) - 1} more problem(s) in this case)" if len(problems) > 1 else ""
        super().__init__(first.path, first.message + more)


@dataclass
class ModalityCheck:
    """What was found in one modality folder (or CSV): frame count, time stamps, frame size."""

    count: int = 0
    times: np.ndarray | None = None  # None when the time list is absent or unusable
    frame_size: tuple[int, int] | None = None  # (H, W)

    @property
    def rate_hz(self) -> float | None:
        """Measured mean rate over the recording (stamps in ms); None without stamps."""
        if self.times is None or len(self.times) < 2:
            return None
        return 1000.0 * (len(self.times) - 1) / float(self.times[-1] - self.times[0])


@dataclass
class CaseCheck:
    """The result of checking one case folder."""

    path: Path
    object: str
    name: CaseName | None
    problems: list[Problem] = field(default_factory=list)
    visual: ModalityCheck | None = None
    tactile: ModalityCheck | None = None
    tactile_source: str = ""  # "jpg", "csv" or "" (none usable)

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if not p.warning]

    @property
    def ok(self) -> bool:
        return not self.errors

    def raise_if_broken(self) -> None:
        if self.errors:
            raise BrokenCaseError(self.errors)


def _fmt_numbers(numbers: list[int], limit: int = 8) -> str:
    shown = ", ".join(f"{n}.jpg" for n in numbers[:limit])
    return shown + (f", ... ({len(numbers)} in all)" if len(numbers) > limit else "")


def _image_size(path: Path, decode: bool) -> tuple[int, int]:
    """(H, W) of an image; ``decode`` reads all pixels (catches truncated files), else the header."""
    if decode:
        return read_image(path).shape[:2]
    try:
        with Image.open(path) as im:
            size, problem = (im.size[1], im.size[0]), colour_problem(im.mode)
    except (OSError, SyntaxError) as exc:
        raise DataFormatError(path, f"unreadable image ({exc})") from exc
    if problem:
        raise DataFormatError(path, problem)
    return size


def check_frames(
    folder: Path, times_name: str, nominal_hz: float, expected_size: tuple[int, int] | None, decode: bool
) -> tuple[ModalityCheck, list[Problem]]:
    """Check a ``visual/`` or ``tactile/`` folder: numbering, images, time list."""
    problems: list[Problem] = []
    found = ModalityCheck()
    if not folder.is_dir():
        problems.append(Problem(folder, f"missing modality folder: expected {folder.name}/ with 0.jpg, 1.jpg, ... and {times_name}"))
        return found, problems
    numbered: dict[int, Path] = {}
    for p in folder.iterdir():
        if p.suffix.lower() != ".jpg":
            continue
        if p.suffix != ".jpg":
            problems.append(Problem(p, "frame file extension must be lower-case .jpg: the loaders read <n>.jpg "
                                       "and a case-sensitive disk would skip this frame"))
        elif not p.stem.isdigit():
            problems.append(Problem(p, "frame file name is not a frame number: expected <n>.jpg"))
        else:
            numbered[int(p.stem)] = p
    if not numbered:
        problems.append(Problem(folder, "no frames (<n>.jpg) in the folder"))
        return found, problems
    found.count = len(numbered)
    missing = sorted(set(range(max(numbered) + 1)) - set(numbered))
    if missing:
        problems.append(Problem(folder, f"frame numbers are not consecutive from 0: missing {_fmt_numbers(missing)} "
                                        f"(found {len(numbered)} frames, highest {max(numbered)}.jpg)"))
    size = expected_size
    for n in sorted(numbered):
        path = numbered[n]
        try:
            hw = _image_size(path, decode)
        except DataFormatError as exc:
            problems.append(Problem(path, exc.problem))
            continue
        if size is None:
            size = hw  # visual frames must all match the first readable frame
        elif hw != tuple(size):
            problems.append(Problem(path, f"image is {hw[1]}x{hw[0]}, expected {size[1]}x{size[0]}"))
    found.frame_size = tuple(size) if size else None
    times_path = folder / times_name
    if not times_path.exists():
        problems.append(Problem(times_path, f"no time list: nominal {nominal_hz:g} Hz time stamps will be used", warning=True))
        return found, problems
    try:
        times = np.asarray(np.load(times_path, allow_pickle=False), dtype=np.float64).reshape(-1)
    except (ValueError, OSError) as exc:
        problems.append(Problem(times_path, f"unreadable time list: expected a float .npy array ({exc})"))
        return found, problems
    problem = times_problem(times, found.count)
    if problem:
        problems.append(Problem(times_path, problem))
    else:
        found.times = times
    return found, problems


def check_csv(path: Path, object_name: str, name: CaseName | None) -> tuple[ModalityCheck, list[Problem]]:
    """Check a raw-tactile CSV and that its object/case columns match the folder it sits in."""
    try:
        csv = read_tactile_csv(path)
    except DataFormatError as exc:
        return ModalityCheck(), [Problem(exc.path, exc.problem)]
    problems = []
    if csv.object != object_name:
        problems.append(Problem(path, f"object column is {csv.object!r}, expected {object_name!r} (the object folder)"))
    if name is not None and csv.case != name:
        problems.append(Problem(path, f"case column is {str(csv.case)!r}, expected {str(name)!r} (the case folder)"))
    return ModalityCheck(len(csv.times), csv.times, TAXEL_GRID), problems


def uses_csv(case_dir: Path, tactile_csv: os.PathLike | str | None) -> bool:
    """Whether a case's tactile frames come from its raw-tactile CSV: when a CSV tree is given, or
    when the case has ``tactile_raw/<case>.csv`` and no ``tactile/`` JPG folder."""
    if tactile_csv is not None:
        return True
    return not (case_dir / TACTILE_DIR).exists() and case_csv_path(case_dir).is_file()


def check_case(
    case_dir: os.PathLike | str,
    *,
    decode: bool = True,
    tactile_csv: os.PathLike | str | None = None,
    require_visual: bool = False,
) -> CaseCheck:
    """Check one case folder; ``tactile_csv`` is the root of a separate CSV-variant tree.

    A case needs a tactile source (``tactile/`` JPGs or ``tactile_raw/<case>.csv``). ``visual/`` may
    be absent only in the CSV variant (the real CSV recordings have no camera stream) unless
    ``require_visual``. Extra ``<case>/*.npy`` files (simulator ground truth) are allowed.
    """
    case_dir = Path(case_dir)
    object_name = case_dir.parent.name
    check = CaseCheck(case_dir, object_name, None)
    try:
        check.name = CaseName.parse(case_dir.name, case_dir)
    except DataFormatError as exc:
        check.problems.append(Problem(exc.path, exc.problem))
    csv_path = case_csv_path(case_dir, tactile_csv)
    has_csv, use_csv = csv_path.is_file(), uses_csv(case_dir, tactile_csv)
    if tactile_csv is not None and not has_csv:
        check.problems.append(Problem(csv_path, "missing raw-tactile CSV for this case"))
    if has_csv:  # checked whenever present, used when asked for or when there are no tactile JPGs
        from_csv, found = check_csv(csv_path, object_name, check.name)
        check.problems += found
        if use_csv:
            check.tactile, check.tactile_source = from_csv, "csv" if from_csv.count else ""
    if tactile_csv is None and ((case_dir / TACTILE_DIR).exists() or not has_csv):
        tactile, found = check_frames(case_dir / TACTILE_DIR, TACTILE_TIMES, NOMINAL_TACTILE_HZ, TAXEL_GRID, decode)
        check.problems += found
        if not use_csv:
            check.tactile, check.tactile_source = tactile, "jpg" if tactile.count else ""
    if (case_dir / VISUAL_DIR).exists() or require_visual or not has_csv:
        check.visual, found = check_frames(case_dir / VISUAL_DIR, VISUAL_TIMES, NOMINAL_VISUAL_HZ, None, decode)
        check.problems += found
    for extra in sorted(case_dir.glob("*.npy")):
        try:
            np.load(extra, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError) as exc:
            check.problems.append(Problem(extra, f"unreadable extra array: expected a .npy file ({exc})"))
    return check


@dataclass
class DatasetCheck:
    """Every case check of a dataset plus dataset-level problems (empty objects, bad names)."""

    root: Path
    cases: list[CaseCheck] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)

    @property
    def all_problems(self) -> list[Problem]:
        return self.problems + [p for c in self.cases for p in c.problems]

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.all_problems if not p.warning]


def check_dataset(
    root: os.PathLike | str, *, decode: bool = True, tactile_csv: os.PathLike | str | None = None,
    progress: bool = False,
) -> DatasetCheck:
    """Check every object and case under ``root``, collecting all problems (never stopping early)."""
    root = Path(root)
    result = DatasetCheck(root)
    if not root.is_dir():
        raise DataFormatError(root, "dataset root does not exist or is not a folder")
    objects = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not objects:
        result.problems.append(Problem(root, "no object folders: expected <root>/<object>/<width>_<force>_<label>/"))
    case_dirs = []
    for obj in objects:
        cases = sorted(c for c in obj.iterdir() if c.is_dir() and not c.name.startswith("."))
        if not cases:
            result.problems.append(Problem(obj, "empty object: expected case folders <width>_<force>_<label>/"))
        case_dirs += cases
    for case_dir in tqdm(case_dirs, desc="checking cases", unit="case", disable=not progress):
        result.cases.append(check_case(case_dir, decode=decode, tactile_csv=tactile_csv))
    try:
        manifest = read_manifest(root)
    except ValueError as exc:
        result.problems.append(Problem(root / MANIFEST_JSON, str(exc).split(": ", 1)[1]))
        manifest = None
    if manifest is not None:
        sizes = {c.path: c.visual.frame_size if c.visual else None for c in result.cases}
        result.problems += [Problem(p, m) for p, m in manifest_problems(root, manifest, case_dirs, sizes)]
    return result


def run_validate(root: os.PathLike | str, *, decode: bool = True, tactile_csv: os.PathLike | str | None = None,
                 out=None) -> int:
    """Print every problem, one per line, then a one-line verdict; exit code 1 when any error."""
    out = out or sys.stdout
    result = check_dataset(root, decode=decode, tactile_csv=tactile_csv, progress=out is sys.stdout and sys.stderr.isatty())
    for problem in result.all_problems:
        print(problem, file=out)
    n_err = len(result.errors)
    n_warn = len(result.all_problems) - n_err
    bad_cases = sum(not c.ok for c in result.cases)
    verdict = "OK" if not n_err else "INVALID"
    print(f"{verdict}: {len(result.cases)} case(s) checked, {n_err} error(s) in {bad_cases} case(s)"
          f"{'' if not result.problems else ' and the dataset structure'}, {n_warn} warning(s)", file=out)
    return 1 if n_err else 0
