"""A packed uint8 cache: each case decoded once, at the model's image size, into memory-mapped arrays.

Decoding JPGs on every epoch is what makes the reference slow. An entry holds
``visual.npy`` (uint8 [3, T, S, S]), ``tactile.npy`` (uint8 [3, N, 4, 4]) -- channel-first, the
layout of the model input, so a window is a contiguous slice per channel --, both time lists and
``meta.json`` with a fingerprint of the source files (names, sizes, mtimes): an entry whose
fingerprint no longer matches is rebuilt. Entries are written to a temporary folder and renamed,
so a killed build never leaves an entry that looks complete.
"""

from __future__ import annotations

import hashlib
import fcntl
import json
import os
from pathlib import Path

import numpy as np

from graspstate import atomic
from graspstate.data.layout import TACTILE_DIR, VISUAL_DIR, CaseRef, DataFormatError, case_csv_path
from graspstate.data.sources import JpgCase, load_tactile_forces
from graspstate.data.validate import BrokenCaseError, Problem, uses_csv

CACHE_VERSION = 2
_ARRAYS = ("visual", "tactile", "visual_times", "tactile_times")


def source_fingerprint(ref: CaseRef, tactile_csv: os.PathLike | str | None = None) -> str:
    """A hash of the names, sizes and mtimes of every file the case is read from."""
    h = hashlib.sha1()
    folders = [ref.path / VISUAL_DIR]
    files = [case_csv_path(ref.path, tactile_csv)] if uses_csv(ref.path, tactile_csv) else []
    if not files:
        folders.append(ref.path / TACTILE_DIR)
    for folder in folders:
        h.update(f"[{folder.name}]".encode())
        if folder.is_dir():
            with os.scandir(folder) as it:
                entries = sorted((e.name, e.stat()) for e in it if e.is_file())
            for name, st in entries:
                h.update(f"{name}:{st.st_size}:{st.st_mtime_ns};".encode())
    for f in files:
        st = f.stat() if f.exists() else None
        h.update(f"[csv]{f}:{st.st_size if st else -1}:{st.st_mtime_ns if st else -1}".encode())
    return h.hexdigest()


def entry_dir(cache_dir: os.PathLike | str, ref: CaseRef, image_size: int, tactile_csv=None) -> Path:
    """The cache folder of one case at one image size (readable name + hash of the source path)."""
    source = f"{ref.path.resolve()}|{image_size}|{Path(tactile_csv).resolve() if tactile_csv else ''}"
    digest = hashlib.sha1(source.encode()).hexdigest()[:12]
    return Path(cache_dir) / f"{ref.object}__{ref.folder}__{image_size}__{digest}"


def _read_meta(entry: Path) -> dict | None:
    try:
        return json.loads((entry / "meta.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _decode(ref: CaseRef, image_size: int, tactile_csv) -> dict[str, np.ndarray | bool]:
    """Decode every frame of a checked case; a frame that fails to decode makes the case broken."""
    case = JpgCase(ref, image_size, tactile_csv)
    try:
        visual, tactile = case.all_frames()
    except DataFormatError as exc:
        raise BrokenCaseError([Problem(exc.path, exc.problem)]) from exc
    return {"visual": visual, "tactile": tactile, "visual_times": case.visual_times,
            "tactile_times": case.tactile_times, "nominal_times": case.nominal_times}


def build_entry(entry: Path, ref: CaseRef, image_size: int, tactile_csv, fingerprint: str) -> None:
    """Decode the case and write its entry atomically (temporary folder, then rename)."""
    arrays = _decode(ref, image_size, tactile_csv)
    entry.parent.mkdir(parents=True, exist_ok=True)
    meta = {"version": CACHE_VERSION, "fingerprint": fingerprint, "source": str(ref.path),
            "image_size": image_size, "nominal_times": bool(arrays["nominal_times"])}

    def fill(tmp: Path) -> None:
        for name in _ARRAYS:
            np.save(tmp / f"{name}.npy", arrays[name])
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2))

    # A stale entry is swapped out in one step; when another process built the same case at the same
    # time, either build is fine (same fingerprint), and the later swap simply wins.
    atomic.write_dir(entry, fill)


def _fresh(meta: dict | None, fingerprint: str) -> bool:
    return bool(meta) and meta.get("version") == CACHE_VERSION and meta.get("fingerprint") == fingerprint


class CachedCase:
    """A case served from its cache entry: arrays memory-mapped on first use, sliced per window."""

    def __init__(self, ref: CaseRef, entry: Path, nominal: bool):
        self.ref, self.entry, self.nominal_times = ref, entry, nominal
        self.visual_times = np.load(entry / "visual_times.npy")
        self.tactile_times = np.load(entry / "tactile_times.npy")
        self._maps: dict[str, np.ndarray] = {}

    def _array(self, name: str) -> np.ndarray:
        arr = self._maps.get(name)
        if arr is None:
            arr = self._maps[name] = np.load(self.entry / f"{name}.npy", mmap_mode="r")
        return arr

    def visual(self, idx: np.ndarray) -> np.ndarray:
        return self._array("visual")[:, idx]

    def tactile(self, idx: np.ndarray) -> np.ndarray:
        return self._array("tactile")[:, idx]

    def all_frames(self) -> tuple[np.ndarray, np.ndarray]:
        return self._array("visual"), self._array("tactile")

    def tactile_forces(self) -> np.ndarray:
        forces = self._maps.get("tactile_forces")
        if forces is None:
            forces = self._maps["tactile_forces"] = load_tactile_forces(self.ref, len(self.tactile_times))
        return forces

    def __getstate__(self) -> dict:  # DataLoader workers re-open their own maps
        state = dict(self.__dict__)
        state["_maps"] = {}
        return state


def open_cached(
    ref: CaseRef, cache_dir: os.PathLike | str, image_size: int, tactile_csv: os.PathLike | str | None = None
) -> tuple[CachedCase, bool]:
    """The case's cache entry, (re)built when missing or stale; returns ``(case, was_built)``.

    Raises ``BrokenCaseError`` (the message ``graspstate validate`` prints) for a broken case.
    """
    entry = entry_dir(cache_dir, ref, image_size, tactile_csv)
    fingerprint = source_fingerprint(ref, tactile_csv)
    meta = _read_meta(entry)
    built = False
    if not _fresh(meta, fingerprint):
        # one builder per entry across processes (DDP ranks, loader workers): lock, then re-check
        entry.parent.mkdir(parents=True, exist_ok=True)
        with open(entry.parent / f".{entry.name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            meta = _read_meta(entry)
            if not _fresh(meta, fingerprint):
                build_entry(entry, ref, image_size, tactile_csv, fingerprint)
                meta, built = _read_meta(entry), True
    return CachedCase(ref, entry, bool(meta["nominal_times"])), built
