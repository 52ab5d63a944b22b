"""Small generated GSA-layout datasets for tests (written through ``layout.write_case``).

Each case carries a label-dependent signal in BOTH modalities, so a tiny model can learn the
label from either one: visual frames get brighter with the label and show a square that drifts
down only when sliding; tactile z (normal force) grows with the label and x (shear) ramps only
when sliding. Time stamps are epoch milliseconds at ~30 Hz (camera) and ~60 Hz (tactile) with
millisecond jitter, the tactile clock starting half a period after the camera's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspstate.data.layout import CaseName, CaseRecording, write_case

DEFAULT_OBJECTS = ("appbox", "baisui", "bingho", "cesbon", "nongf1", "songsu")
EPOCH_MS = 1564556608937.0
VISUAL_PERIOD_MS, TACTILE_PERIOD_MS = 1000.0 / 30.0, 1000.0 / 60.0

_WIDTH_BY_LABEL = {0: 49.1, 1: 10.3, 2: 20.9}
_FORCE_BY_LABEL = {0: 3, 1: 10, 2: 38}


def case_name(label: int, k: int) -> CaseName:
    """The k-th case name of a label: unique widths per label, force typical of the label."""
    return CaseName(round(_WIDTH_BY_LABEL[label] + 0.1 * k, 1), _FORCE_BY_LABEL[label], label)


def epoch_times(count: int, period_ms: float, start_ms: float, rng: np.random.Generator, jitter_ms: float) -> np.ndarray:
    """Strictly increasing epoch-ms stamps at ``period_ms`` with uniform jitter < half a period."""
    return start_ms + np.arange(count) * period_ms + rng.uniform(-jitter_ms, jitter_ms, count)


def make_recording(
    label: int, n_visual: int = 12, image_size: int = 32, seed: int = 0, n_tactile: int | None = None
) -> CaseRecording:
    """One synthetic case with the label-dependent signal described in the module docstring."""
    rng = np.random.default_rng(seed)
    n_tactile = 2 * n_visual if n_tactile is None else n_tactile
    t0 = EPOCH_MS + rng.uniform(0, 1e6)
    visual_times = epoch_times(n_visual, VISUAL_PERIOD_MS, t0, rng, 1.0)
    tactile_times = epoch_times(n_tactile, TACTILE_PERIOD_MS, t0 + TACTILE_PERIOD_MS / 2, rng, 0.5)

    s = image_size
    visual = rng.normal(50 + 70 * label, 12, size=(n_visual, s, s, 3))
    side = max(s // 4, 1)
    for t in range(n_visual):
        drift = (t * s // (2 * n_visual)) if label == 0 else 0
        top = min(s // 4 + drift, s - side)
        visual[t, top : top + side, s // 3 : s // 3 + side, label] = 250
    tactile = rng.normal(0, 6, size=(n_tactile, 4, 4, 3))
    tactile[..., 0] += 100 + (np.linspace(0, 90, n_tactile)[:, None, None] if label == 0 else 0)
    tactile[..., 1] += 110
    tactile[..., 2] += 40 + 80 * label
    return CaseRecording(
        visual=np.clip(visual, 0, 255).astype(np.uint8),
        visual_times=visual_times,
        tactile=np.clip(tactile, 0, 255).astype(np.uint8),
        tactile_times=tactile_times,
    )


def write_tiny_dataset(
    root: Path | str,
    objects: tuple[str, ...] = DEFAULT_OBJECTS,
    cases_per_label: int = 2,
    n_visual: int = 12,
    image_size: int = 32,
    seed: int = 0,
) -> Path:
    """Write ``len(objects) * 3 * cases_per_label`` cases under ``root`` and return ``root``.

    The default objects include the reference test objects (cesbon, nongf1, songsu), so the
    default split puts them in test; each case has ``n_visual`` camera and ``2 * n_visual`` tactile
    frames (12 → 7 windows of length 5, interval 1).
    """
    root = Path(root)
    for o, obj in enumerate(objects):
        for label in range(3):
            for k in range(cases_per_label):
                case_seed = seed * 100_003 + o * 1009 + label * 101 + k
                rec = make_recording(label, n_visual, image_size, case_seed)
                write_case(root, obj, case_name(label, k), rec)
    return root
