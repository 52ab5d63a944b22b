"""Procedural, photograph-like textures made at run time (nothing is downloaded or stored).

Why: a two-colour checker is a texture no real object has. Its sharp, high-contrast squares make
any motion of the object trivially visible while a squeeze barely changes them, so a visual model
trained on it learns a shortcut that does not carry over to real objects. These textures are what a
wrist camera sees on household objects: cardboard fibres, foam pores, printed labels, woven fabric,
smooth plastic with a soft sheen, in random hues and moderate contrast. Each trial draws one from its
own random stream, so the texture says nothing about the label.

Every texture is ``uint8 [size, size, 3]``; the kinds are in :data:`KINDS`.
"""

from __future__ import annotations

import colorsys

import cv2
import numpy as np

KINDS = ("cardboard", "foam", "label", "fabric", "plastic", "wood")


def fractal_noise(rng: np.random.Generator, size: int, octaves: int = 5, persistence: float = 0.55,
                  base: int = 4) -> np.ndarray:
    """Value noise summed over octaves (coarse to fine), normalised to [0, 1]."""
    out = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    cells = base
    for _ in range(octaves):
        grid = rng.random((cells, cells)).astype(np.float32)
        out += amp * cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= persistence
        cells = min(size, cells * 2)
    out /= total
    lo, hi = float(out.min()), float(out.max())
    return (out - lo) / max(hi - lo, 1e-6)


def _hsv(h: float, s: float, v: float) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb(h % 1.0, float(np.clip(s, 0, 1)), float(np.clip(v, 0, 1))), np.float32)


def _blend(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    return a[None, None, :] * (1 - t[..., None]) + b[None, None, :] * t[..., None]


def _cardboard(rng, size, hue):
    base = _hsv(0.07 + 0.04 * rng.standard_normal() if rng.random() < 0.6 else hue, rng.uniform(0.3, 0.6), rng.uniform(0.5, 0.8))
    fibres = cv2.resize(rng.random((size // 8, size)).astype(np.float32), (size, size), interpolation=cv2.INTER_LINEAR)
    t = 0.6 * fractal_noise(rng, size, 4) + 0.4 * fibres
    return _blend(base * 0.8, np.minimum(base * 1.15, 1), t)


def _foam(rng, size, hue):
    base = _hsv(hue, rng.uniform(0.3, 0.9), rng.uniform(0.55, 0.95))
    pores = (rng.random((size, size)) < 0.08).astype(np.float32)
    pores = cv2.GaussianBlur(pores, (0, 0), rng.uniform(0.7, 1.5))
    pores /= max(float(pores.max()), 1e-6)
    t = 0.35 * fractal_noise(rng, size, 3) + 0.65 * pores
    return _blend(base, base * 0.55, t)


def _label(rng, size, hue):
    """A printed wrapper: colour bands, blocks and rows of small 'text' marks on a paper base."""
    img = np.ones((size, size, 3), np.float32) * _hsv(hue, rng.uniform(0.0, 0.25), rng.uniform(0.8, 0.97))
    for _ in range(int(rng.integers(2, 5))):  # bands and panels
        y0, x0 = rng.integers(0, size, 2)
        h, w = int(rng.integers(size // 10, size // 2)), int(rng.integers(size // 4, size))
        img[y0:y0 + h, x0:x0 + w] = _hsv(hue + rng.uniform(0.2, 0.8), rng.uniform(0.4, 0.9), rng.uniform(0.35, 0.9))
    for _ in range(int(rng.integers(3, 8))):  # lines of text-like marks
        y = int(rng.integers(0, size - 4))
        x = int(rng.integers(0, size // 2))
        ink = _hsv(hue + 0.5, rng.uniform(0, 0.6), rng.uniform(0.05, 0.3))
        while x < size - 3:
            w = int(rng.integers(2, 6))
            img[y:y + 3, x:x + w] = ink
            x += w + int(rng.integers(1, 4))
    img = cv2.GaussianBlur(img, (0, 0), 0.6)
    return img * (0.9 + 0.1 * fractal_noise(rng, size, 3)[..., None])


def _fabric(rng, size, hue):
    base = _hsv(hue, rng.uniform(0.3, 0.8), rng.uniform(0.4, 0.85))
    period = rng.uniform(3.0, 7.0)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    weave = 0.5 + 0.25 * np.sin(2 * np.pi * xx / period) * np.sign(np.sin(2 * np.pi * yy / period) + 1e-3)
    t = 0.6 * weave + 0.4 * fractal_noise(rng, size, 4)
    return _blend(base * 0.7, np.minimum(base * 1.2, 1), t)


def _plastic(rng, size, hue):
    base = _hsv(hue, rng.uniform(0.4, 1.0), rng.uniform(0.45, 0.95))
    yy = np.linspace(0, 1, size, dtype=np.float32)[:, None] * np.ones((1, size), np.float32)
    sheen = np.exp(-((yy - rng.uniform(0.2, 0.8)) ** 2) / 0.02)
    t = 0.15 * fractal_noise(rng, size, 5) + 0.5 * sheen
    return _blend(base * 0.85, np.minimum(base + 0.35, 1), t)


def _wood(rng, size, hue):
    base = _hsv(0.08 + 0.03 * rng.standard_normal(), rng.uniform(0.35, 0.7), rng.uniform(0.35, 0.75))
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    warp = fractal_noise(rng, size, 4)
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (rng.uniform(6, 14) * yy + 2.0 * warp))
    t = 0.7 * rings + 0.3 * fractal_noise(rng, size, 5)
    return _blend(base * 0.7, np.minimum(base * 1.25, 1), t)


_MAKERS = {"cardboard": _cardboard, "foam": _foam, "label": _label, "fabric": _fabric, "plastic": _plastic,
           "wood": _wood}


def make_texture(rng: np.random.Generator, size: int = 128, kind: str | None = None) -> np.ndarray:
    """One texture, ``uint8 [size, size, 3]``; ``kind`` None draws one of :data:`KINDS`."""
    if kind is None:
        kind = KINDS[int(rng.integers(len(KINDS)))]
    if kind not in _MAKERS:
        raise ValueError(f"unknown texture kind {kind!r}; expected one of {list(KINDS)}")
    if not 8 <= int(size) <= 1024:
        raise ValueError(f"texture size {size} outside 8-1024 pixels")
    img = _MAKERS[kind](rng, int(size), float(rng.random()))
    return np.clip(np.rint(255 * img), 0, 255).astype(np.uint8)


__all__ = ["KINDS", "fractal_noise", "make_texture"]
