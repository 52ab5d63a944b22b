"""Occlusion map of what a run's visual branch looks at (Zeiler & Fergus style).

A grey patch (the training mean, i.e. 0 after normalisation) is slid over every frame of a window
at once; the drop of the true class's probability at each patch position is the map. Averaged over
held-out windows per class and drawn over an example frame of that class, so a reader can see
whether the model reads the object between the fingers (its shape, its motion against the pads) or
something else (the table, clutter, a texture).

``python -m graspstate.app.occlusion --run RUN --data ROOT [--out map.png]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from graspstate.app.report import _pyplot, _save
from graspstate.app.scoring import window_dataset
from graspstate.domain import LABELS
from graspstate.runs import load_run, read_run_config


def occlusion_maps(model: torch.nn.Module, visual: torch.Tensor, tactile: torch.Tensor, labels: torch.Tensor,
                   patch: int, stride: int, batch: int = 256) -> np.ndarray:
    """Per window, the true-class probability drop for each patch position: float [N, gy, gx].

    ``visual`` is ``[N, 3, T, H, W]`` (normalised), ``tactile`` the matching tactile windows."""
    n, _, _, h, w = visual.shape
    ys, xs = list(range(0, h - patch + 1, stride)), list(range(0, w - patch + 1, stride))
    out = np.zeros((n, len(ys), len(xs)), np.float32)
    model.eval()
    with torch.no_grad():
        base = torch.softmax(model(visual, tactile), 1)[torch.arange(n), labels]
        positions = [(i, j) for i in range(len(ys)) for j in range(len(xs))]
        for k in range(n):
            for start in range(0, len(positions), batch):
                chunk = positions[start:start + batch]
                v = visual[k:k + 1].repeat(len(chunk), 1, 1, 1, 1)
                for b, (i, j) in enumerate(chunk):
                    v[b, :, :, ys[i]:ys[i] + patch, xs[j]:xs[j] + patch] = 0.0
                t = tactile[k:k + 1].expand(len(chunk), *tactile.shape[1:])
                prob = torch.softmax(model(v, t), 1)[:, int(labels[k])]
                for b, (i, j) in enumerate(chunk):
                    out[k, i, j] = float(base[k] - prob[b])
    return out


def _upsample(grid: np.ndarray, h: int, w: int, patch: int, stride: int) -> np.ndarray:
    """Spread each patch's drop back over the pixels it covered (mean over overlapping patches)."""
    acc, cnt = np.zeros((h, w), np.float32), np.zeros((h, w), np.float32)
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            acc[i * stride:i * stride + patch, j * stride:j * stride + patch] += grid[i, j]
            cnt[i * stride:i * stride + patch, j * stride:j * stride + patch] += 1
    return acc / np.maximum(cnt, 1)


def run_occlusion(run: Path | str, data: Path | str, out: Path | str, per_class: int = 12,
                  patch_share: float = 1 / 6, seed: int = 0) -> dict:
    """Write the map PNG (+ a JSON of its numbers) for ``per_class`` held-out windows of each class."""
    run, out = Path(run), Path(out)
    if (read_run_config(run).get("model_config") or {}).get("modality") == "tactile":
        raise ValueError(f"{run}: a tactile-only model has no visual branch to map")
    loaded = load_run(run)
    model, held = loaded.model, list(loaded.test_objects)
    ds = window_dataset(loaded, data, held)
    rng = np.random.default_rng(seed)
    picks = []
    for c in range(len(LABELS)):
        idx = np.flatnonzero(ds.labels == c)
        picks.append(rng.choice(idx, min(per_class, len(idx)), replace=False) if len(idx) else np.array([], int))
    items = [ds[int(k)] for group in picks for k in group]
    if not items:
        raise ValueError(f"{data}: no held-out windows of {held}")
    visual = torch.stack([it[0] for it in items])
    tactile = torch.stack([it[1] for it in items])
    labels = torch.tensor([it[2] for it in items])
    h, w = visual.shape[-2:]
    patch = max(2, int(round(h * patch_share)))
    stride = max(1, patch // 2)
    grids = occlusion_maps(model, visual, tactile, labels, patch, stride)
    stats = ds.stats
    mean, std = np.array(stats.visual_mean), np.array(stats.visual_std)
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(LABELS), figsize=(3.0 * len(LABELS), 6.2))
    summary, offset = {}, 0
    for c, name in enumerate(LABELS):
        count = len(picks[c])
        ax_img, ax_map = axes[0, c], axes[1, c]
        if count == 0:
            ax_img.set_axis_off(), ax_map.set_axis_off()
            continue
        heat = _upsample(grids[offset:offset + count].mean(0), h, w, patch, stride)
        frame = visual[offset, :, visual.shape[2] // 2].numpy().transpose(1, 2, 0) * std + mean
        frame = np.clip(frame, 0, 1)
        ax_img.imshow(frame)
        ax_img.set_title(f"{name}: an example window", fontsize=9)
        ax_map.imshow(frame)
        lim = max(float(np.abs(heat).max()), 1e-6)
        im = ax_map.imshow(heat, cmap="RdBu_r", vmin=-lim, vmax=lim, alpha=0.6)
        ax_map.set_title(f"{name}: probability drop (mean of {count})", fontsize=9)
        fig.colorbar(im, ax=ax_map, fraction=0.046)
        for ax in (ax_img, ax_map):
            ax.set_xticks([]), ax.set_yticks([])
        summary[name] = {"windows": count, "max_drop": float(heat.max()), "mean_drop": float(heat.mean())}
        offset += count
    fig.suptitle(f"occlusion map of {run.name} on {', '.join(held)} (patch {patch} px, stride {stride})", fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    _save(fig, out)
    result = {"run": str(run), "data": str(data), "patch_px": patch, "stride_px": stride, "classes": summary}
    out.with_suffix(".json").write_text(json.dumps(result, indent=1) + "\n")
    return result


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m graspstate.app.occlusion", description=__doc__.split("\n")[0])
    parser.add_argument("--run", required=True, help="a training run folder (visual-only or fusion)")
    parser.add_argument("--data", required=True, help="the dataset root holding the run's held-out objects")
    parser.add_argument("--out", default="occlusion.png")
    parser.add_argument("--per-class", type=int, default=12)
    args = parser.parse_args(argv)
    print(json.dumps(run_occlusion(args.run, args.data, args.out, args.per_class), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
