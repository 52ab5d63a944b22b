"""The GSA on-disk layout: case names, reading and (atomic) writing of cases.

One format feeds everything (DESIGN.md §2)::

    <root>/<object>/<width>_<force>_<label>/visual/0.jpg ... visual_time_list.npy
    <root>/<object>/<width>_<force>_<label>/tactile/0.jpg ... tactile_time_list.npy

Tactile JPGs are 4x4 RGB images with R, G, B = x, y, z of the XELA pad. The simulator and the
converters write through :func:`write_case`, the loaders read through :func:`read_case`.
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from graspstate import atomic
from graspstate.domain import CAMERA_HZ as NOMINAL_VISUAL_HZ
from graspstate.domain import LABELS, TAXEL_GRID
from graspstate.domain import TACTILE_HZ as NOMINAL_TACTILE_HZ
from graspstate.errors import UserError

VISUAL_DIR, TACTILE_DIR = "visual", "tactile"
VISUAL_TIMES, TACTILE_TIMES = "visual_time_list.npy", "tactile_time_list.npy"
CSV_DIR = "tactile_raw"  # raw-tactile CSV variant: <case>/tactile_raw/<case>.csv
NOMINAL_TACTILE_PHASE = 0.5  # nominal tactile stamps sit half a period after the camera's

_CASE_RE = re.compile(r"^(?P<width>\d+(?:\.\d{1,2})?)_(?P<force>\d+)_(?P<label>\d+)$")


class DataFormatError(UserError):
    """A file or folder does not follow the GSA layout; the message names the path and the problem."""

    def __init__(self, path: os.PathLike | str, problem: str):
        super().__init__(Path(path), problem)
        self.path = Path(path)


@dataclass(frozen=True, order=True)
class CaseName:
    """A parsed ``<width>_<force>_<label>`` case folder name (width in mm, force in N)."""

    width: float
    force: int
    label: int

    @classmethod
    def parse(cls, text: str, path: os.PathLike | str | None = None) -> "CaseName":
        m = _CASE_RE.match(text)
        where = path if path is not None else text
        if not m:
            raise DataFormatError(
                where,
                f"malformed case name {text!r}: expected <width>_<force>_<label>, e.g. '10.3_3_1' "
                "(width in mm with 0-2 decimals, integer force in N, label 0/1/2)",
            )
        label = int(m["label"])
        if label not in range(len(LABELS)):
            raise DataFormatError(
                where, f"unknown label {label} in case name {text!r}: expected 0 (sliding), "
                "1 (appropriate) or 2 (excessive)"
            )
        return cls(float(m["width"]), int(m["force"]), label)

    def __str__(self) -> str:
        return f"{format_width(self.width)}_{self.force}_{self.label}"

    @property
    def label_name(self) -> str:
        return LABELS[self.label]


def format_width(width: float) -> str:
    """Width with at most two decimals and no trailing zeros: 10.3, 32.05, 11."""
    text = f"{round(float(width), 2):.2f}".rstrip("0").rstrip(".")
    return text or "0"


@dataclass
class CaseRecording:
    """One grasp trial in memory: uint8 frames and float64 time stamps (epoch ms in real data)."""

    visual: np.ndarray  # [T, H, W, 3] uint8
    visual_times: np.ndarray  # [T] float64
    tactile: np.ndarray  # [N, 4, 4, 3] uint8
    tactile_times: np.ndarray  # [N] float64
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # extra .npy files (sim ground truth)
    nominal_times: bool = False  # True when time stamps were absent and nominal rates were used

    def __post_init__(self) -> None:
        v, t = np.asarray(self.visual), np.asarray(self.tactile)
        if v.ndim != 4 or v.shape[-1] != 3:
            raise ValueError(f"visual frames must be [T, H, W, 3], got {v.shape}")
        if t.ndim != 4 or t.shape[1:] != (*TAXEL_GRID, 3):
            raise ValueError(f"tactile frames must be [N, 4, 4, 3], got {t.shape}")
        if len(self.visual_times) != len(v):
            raise ValueError(f"{len(v)} visual frames but {len(self.visual_times)} visual time stamps")
        if len(self.tactile_times) != len(t):
            raise ValueError(f"{len(t)} tactile frames but {len(self.tactile_times)} tactile time stamps")


@dataclass(frozen=True)
class CaseRef:
    """Where a case lives: ``root/object/name``."""

    root: Path
    object: str
    name: CaseName
    folder: str  # the folder name as found on disk (e.g. '11' vs '11.0' stays as it was)

    @property
    def path(self) -> Path:
        return self.root / self.object / self.folder

    @property
    def label(self) -> int:
        return self.name.label

    @property
    def key(self) -> str:
        return f"{self.object}/{self.folder}"


def list_cases(
    root: os.PathLike | str, objects: list[str] | None = None, *, bad_names: list | None = None
) -> list[CaseRef]:
    """All cases under ``root`` (sorted), optionally only of the named objects.

    Folders whose names are not case names raise :class:`DataFormatError`, or are appended (as
    that error) to ``bad_names`` when a list is given, so a loader can skip them and count them.
    Hidden folders and in-progress temporary folders (``.tmp-*``) are ignored.
    """
    root = Path(root)
    if not root.is_dir():
        raise DataFormatError(root, "dataset root does not exist or is not a folder")
    refs = []
    for obj in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if objects is not None and obj.name not in objects:
            continue
        for case in sorted(c for c in obj.iterdir() if c.is_dir() and not c.name.startswith(".")):
            try:
                name = CaseName.parse(case.name, case)
            except DataFormatError as exc:
                if bad_names is None:
                    raise
                bad_names.append(exc)
                continue
            refs.append(CaseRef(root, obj.name, name, case.name))
    if objects is not None:
        missing = sorted(set(objects) - {r.object for r in refs})
        if missing:
            raise DataFormatError(root, f"no cases for object(s) {missing}")
    return refs


def frame_files(folder: Path) -> list[Path]:
    """The ``<n>.jpg`` files of a modality folder, in frame order; raises on gaps."""
    numbered = []
    for p in folder.iterdir():
        if p.suffix.lower() != ".jpg":
            continue
        if p.suffix != ".jpg":  # on a case-sensitive disk "10.JPG" is not "10.jpg": refuse, never skip
            raise DataFormatError(p, "frame file extension must be lower-case .jpg (<n>.jpg)")
        if not p.stem.isdigit():
            raise DataFormatError(p, "frame file name is not a frame number (<n>.jpg)")
        numbered.append((int(p.stem), p))
    numbered.sort()
    for expected, (n, p) in enumerate(numbered):
        if n != expected:
            raise DataFormatError(folder, f"frame numbers are not consecutive from 0: expected {expected}.jpg, found {n}.jpg")
    return [p for _, p in numbered]


def read_image(path: Path, size: tuple[int, int] | None = None) -> np.ndarray:
    """An RGB JPG as uint8 [H, W, 3]; ``size`` = (H, W) checks its shape."""
    try:
        with Image.open(path) as im:
            problem = colour_problem(im.mode)
            arr = None if problem else np.asarray(im.convert("RGB"))
    except (OSError, SyntaxError) as exc:
        raise DataFormatError(path, f"unreadable image ({exc})") from exc
    if problem:
        raise DataFormatError(path, problem)
    if size is not None and arr.shape[:2] != tuple(size):
        raise DataFormatError(path, f"image is {arr.shape[1]}x{arr.shape[0]}, expected {size[1]}x{size[0]}")
    return arr


GRAYSCALE_MODES = ("1", "L", "LA", "I", "I;16", "F", "La")


def colour_problem(mode: str) -> str | None:
    """Frames are RGB colour; a grayscale JPG would be silently tripled into three equal channels."""
    if mode in GRAYSCALE_MODES:
        return f"image is grayscale (mode {mode}), expected an RGB colour image"
    return None


def nominal_times(count: int, hz: float, phase: float = 0.0) -> np.ndarray:
    """Time stamps (ms) at a nominal rate, ``phase`` periods after 0.

    Tactile nominal stamps use phase 0.5 so that they never coincide with camera stamps: the
    window rule takes tactile frames *strictly* between camera frames, and coinciding stamps would
    leave every window one tactile frame short.
    """
    return (np.arange(count, dtype=np.float64) + phase) * (1000.0 / hz)


def case_time_stamps(
    visual_times: np.ndarray | None, n_visual: int, tactile_times: np.ndarray | None, n_tactile: int
) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(visual_times, tactile_times, nominal)``: the recorded stamps, or nominal 30/60 Hz ones.

    When either time list is absent BOTH modalities get nominal stamps: a nominal clock starting
    at 0 cannot be aligned with a recorded epoch-ms clock.
    """
    if visual_times is not None and tactile_times is not None:
        return visual_times, tactile_times, False
    return (nominal_times(n_visual, NOMINAL_VISUAL_HZ),
            nominal_times(n_tactile, NOMINAL_TACTILE_HZ, NOMINAL_TACTILE_PHASE), True)


