"""Fit the simulated pad's sensor model to a tree of real raw-tactile CSVs (``graspstate fit-sensor``).

The real GSA tactile encoding (measured on the recordings, DESIGN.md §2): every axis is a
magnitude from a zero floor, clipped to 0-255 (so low channels read exactly 0), the ``x`` axis
carries the normal load and saturates at 255 under a hard squeeze, ``y``/``z`` follow ``x`` with a
per-taxel ratio and ``y`` grows with the weight carried during the lift. What the fit estimates,
and how (each is physics or sensor behaviour, never one object's level):

* the clock: mean/std/min/max step between rows, rows per trial;
* noise per axis: robust std of row-to-row differences / sqrt(2) over unclipped channels;
* dead channels per axis: share of channels reading exactly 0 through a whole trial;
* the response of each axis to the commanded grip force of force-limited cases (the case name's force;
  sliding cases are width-limited, so their force is unknown and they are left out):
  ``level = A_object * F / (F + F_half)``; ``F_half`` by grid search with a free ``A`` per object,
  so only the *shape* of the curve is shared, and the spread of ``log A`` between objects becomes
  the per-trial gain spread of the simulated pad;
* the taxel spread: the log-std of each active channel's mean over its trial's mean (contact
  pattern and per-taxel gain together);
* the same response curve for ``y`` and ``z`` (they grow less steeply than ``x``, so a hard
  squeeze raises them more), the spread of each taxel's ``y``/``x`` and ``z``/``x`` ratio about its
  trial's mean (log-normal) and the rise of ``y`` over a non-sliding trial (the carried weight);
* relaxation: the median relative fall of ``x`` per second in non-sliding trials (a held load
  reads a little less as the elastomer creeps);
* per label: mean level per axis, share at 0 and at 255, the early-to-late change of ``x``
  (the fade of a sliding grasp), to check the simulator against (``graspstate compare``).

The fitted file shipped with the package (``xela_fit.yaml``) was made by
``graspstate fit-sensor ../shared/data/gsa-tactile-raw-3obj --out src/graspstate/sim/xela_fit.yaml``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from graspstate.data.layout import LABELS, DataFormatError, TactileCSV, read_tactile_csv
from graspstate.domain import TAXEL_GRID

FIT_PATH = Path(__file__).with_name("xela_fit.yaml")
AXES = ("x", "y", "z")
FULL = 255.0
EARLY_LATE_SHARE = 0.25  # the first / last quarter of a trial's rows
ACTIVE_COUNTS = 4.0  # a taxel whose mean x is above this (~1.5x the noise) carries load (for the spreads)
# a channel "reads 0 throughout" when it never leaves the floor by more than this: the simulator's
# tactile JPGs (quality 100) move an exact 0 by a count now and then, the CSVs never do
FLOOR_COUNTS = 2
_HALF_FORCE_GRID = np.geomspace(0.05, 60.0, 400)
_HERMITE_NODES = np.polynomial.hermite_e.hermegauss(24)  # clipped_mean's quadrature, made once


@dataclass(frozen=True)
class RealCase:
    """One real trial in pixel units: ``counts`` [N, 16, 3] (0-255), ``times`` (ms)."""

    object: str
    case: str
    label: int
    force_n: float
    counts: np.ndarray
    times: np.ndarray


def csv_files(root: os.PathLike | str) -> list[Path]:
    """Every ``<object>/<case>/tactile_raw/<case>.csv`` under ``root`` (sorted)."""
    root = Path(root)
    if not root.is_dir():
        raise DataFormatError(root, "raw-tactile CSV root does not exist or is not a folder")
    files = sorted(root.glob("*/*/tactile_raw/*.csv"))
    if not files:
        raise DataFormatError(root, "no raw-tactile CSVs (<object>/<case>/tactile_raw/<case>.csv) under it")
    return files


def load_real(root: os.PathLike | str) -> list[RealCase]:
    out = []
    for path in csv_files(root):
        csv: TactileCSV = read_tactile_csv(path)
        counts = np.rint(csv.values.reshape(len(csv.values), 16, 3) * FULL)
        out.append(RealCase(csv.object, str(csv.case), csv.case.label, float(csv.case.force), counts, csv.times))
    return out


def _round(value, digits: int = 4):
    if isinstance(value, dict):
        return {k: _round(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_round(v, digits) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(round(float(value), digits))
    if isinstance(value, np.integer):
        return int(value)
    return value


def robust_noise(counts: np.ndarray) -> np.ndarray:
    """Per-axis white-noise std (counts) from row-to-row differences of unclipped channels."""
    out = []
    for a in range(3):
        c = counts[..., a]
        d = np.diff(c, axis=0)
        ok = (c[1:] > 0) & (c[1:] < FULL) & (c[:-1] > 0) & (c[:-1] < FULL)
        vals = d[ok]
        mad = np.median(np.abs(vals - np.median(vals))) if len(vals) else 0.0
        # median abs deviation of a difference of two N(0, s) -> s * sqrt(2) * 0.6745; quantised
        # differences of 1 count make the MAD coarse, so the plain std of small steps backs it up
        small = vals[np.abs(vals) <= 10]
        out.append(max(mad / (0.6745 * np.sqrt(2)), small.std() / np.sqrt(2) if len(small) else 0.0))
    return np.array(out)


def _live_mean(counts: np.ndarray) -> float:
    """Mean over the channels that are not dead (not at 0 throughout) of ``counts`` [N, 16]: the
    simulated pad applies its dead channels on top of the response, so they are not fitted into it."""
    live = ~(counts == 0).all(axis=0)
    return float(counts[:, live].mean()) if live.any() else 0.0


def chroma_block_share(counts: np.ndarray) -> tuple[float, float, float]:
    """How much of each JPEG colour component's spatial variance lies inside 2x2 taxel blocks.

    ``counts`` uint8-like [N, 16, 3] (R, G, B = x, y, z). A JPEG with 4:2:0 chroma subsampling keeps
    one Cb and one Cr value per 2x2 block, so after decoding the chroma varies little inside a block
    (a share well below the luma's); with full chroma (4:4:4) all three shares are alike. Returns
    the (Y, Cb, Cr) shares: the within-block variance over the whole frame's, averaged over frames.
    """
    p = np.asarray(counts, np.float64).reshape(len(counts), 4, 4, 3)
    r, g, b = p[..., 0], p[..., 1], p[..., 2]
    comps = (0.299 * r + 0.587 * g + 0.114 * b, -0.1687 * r - 0.3313 * g + 0.5 * b, 0.5 * r - 0.4187 * g - 0.0813 * b)
    out = []
    for c in comps:
        blocks = c.reshape(len(c), 2, 2, 2, 2).transpose(0, 1, 3, 2, 4).reshape(len(c), 4, 4)
        total = c.reshape(len(c), -1).var(axis=1)
        ok = total > 1e-9
        out.append(float(blocks.var(axis=2).mean(axis=1)[ok].sum() / total[ok].sum()) if ok.any() else 0.0)
    return out[0], out[1], out[2]


def clipped_mean(level: np.ndarray, spread_log_sd: float) -> np.ndarray:
    """Mean over the taxels of ``min(level * g, 255)``, ``g`` log-normal with mean 1 and the given log-sd.

    The simulated pad spreads a level over its taxels (gains, y/z ratios) and then clips at full
    scale; a real level is measured after the clip. Gauss-Hermite quadrature over the log-normal.
    """
    z, w = _HERMITE_NODES
    g = np.exp(spread_log_sd * z - spread_log_sd**2 / 2)
    return (np.minimum(np.asarray(level, np.float64)[..., None] * g, FULL) * w).sum(axis=-1) / w.sum()


def fit_half_force(cases: list[RealCase], axis: int = 0, spread_log_sd: float = 0.0) -> tuple[float, dict[str, float]]:
    """``F_half`` of ``level = A_object F / (F + F_half)`` for one axis over force-limited
    (non-sliding) cases, with ``A`` free per object; returns ``(F_half, {object: A})``. Levels are
    means over live channels (dead ones are modelled apart). ``A`` is the level before the taxel
    spread (``spread_log_sd``) and the clip at full scale: the measured level is matched by the
    clipped mean (:func:`clipped_mean`), so a simulated pad drawing that spread reads the real mean."""
    pts = [(c.object, c.force_n, max(_live_mean(c.counts[..., axis]), 0.5)) for c in cases if c.label != 0]
    if len({p[1] for p in pts}) < 2:
        raise ValueError("fit-sensor: need non-sliding cases at two or more grip forces to fit the response")
    objects = sorted({p[0] for p in pts})
    amp_grid = np.geomspace(5.0, 5000.0, 600)
    best = (np.inf, 1.0, {})
    for fh in _HALF_FORCE_GRID:
        err, amps = 0.0, {}
        for obj in objects:
            s = np.array([f / (f + fh) for o, f, _ in pts if o == obj])
            y = np.log(np.array([lv for o, _, lv in pts if o == obj]))
            pred = np.log(np.maximum(clipped_mean(amp_grid[:, None] * s[None, :], spread_log_sd), 1e-9))
            e = ((pred - y[None, :]) ** 2).sum(axis=1)  # least squares in log space, per amplitude
            k = int(np.argmin(e))
            amps[obj] = float(amp_grid[k])
            err += float(e[k])
        if err < best[0]:
            best = (err, float(fh), amps)
    return best[1], best[2]


def label_statistics(cases: list[RealCase]) -> dict:
    """Per label: mean per axis, zero/saturated shares, dead channels, x early->late, taxel spread."""
    out = {}
    for label, name in enumerate(LABELS):
        members = [c for c in cases if c.label == label]
        if not members:
            continue
        stats = [trial_statistics(c.counts) for c in members]
        keys = stats[0].keys()
        out[name] = {k: _mean_of(stats, k) for k in keys}
        out[name]["cases"] = len(members)
    return out


def _mean_of(stats: list[dict], key: str):
    vals = [s[key] for s in stats]
    if isinstance(vals[0], list):
        return np.mean(np.array(vals), axis=0).tolist()
    return float(np.mean(vals))


def trial_statistics(counts: np.ndarray) -> dict:
    """The compared statistics of one trial; ``counts`` [N, 16, 3] in pixel units (0-255).

    Means are of pixel / 255, like the CSV values; ``x_early``/``x_late`` average the first and last
    quarter of the rows; ``x_taxel_std`` is the std of x over the 16 taxels (per row, averaged);
    ``zero_channels`` counts channels at the floor (<= ``FLOOR_COUNTS``) in every row.
    """
    v = np.asarray(counts, dtype=np.float64) / FULL
    n = len(v)
    q = max(1, int(round(EARLY_LATE_SHARE * n)))
    dead = (np.asarray(counts) <= FLOOR_COUNTS).all(axis=0)  # [16, 3]
    diffs = np.abs(np.diff(np.asarray(counts, np.float64), axis=0)).mean(axis=(0, 1)) if n > 1 else np.zeros(3)
    return {
        "mean": v.mean(axis=(0, 1)).tolist(),
        "x_early": float(v[:q, :, 0].mean()),
        "x_late": float(v[-q:, :, 0].mean()),
        "zero_channels": float(dead.sum()),
        "zero_share": float((v == 0).mean()),
        "saturated_share": float((v >= 1.0).mean()),
        "x_taxel_std": float(v[..., 0].std(axis=1).mean()),
        "x_top_share": top_share(counts),
        "step_noise_counts": diffs.tolist(),
    }


def top_share(counts: np.ndarray) -> float:
    """Share of the trial's x load on the first two rows of the 4x4 grid (0.5: even; 0.5 with no load).

    Level-free: it tells which side of the pad a grip loads first (a light real grip loads rows 0-1)."""
    x = np.asarray(counts, np.float64).reshape(len(counts), *TAXEL_GRID, 3)[..., 0].sum(axis=(0, 2))
    return float(x[: TAXEL_GRID[0] // 2].sum() / x.sum()) if x.sum() > 0 else 0.5


def fit_sensor(root: os.PathLike | str) -> dict:
    """The fitted parameters of the real pad under ``root`` (a JSON/YAML-able dict)."""
    cases = load_real(root)
    steps = np.concatenate([np.diff(c.times) for c in cases])
    rows = np.array([len(c.counts) for c in cases])
    noise = np.median(np.stack([robust_noise(c.counts) for c in cases]), axis=0)
    dead = np.mean([(c.counts == 0).all(axis=0).mean(axis=0) for c in cases], axis=0)  # per axis
    means = np.array([c.counts.mean(axis=(0, 1)) for c in cases])
    normal_axis = AXES[int(np.argmax(means.mean(axis=0)))]
    # taxel spread of x and the spread of each taxel's y/x and z/x ratio (about its trial's mean),
    # over active channels (x above the noise floor)
    spread, ratio_y, ratio_z, y_rise, relax = [], [], [], [], []
    for c in cases:
        m = c.counts.mean(axis=0)  # [16, 3]
        active = m[:, 0] > ACTIVE_COUNTS
        if active.sum() >= 2:
            spread.append(np.std(np.log(m[active, 0] / m[active, 0].mean())))
            for target, axis in ((ratio_y, 1), (ratio_z, 2)):
                # dead channels (0 throughout) are modelled apart (dead_channel_share), not as a ratio
                live = active & ~(c.counts[..., axis] == 0).all(axis=0)
                if live.sum() < 2:
                    continue
                r = np.log((m[live, axis] + 1.0) / m[live, 0])
                target.extend((r - r.mean()).tolist())
        if c.label != 0:
            q = max(1, int(round(EARLY_LATE_SHARE * len(c.counts))))
            y_rise.append(float(c.counts[-q:, :, 1].mean() - c.counts[:q, :, 1].mean()))
            # relaxation under a held load: relative fall of x between the quarters' centres
            elapsed_s = (c.times[-q:].mean() - c.times[:q].mean()) / 1000.0
            early, late = c.counts[:q, :, 0].mean(), c.counts[-q:, :, 0].mean()
            if early > 0 and elapsed_s > 0:
                relax.append(float((early - late) / early / elapsed_s))
    taxel_sd = float(np.mean(spread)) if spread else 0.0
    ratio_sd = (0.0, float(np.std(ratio_y)) if ratio_y else 0.0, float(np.std(ratio_z)) if ratio_z else 0.0)
    responses = [fit_half_force(cases, a, float(np.hypot(taxel_sd, ratio_sd[a]))) for a in range(3)]
    log_a = np.log(np.array(list(responses[0][1].values())))
    # between objects, y and z do not follow x: the spread of each object's y/x and z/x amplitude
    ratio_obj = [_log_ratio_sd(responses[a][1], responses[0][1]) for a in (1, 2)]
    fit = {
        "source": {"root": str(root), "cases": len(cases), "objects": sorted({c.object for c in cases})},
        "clock": {
            "tactile_hz": 1000.0 / float(steps.mean()),
            "step_ms_mean": float(steps.mean()), "step_ms_std": float(steps.std()),
            "step_ms_min": float(steps.min()), "step_ms_max": float(steps.max()),
            "rows_min": int(rows.min()), "rows_max": int(rows.max()),
            "duration_s_mean": float(np.mean([(c.times[-1] - c.times[0]) / 1000.0 for c in cases])),
        },
        "encoding": {"normal_axis": normal_axis, "floor_counts": 0, "full_scale_counts": int(FULL),
                     # within-2x2 share of the Y/Cb/Cr variance: chroma well below luma = JPEG 4:2:0
                     "block_variance_share_ycbcr": [float(v) for v in np.mean(
                         [chroma_block_share(c.counts) for c in cases], axis=0)]},
        "sensor": {
            "noise_counts": noise.tolist(),
            "dead_channel_share": dead.tolist(),
            "response_half_force_n": [r[0] for r in responses],
            "response_full_counts": [float(np.exp(np.mean(np.log(list(r[1].values()))))) for r in responses],
            "object_gain_log_sd": float(log_a.std(ddof=1)) if len(log_a) > 1 else 0.0,
            "taxel_gain_log_sd": taxel_sd,
            "ratio_y_log_sd": ratio_sd[1], "ratio_z_log_sd": ratio_sd[2],
            "object_ratio_y_log_sd": ratio_obj[0], "object_ratio_z_log_sd": ratio_obj[1],
            "lift_y_rise_counts": float(np.median(y_rise)) if y_rise else 0.0,
            "relax_per_s": max(0.0, float(np.median(relax))) if relax else 0.0,
        },
        "object_response_counts": {AXES[a]: r[1] for a, r in enumerate(responses)},
        "labels": label_statistics(cases),
    }
    return _round(fit)


def _log_ratio_sd(amps: dict[str, float], ref: dict[str, float]) -> float:
    """Spread (sample log-sd) over objects of one axis' amplitude relative to the reference axis'."""
    r = np.log(np.array([amps[o] / ref[o] for o in sorted(amps)]))
    return float(r.std(ddof=1)) if len(r) > 1 else 0.0


def write_fit(fit: dict, out: os.PathLike | str) -> Path:
    from graspstate.data.jsonio import write_text

    out = Path(out)
    header = ("# Fitted by `graspstate fit-sensor` (graspstate.sim.sensor_fit) from real raw-tactile CSVs;\n"
              "# regenerate with the same command rather than editing by hand.\n")
    return write_text(out, header + yaml.safe_dump(fit, sort_keys=False))


def load_fit(path: os.PathLike | str = FIT_PATH) -> dict:
    """A fitted file (the shipped one by default); fails naming the file and the missing key."""
    path = Path(path)
    try:
        fit = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read the sensor fit ({exc})") from exc
    for key in ("clock", "sensor"):
        if not isinstance(fit, dict) or key not in fit:
            raise ValueError(f"{path}: not a sensor fit (no '{key}' section); make one with graspstate fit-sensor")
    return fit


def format_fit(fit: dict) -> str:
    """A short human-readable summary of a fit (what ``fit-sensor`` prints)."""
    c, s = fit["clock"], fit["sensor"]
    lines = [
        f"{fit['source']['cases']} real trial(s) of {', '.join(fit['source']['objects'])}",
        f"clock: {c['tactile_hz']:.1f} Hz, steps {c['step_ms_mean']:.1f} +- {c['step_ms_std']:.2f} ms "
        f"({c['step_ms_min']:g}-{c['step_ms_max']:g}), {c['rows_min']}-{c['rows_max']} rows per trial",
        f"encoding: normal load on {fit['encoding']['normal_axis']}, floor 0, full scale 255"
        + (", JPEG within-2x2 variance share Y/Cb/Cr " + " / ".join(
            f"{v:.2f}" for v in fit["encoding"]["block_variance_share_ycbcr"]) + (
            " (chroma subsampled 4:2:0)" if max(fit["encoding"]["block_variance_share_ycbcr"][1:])
            < 0.5 * fit["encoding"]["block_variance_share_ycbcr"][0] else " (full chroma)")
            if "block_variance_share_ycbcr" in fit["encoding"] else ""),
        "noise (counts) x/y/z: " + " / ".join(f"{v:.2f}" for v in s["noise_counts"]),
        "dead channels x/y/z: " + " / ".join(f"{100 * v:.1f} %" for v in s["dead_channel_share"]),
        "response per axis x/y/z: level = A F / (F + F_half), F_half " + " / ".join(
            f"{v:.2f}" for v in s["response_half_force_n"]) + " N, A " + " / ".join(
            f"{v:.0f}" for v in s["response_full_counts"]) + " counts",
        f"gain spread: between objects log-sd {s['object_gain_log_sd']:.2f}, over the taxels {s['taxel_gain_log_sd']:.2f}; "
        f"taxel y/x log-sd {s['ratio_y_log_sd']:.2f}, z/x {s['ratio_z_log_sd']:.2f}; "
        f"between objects y/x {s.get('object_ratio_y_log_sd', 0.0):.2f}, z/x {s.get('object_ratio_z_log_sd', 0.0):.2f}; "
        f"y rise over a lift {s['lift_y_rise_counts']:.1f} counts",
        f"relaxation under a held load: {100 * s['relax_per_s']:.2f} % of the reading per s",
    ]
    for name, st in fit.get("labels", {}).items():
        lines.append(f"{name:>11}: mean x/y/z " + " / ".join(f"{v:.3f}" for v in st["mean"])
                     + f", x {st['x_early']:.3f} -> {st['x_late']:.3f}, zero channels {st['zero_channels']:.1f}, "
                       f"saturated {100 * st['saturated_share']:.1f} %")
    return "\n".join(lines)
