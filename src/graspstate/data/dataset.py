"""The PyTorch dataset of multirate windows: ``(visual f32[3,m,H,W], tactile f32[3,2m,4,4], label)``.

Frames come from the JPGs (decoded per access, the reference's way) or, with ``cache_dir``, from
the packed uint8 cache. Broken cases are refused with the message ``graspstate validate`` prints,
or skipped and counted with ``skip_broken=True``; windows without enough tactile frames are
skipped and counted (never padded).
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Protocol

import numpy as np
import torch
from torch.utils.data import Dataset, Subset
from tqdm import tqdm

from graspstate.checks import check_number_fields
from graspstate.data.cache import open_cached
from graspstate.data.layout import DataFormatError, list_cases
from graspstate.data.normalize import ChannelStats, compute_stats
from graspstate.data.sources import CaseSource, CsvCase, JpgCase, channel_first, is_tactile_only
from graspstate.data.splits import Split
from graspstate.data.validate import check_case
from graspstate.data.windows import WindowSpec, case_windows, resolve_offset, with_reference


@dataclass
class LoadReport:
    """What loading skipped or assumed, so nothing is dropped silently."""

    cases: int = 0
    windows: int = 0
    skipped_cases: list[tuple[str, str]] = field(default_factory=list)  # (case path, why)
    skipped_windows: int = 0  # windows with too few tactile frames
    skipped_empty_windows: int = 0  # of those, windows without any tactile frame in their time span
    short_cases: list[str] = field(default_factory=list)  # too few camera frames for one window
    nominal_time_cases: list[str] = field(default_factory=list)  # time lists absent: 30/60 Hz assumed
    built_cache_entries: int = 0

    def summary(self) -> str:
        parts = [f"{self.cases} case(s), {self.windows} window(s)",
                 f"{len(self.skipped_cases)} broken case(s) skipped",
                 f"{self.skipped_windows} window(s) skipped for too few tactile frames"]
        if self.nominal_time_cases:
            parts.append(f"{len(self.nominal_time_cases)} case(s) without time lists (nominal 30/60 Hz used)")
        return ", ".join(parts)

    def dropped(self) -> list[str]:
        """One line per alignment rule that dropped windows here (empty when none did)."""
        lines = []
        partial = self.skipped_windows - self.skipped_empty_windows
        if self.skipped_empty_windows:
            lines.append(f"{self.skipped_empty_windows} window(s) with no tactile frame in their time span "
                         "(tactile clock in other units or offset, or a tactile gap longer than a window)")
        if partial:
            lines.append(f"{partial} window(s) with fewer tactile frames than the 2m a window needs "
                         "(tactile gaps or a low tactile rate)")
        if self.short_cases:
            lines.append(f"{len(self.short_cases)} case(s) too short for one window (fewer camera frames than "
                         f"m*s + 1 after the start offset; e.g. {self.short_cases[0]})")
        if self.skipped_cases:
            lines.append(f"{len(self.skipped_cases)} broken case(s) skipped (e.g. {self.skipped_cases[0][1]})")
        return lines


def to_tensor(frames: np.ndarray, scale: np.ndarray, bias: np.ndarray) -> torch.Tensor:
    """Channel-first uint8 ``[3, k, H, W]`` → normalised float32 tensor of the same shape."""
    x = frames.astype(np.float32)
    x *= scale[:, None, None, None]
    x += bias[:, None, None, None]
    return torch.from_numpy(x)


class GSAWindowDataset(Dataset):
    """Windows of every case of ``objects`` (all objects when None) under ``root``.

    ``start_offsets`` (int or ``{object: frames}``) skips each object's approach phase.
    ``tactile_csv`` is the root of a raw-tactile CSV tree to use instead of the tactile JPGs.
    ``stats`` normalises per channel (None: values stay in [0, 1]).

    A tree of raw-tactile CSV cases without a camera stream (the public fork's layout) loads as a
    tactile-only dataset (``tactile_only``): visual tensors are empty ``[3, m, 0, 0]`` and windows
    lie on the tactile clock (``windows.tactile_clock``). A tree mixing such cases with camera
    cases is refused, naming one of each.
    """

    def __init__(
        self,
        root: os.PathLike | str,
        objects: list[str] | tuple[str, ...] | None = None,
        spec: WindowSpec = WindowSpec(),
        image_size: int = 112,
        stats: ChannelStats | None = None,
        *,
        start_offsets: int | Mapping[str, int] | None = None,
        skip_broken: bool = False,
        tactile_csv: os.PathLike | str | None = None,
        cache_dir: os.PathLike | str | None = None,
        progress: bool = True,
        load_visual: bool = True,
        verify: bool = False,
    ):
        if not isinstance(image_size, int) or image_size < 1:
            raise ValueError(f"image_size must be a positive integer, got {image_size!r}")
        self.root, self.spec, self.image_size, self.verify = Path(root), spec, image_size, verify
        self.load_visual = bool(load_visual)  # False: empty visual tensors (a tactile-only model)
        self.report = LoadReport()
        bad_names: list[DataFormatError] = []
        refs = list_cases(root, list(objects) if objects is not None else None, bad_names=bad_names)
        for exc in bad_names:
            if not skip_broken:
                raise exc
            self.report.skipped_cases.append((str(exc.path), str(exc)))
        self.sources: list[CaseSource] = []
        self.tactile_only = bool(refs) and is_tactile_only(refs[0]) and tactile_csv is None
        if tactile_csv is None:
            kinds = {ref.key: is_tactile_only(ref) for ref in refs}
            if len(set(kinds.values())) > 1:
                camera = next(k for k, v in kinds.items() if not v)
                csv_only = next(k for k, v in kinds.items() if v)
                raise DataFormatError(self.root, f"mixes camera cases (e.g. {camera}) with CSV-only cases without "
                                      f"visual/ (e.g. {csv_only}); keep tactile-only recordings in a tree of their own")
        case_of, vidx, tidx, labels = [], [], [], []
        for ref in tqdm(refs, desc="loading cases", unit="case", disable=not progress or len(refs) < 20):
            try:
                source = self._open(ref, tactile_csv, cache_dir)
            except DataFormatError as exc:
                if not skip_broken:
                    raise
                self.report.skipped_cases.append((str(ref.path), str(exc)))
                continue
            offset = resolve_offset(start_offsets, ref.object)
            found = case_windows(source.visual_times, source.tactile_times, spec, offset)
            self.report.skipped_windows += found.skipped
            self.report.skipped_empty_windows += found.skipped_empty
            if not len(found) and not found.skipped:
                self.report.short_cases.append(ref.key)
            if source.nominal_times:
                self.report.nominal_time_cases.append(ref.key)
            case_of.append(np.full(len(found), len(self.sources), dtype=np.int64))
            vidx.append(with_reference(found.visual, offset) if spec.reference else found.visual)
            tidx.append(found.tactile)
            labels.append(np.full(len(found), ref.label, dtype=np.int64))
            self.sources.append(source)
        m = spec.length
        self.window_case = np.concatenate(case_of) if case_of else np.zeros(0, np.int64)
        self._vidx = np.concatenate(vidx) if vidx else np.zeros((0, spec.visual_length), np.int64)
        self._tidx = np.concatenate(tidx) if tidx else np.zeros((0, 2 * m), np.int64)
        self.labels = np.concatenate(labels) if labels else np.zeros(0, np.int64)
        self.report.cases, self.report.windows = len(self.sources), len(self.labels)
        if self.report.nominal_time_cases:
            warnings.warn(f"{root}: {len(self.report.nominal_time_cases)} case(s) have no time lists; "
                          "nominal 30 Hz camera / 60 Hz tactile time stamps are used", stacklevel=2)
        self.set_stats(stats)

    def _open(self, ref, tactile_csv, cache_dir) -> CaseSource:
        if self.tactile_only:
            return CsvCase(ref)
        if cache_dir is None:
            if self.verify:  # decode every frame now, not at the first epoch (or the final test)
                check_case(ref.path, decode=True, tactile_csv=tactile_csv, require_visual=True).raise_if_broken()
            return JpgCase(ref, self.image_size, tactile_csv)
        source, built = open_cached(ref, cache_dir, self.image_size, tactile_csv)
        self.report.built_cache_entries += built
        return source

    def set_stats(self, stats: ChannelStats | None) -> None:
        """Normalise with ``stats`` from now on (None: plain [0, 1] values)."""
        self.stats = stats
        s = stats or ChannelStats.identity()
        self._visual_affine = s.affine("visual")
        self._stats_or_identity = s

    def __len__(self) -> int:
        return len(self.labels)

    def __getitem__(self, k: int) -> tuple[torch.Tensor, torch.Tensor, int]:
        if not -len(self) <= k < len(self):
            raise IndexError(f"window {k} out of range for {len(self)} windows")
        source = self.sources[self.window_case[k]]
        if self.load_visual:
            visual = to_tensor(source.visual(self._vidx[k]), *self._visual_affine)
        else:
            visual = torch.zeros((3, self.spec.visual_length, 0, 0))
        tactile = torch.from_numpy(self._stats_or_identity.tactile_window(source.tactile(self._tidx[k])))
        return visual, tactile, int(self.labels[k])

    def redrawn_tactile(self, k: int, redraw: "TactileRedraw", rng: np.random.Generator) -> torch.Tensor:
        """Window ``k``'s tactile tensor with its frames encoded again by ``redraw`` from the case's
        true taxel forces (a generated case's ``tactile_forces.npy``), normalised as ``self[k]``'s."""
        source = self.sources[self.window_case[k]]
        forces_of = getattr(source, "tactile_forces", None)
        if forces_of is None:
            raise DataFormatError(source.ref.path, "a tactile-only CSV case has no true taxel forces to redraw from")
        idx = self._tidx[k]
        lo, hi = max(0, int(idx.min()) - redraw.history_frames), int(idx.max()) + 1
        frames = redraw.render(forces_of()[lo:hi], source.tactile_times[lo:hi], rng, keep=idx - lo)
        return torch.from_numpy(self._stats_or_identity.tactile_window(channel_first(frames)))

    @property
    def case_keys(self) -> list[str]:
        """``object/case`` of each loaded case; ``window_case`` indexes into it."""
        return [s.ref.key for s in self.sources]

    @property
    def window_start(self) -> np.ndarray:
        """Visual index of each window's first frame."""
        return self._vidx[:, int(self.spec.reference)].copy()

    def class_counts(self) -> np.ndarray:
        """Windows per label (sliding, appropriate, excessive)."""
        return np.bincount(self.labels, minlength=3)

    def compute_stats(self) -> ChannelStats:
        """Per-channel statistics over every frame of the loaded cases (call on the training split)."""
        if not self.sources:
            raise ValueError(f"{self.root}: no cases loaded, cannot compute normalisation statistics")
        return compute_stats(source.all_frames() for source in self.sources)


@dataclass(frozen=True)
class VisualAugment:
    """Training-time jitter of a window's visual frames, the same for every frame of the window.

    Simulated objects differ in their checker colours, and with few training objects a visual
    model keys on those colours instead of on the squeeze (shape) and the slip (motion). The jitter
    acts on normalised frames: each colour channel is scaled by ``1 +- contrast`` and shifted by
    ``+- brightness`` standard deviations, the channels are permuted with probability
    ``channel_shuffle``, and the frames are shifted by up to ``shift`` of the image size (edge
    pixels repeated). ``rotate`` (a share of 90 degrees) and ``zoom`` (a share of the scale) turn
    and scale the frames about their centre, as a camera rolled or moved nearer would see them
    (off by default; the view-shift study's stand-in for more camera poses than were simulated).
    One draw per window: the motion between frames, the tactile frames (left untouched) and the
    label stay consistent. Applied only to the training split.
    """

    brightness: float = 0.6
    contrast: float = 0.5
    channel_shuffle: float = 0.8
    shift: float = 0.1
    rotate: float = 0.0
    zoom: float = 0.0

    def __post_init__(self) -> None:
        check_number_fields(self, low=0.0, high=1.0)

    def apply(self, visual: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
        """``visual`` [3, m, H, W] (normalised) -> the jittered window (a new tensor)."""
        x = visual.numpy()
        channels = x.shape[0]
        gain = rng.uniform(1 - self.contrast, 1 + self.contrast, channels).astype(np.float32)
        offset = rng.uniform(-self.brightness, self.brightness, channels).astype(np.float32)
        out = x * gain[:, None, None, None] + offset[:, None, None, None]
        if rng.random() < self.channel_shuffle:
            out = out[rng.permutation(channels)]
        max_shift = int(round(self.shift * x.shape[-1]))
        if max_shift > 0:
            dy, dx = (int(v) for v in rng.integers(-max_shift, max_shift + 1, 2))
            out = _shift_frames(out, dy, dx)
        out = torch.from_numpy(np.ascontiguousarray(out))
        if (self.rotate > 0 or self.zoom > 0) and out.numel():  # drawn last: the other draws stay as they were without it
            angle = float(rng.uniform(-self.rotate, self.rotate)) * math.pi / 2
            scale = float(rng.uniform(1 - self.zoom, 1 + self.zoom))
            out = _turn_frames(out, angle, scale)
        return out


def _turn_frames(x: torch.Tensor, angle: float, scale: float) -> torch.Tensor:
    """Rotate [C, m, H, W] frames by ``angle`` (radians, counter-clockwise) and scale them by
    ``scale`` about the centre (bilinear, edge pixels repeated outside the frame)."""
    c, m, h, w = x.shape
    cos, sin = math.cos(angle) / scale, math.sin(angle) / scale
    # affine_grid maps output to input coordinates (normalised to [-1, 1] per axis; the aspect
    # ratio corrects the rotation for non-square frames)
    theta = torch.tensor([[cos, -sin * h / w, 0.0], [sin * w / h, cos, 0.0]], dtype=x.dtype)
    frames = x.permute(1, 0, 2, 3)  # [m, C, H, W]: one batch of frames, one transform
    grid = torch.nn.functional.affine_grid(theta.expand(m, 2, 3), [m, c, h, w], align_corners=False)
    turned = torch.nn.functional.grid_sample(frames, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return turned.permute(1, 0, 2, 3).contiguous()


def _shift_frames(x: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """Shift [..., H, W] by (dy, dx) pixels (content moves down/right for positive values),
    repeating the edge pixels into the gap."""
    h, w = x.shape[-2:]
    pad = [(0, 0)] * (x.ndim - 2) + [(max(dy, 0), max(-dy, 0)), (max(dx, 0), max(-dx, 0))]
    padded = np.pad(x, pad, mode="edge")
    top, left = max(-dy, 0), max(-dx, 0)
    return padded[..., top:top + h, left:left + w]


class TactileRedraw(Protocol):
    """Re-encodes true taxel forces as tactile frames with a fresh sensor draw (``sim.sensors.PadRedraw``)."""

    share: float  # of the training windows redrawn
    history_frames: int  # frames rendered before a window, for the sensor's lag

    def render(self, forces: np.ndarray, times_ms: np.ndarray, rng: np.random.Generator,
               keep: np.ndarray | None = None) -> np.ndarray: ...  # uint8 [len(keep) or n, 4, 4, 3]


class AugmentedWindows(Dataset):
    """``base`` with training-time augmentation (for the training split only): :class:`VisualAugment`
    on each visual window and, with ``tactile``, a ``share`` of the windows' tactile frames
    re-encoded by a freshly drawn pad (:class:`TactileRedraw`; ``base`` is a
    :class:`GSAWindowDataset` of generated cases or a ``Subset`` of one).

    The draws for window ``k`` depend only on (``seed``, epoch, ``k``), so a resumed run sees the
    same augmentation and the loader's background thread never touches the global RNG; the
    tactile draw has a stream of its own, so turning it on leaves the visual draws as they were.
    The training loop calls :meth:`set_epoch` before each epoch. ``labels`` (the base's, without
    decoding) is kept for the loop's class checks.
    """

    def __init__(self, base: Dataset, augment: VisualAugment | None, seed: int, labels: np.ndarray,
                 tactile: TactileRedraw | None = None):
        self.base, self.augment, self.tactile, self.seed = base, augment, tactile, int(seed)
        self.labels = np.asarray(labels, dtype=np.int64)
        if len(self.labels) != len(base):
            raise ValueError(f"AugmentedWindows: {len(self.labels)} labels for {len(base)} windows")
        if tactile is not None and len(base) and not isinstance(windows := _window_dataset(base, 0)[0], GSAWindowDataset):
            raise TypeError(f"AugmentedWindows: a tactile redraw needs a GSAWindowDataset (or a Subset of one), "
                            f"got {type(windows).__name__}")
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, k: int) -> tuple[torch.Tensor, torch.Tensor, int]:
        visual, tactile, label = self.base[k]
        k = int(k) % len(self)
        if self.augment is not None:
            visual = self.augment.apply(visual, np.random.default_rng([self.seed, self.epoch, k]))
        if self.tactile is not None:
            rng = np.random.default_rng([self.seed, self.epoch, k, 1])
            if rng.random() < self.tactile.share:
                windows, j = _window_dataset(self.base, k)
                tactile = windows.redrawn_tactile(j, self.tactile, rng)
        return visual, tactile, label


def _window_dataset(ds: Dataset, k: int) -> tuple[Dataset, int]:
    """The dataset holding sample ``k`` of ``ds`` and its index there (through torch Subsets)."""
    while isinstance(ds, Subset):
        ds, k = ds.dataset, int(ds.indices[k])
    return ds, k


def build_datasets(
    root: os.PathLike | str,
    split: Split,
    spec: WindowSpec = WindowSpec(),
    image_size: int = 112,
    cache_dir: os.PathLike | str | None = None,
    *,
    stats: ChannelStats | None = None,
    tactile_norm: str = "global",
    **kwargs,
) -> tuple[GSAWindowDataset, GSAWindowDataset, GSAWindowDataset, ChannelStats]:
    """Train, validation and test datasets of a split, normalised with training-split statistics.

    ``stats`` given (e.g. loaded next to a checkpoint) is used as is instead of recomputing;
    otherwise the training split's, with ``tactile_norm`` (``normalize.TACTILE_NORMS``).
    Other keyword arguments (``start_offsets``, ``skip_broken``, ``tactile_csv``, ``progress``,
    ``load_visual``, ``verify``) go to every :class:`GSAWindowDataset`.
    """
    def make(objects):
        return GSAWindowDataset(root, objects, spec, image_size, cache_dir=cache_dir, **kwargs)

    train = make(split.train)
    if stats is None:
        stats = dataclasses.replace(train.compute_stats(), tactile_norm=tactile_norm)
    datasets = [train, make(split.val), make(split.test)]
    for ds in datasets:
        ds.set_stats(stats)
    return datasets[0], datasets[1], datasets[2], stats