def _read_times(path: Path, count: int) -> np.ndarray | None:
    """The time list beside the frames; None when absent (the caller falls back to nominal rates)."""
    if not path.exists():
        return None
    try:
        times = np.asarray(np.load(path, allow_pickle=False), dtype=np.float64).reshape(-1)
    except (ValueError, OSError) as exc:
        raise DataFormatError(path, f"unreadable time list ({exc})") from exc
    problem = times_problem(times, count)
    if problem:
        raise DataFormatError(path, problem)
    return times


def times_problem(times: np.ndarray, count: int) -> str | None:
    """What is wrong with a time list for ``count`` frames (None when fine); shared with validation."""
    if len(times) != count:
        return f"{len(times)} time stamps but {count} frames in the folder (expected one per frame)"
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        return (f"time stamp {int(bad[0])} is {times[bad[0]]} (expected finite numbers; "
                f"{bad.size} non-finite in all)")
    if count > 1 and not np.all(np.diff(times) > 0):
        i = int(np.argmax(np.diff(times) <= 0))
        return f"time stamps are not strictly increasing (index {i}: {times[i]} -> {times[i + 1]})"
    return None


def _read_modality(folder: Path, times_name: str, size: tuple[int, int] | None):
    if not folder.is_dir():
        raise DataFormatError(folder, "missing modality folder")
    files = frame_files(folder)
    if not files:
        raise DataFormatError(folder, "no frames (<n>.jpg) in the folder")
    first = read_image(files[0], size)
    frames = np.empty((len(files), *first.shape), dtype=np.uint8)
    frames[0] = first
    for i, p in enumerate(files[1:], start=1):
        frames[i] = read_image(p, first.shape[:2])
    return frames, _read_times(folder / times_name, len(files))


def read_case(path: os.PathLike | str, tactile_csv: os.PathLike | str | None = None) -> CaseRecording:
    """Read one case folder. ``tactile_csv`` replaces the tactile JPGs by a raw-tactile CSV."""
    path = Path(path)
    visual, vt = _read_modality(path / VISUAL_DIR, VISUAL_TIMES, None)
    if tactile_csv is not None:
        raw = read_tactile_csv(tactile_csv)
        tactile, tt = raw.frames_uint8(), raw.times
    else:
        tactile, tt = _read_modality(path / TACTILE_DIR, TACTILE_TIMES, TAXEL_GRID)
    vt, tt, nominal = case_time_stamps(vt, len(visual), tt, len(tactile))
    extras = {}
    for p in sorted(path.glob("*.npy")):
        extras[p.stem] = np.load(p, allow_pickle=False)
    return CaseRecording(visual, vt, tactile, tt, extras, nominal_times=nominal)


def write_image(path: Path, frame: np.ndarray, quality: int = 95) -> None:
    """Save an RGB frame as JPEG at ``quality`` with 4:2:0 chroma, tactile frames included.

    The real GSA tactile JPGs are 4:2:0 too (measured by ``graspstate fit-sensor``: after decoding,
    Cb and Cr vary little inside each 2x2 block of taxels, ~0.12 of their variance against 0.49 for
    luma): y and z are averaged over 2x2 taxels and leak into each other, and the simulated pad
    must carry the same artefacts to look like the real one."""
    frame = np.ascontiguousarray(frame, dtype=np.uint8)
    Image.fromarray(frame, "RGB").save(path, "JPEG", quality=quality, subsampling=2)


def encode_jpeg(frame: np.ndarray, quality: int = 95) -> bytes:
    """The frame's JPEG bytes as the dataset stores them (:func:`write_image`)."""
    buf = io.BytesIO()
    write_image(buf, frame, quality=quality)
    return buf.getvalue()


def jpeg_roundtrip(frame: np.ndarray, quality: int | None) -> np.ndarray:
    """The frame as the dataset stores it: through :func:`write_image`'s JPEG and back (None: as is)."""
    if quality is None:
        return frame
    with Image.open(io.BytesIO(encode_jpeg(frame, quality))) as im:
        return np.asarray(im.convert("RGB"))


def write_case(
    root: os.PathLike | str,
    object_name: str,
    case: CaseName | str,
    recording: CaseRecording,
    *,
    overwrite: bool = False,
) -> Path:
    """Write a case atomically: into ``<object>/.tmp-<case>-*`` first, then renamed into place.

    A killed writer leaves only a hidden temporary folder (ignored by readers), never a half case
    under the real name. Extras are written as ``<name>.npy`` beside ``visual/`` and ``tactile/``.
    """
    name = case if isinstance(case, CaseName) else CaseName.parse(case)
    obj_dir = Path(root) / object_name
    obj_dir.mkdir(parents=True, exist_ok=True)
    final = obj_dir / str(name)
    if final.exists() and not overwrite:
        raise FileExistsError(f"{final}: case already exists (pass overwrite=True to replace it)")
    with atomic.temp_dir(final, replace=overwrite) as tmp:
        for sub, frames, times, times_name in (
            (VISUAL_DIR, recording.visual, recording.visual_times, VISUAL_TIMES),
            (TACTILE_DIR, recording.tactile, recording.tactile_times, TACTILE_TIMES),
        ):
            d = tmp / sub
            d.mkdir()
            for i, frame in enumerate(frames):
                write_image(d / f"{i}.jpg", frame)
            np.save(d / times_name, np.asarray(times, dtype=np.float64))
        for key, arr in recording.extras.items():
            np.save(tmp / f"{key}.npy", np.asarray(arr))
    return final


# ---------------------------------------------------------------- raw-tactile CSV variant


def case_csv_path(case_dir: os.PathLike | str, csv_root: os.PathLike | str | None = None) -> Path:
    """Where a case's raw-tactile CSV lives: ``<csv_root or root>/<object>/<case>/tactile_raw/<case>.csv``.

    ``csv_root`` is the root of a separate CSV-variant tree; None means inside the case folder.
    """
    case_dir = Path(case_dir)
    base = case_dir if csv_root is None else Path(csv_root) / case_dir.parent.name / case_dir.name
    return base / CSV_DIR / f"{case_dir.name}.csv"

CSV_META_COLUMNS = ("object", "case", "width", "force", "label", "frame_idx", "time_sec")
CSV_TAXEL_COLUMNS = tuple(f"{axis}_t{i:02d}" for axis in "xyz" for i in range(16))


@dataclass
class TactileCSV:
    """A raw-tactile CSV: values in [0, 1] (tactile JPG pixel / 255), times in epoch ms."""

    object: str
    case: CaseName
    times: np.ndarray  # [N] float64, epoch milliseconds (the column is misnamed time_sec)
    values: np.ndarray  # [N, 4, 4, 3] float32, axes x, y, z; taxels row by row

    def frames_uint8(self) -> np.ndarray:
        return np.clip(np.rint(self.values * 255.0), 0, 255).astype(np.uint8)


def read_tactile_csv(path: os.PathLike | str) -> TactileCSV:
    """Read the raw-tactile CSV variant (DESIGN.md §2): one file per case."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataFormatError(path, f"cannot read ({exc})") from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise DataFormatError(path, f"not UTF-8 text: byte {data[exc.start]:#04x} on line {line} "
                                    f"(offset {exc.start}); save the CSV as UTF-8") from None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise DataFormatError(path, "empty CSV")
    header = [h.strip() for h in lines[0].split(",")]
    expected = list(CSV_META_COLUMNS + CSV_TAXEL_COLUMNS)
    missing = [c for c in expected if c not in header]
    if missing:
        raise DataFormatError(path, f"missing column(s) {missing[:6]}{'...' if len(missing) > 6 else ''}")
    col = {name: i for i, name in enumerate(header)}
    rows = [ln.split(",") for ln in lines[1:]]
    if not rows:
        raise DataFormatError(path, "CSV has a header but no rows")
    for r, row in enumerate(rows, start=2):
        if len(row) != len(header):
            raise DataFormatError(path, f"line {r}: {len(row)} fields, expected {len(header)}")
    first = rows[0]
    case = CaseName.parse(first[col["case"]].strip(), path)
    try:
        frame_idx = np.array([int(row[col["frame_idx"]]) for row in rows])
        times = np.array([float(row[col["time_sec"]]) for row in rows], dtype=np.float64)
        taxels = np.array([[float(row[col[c]]) for c in CSV_TAXEL_COLUMNS] for row in rows], dtype=np.float32)
    except ValueError as exc:
        raise DataFormatError(path, f"non-numeric value ({exc})") from exc
    for name, values in (("time_sec", times[:, None]), ("taxel", taxels)):
        bad = np.argwhere(~np.isfinite(values))
        if bad.size:
            r, c = (int(v) for v in bad[0])
            column = "time_sec" if name == "time_sec" else CSV_TAXEL_COLUMNS[c]
            raise DataFormatError(path, f"line {r + 2}, column {column}: {values[r, c]} (expected a finite "
                                        f"number; {len(bad)} such cell(s))")
    if not np.array_equal(frame_idx, np.arange(len(rows))):
        raise DataFormatError(path, "frame_idx is not 0, 1, 2, ... in row order")
    if len(times) > 1 and not np.all(np.diff(times) > 0):
        raise DataFormatError(path, "time_sec is not strictly increasing")
    if taxels.min() < 0 or taxels.max() > 1:
        raise DataFormatError(path, f"taxel values outside [0, 1] (min {taxels.min()}, max {taxels.max()})")
    # columns are x_t00..x_t15, y_..., z_...: [N, 3, 16] -> [N, 4, 4, 3]
    values = taxels.reshape(len(rows), 3, *TAXEL_GRID).transpose(0, 2, 3, 1).copy()
    return TactileCSV(first[col["object"]].strip(), case, times, values)


def write_tactile_csv(path: os.PathLike | str, object_name: str, case: CaseName | str, times: np.ndarray,
                      frames: np.ndarray) -> Path:
    """Write a raw-tactile CSV (the public fork's layout, CRLF line ends): ``frames`` uint8
    [N, 4, 4, 3] pixels, ``times`` epoch ms; via a temporary name, then renamed into place."""
    from graspstate.data.jsonio import write_text

    name = case if isinstance(case, CaseName) else CaseName.parse(str(case))
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[1:] != (*TAXEL_GRID, 3) or len(frames) != len(times):
        raise ValueError(f"{path}: expected frames [N, 4, 4, 3] with one time stamp each, got {frames.shape}, {len(times)}")
    values = (frames.astype(np.float32) / np.float32(255.0)).transpose(0, 3, 1, 2).reshape(len(frames), -1)
    lines = [",".join(CSV_META_COLUMNS + CSV_TAXEL_COLUMNS)]
    for i, (t, row) in enumerate(zip(np.asarray(times, np.float64), values)):
        meta = [object_name, str(name), format_width(name.width), str(name.force), str(name.label), str(i), repr(float(t))]
        lines.append(",".join(meta + [repr(float(v)) for v in row]))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # newline="" is not available through write_text: write CRLF explicitly
    return write_text(path, "\r\n".join(lines) + "\r\n")
