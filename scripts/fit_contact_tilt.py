"""Fit the pad-object contact tilt (``sim.sensors.CONTACT_TILT_MM``) to real recordings.

The tilt cannot be read off the real CSVs directly (the real contact forces are unknown), so it is
fitted through the simulator: simulate once with no tilt, then for each tilt on a grid redistribute
every recorded row's true taxel forces through the tilted elastic foundation
(``sim.sensors.foundation_shares``, one tilt draw per trial), encode them with the fitted pad
(``TactileSensorModel.fitted()``, its own draws per trial) and the dataset's JPEG, and score the
result with ``graspstate compare`` against the real recordings. The tilt with the least summary
distance wins. Then, at that spread, the mean row tilt (``CONTACT_TILT_MEAN_MM``: on the real pad
rows 0-1 take a light grip first) is fitted on the one statistic it moves, ``x_top_share`` (the
share of the x load on rows 0-1, per label); it barely moves the summary distance.

    graspstate simulate --out /tmp/tilt0 --trials-per-object 15 --image-size 16 --workers 2 \\
        --trial-config <(echo "tactile_tilt_mm: 0.0")
    python scripts/fit_contact_tilt.py /tmp/tilt0 ../shared/data/gsa-tactile-raw-3obj
"""

from __future__ import annotations

import argparse
import tempfile
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np

from graspstate.control.experiments import jpeg_roundtrip
from graspstate.data.layout import write_tactile_csv
from graspstate.domain import counts_to_pixels
from graspstate.sim.compare import compare
from graspstate.sim.sensors import TactileSensorModel, _SensorInstance, elastomer_follow, foundation_shares


def encode_case(forces: np.ndarray, times_ms: np.ndarray, model: TactileSensorModel,
                rng: np.random.Generator) -> np.ndarray:
    """True forces [N, 4, 4, 3] (N) of an untilted trial -> tactile pixels [N, 4, 4, 3] with a tilt draw."""
    inst = _SensorInstance(model, rng)
    out, felt = [], None
    for i, f in enumerate(forces):
        load = f[..., 2].sum()
        if load > 0:
            cover = (f[..., 2] > 1e-6 * load).astype(float)
            f = f.sum(axis=(0, 1)) * foundation_shares(cover, inst.gap, load, model.foundation_n_per_mm)[..., None]
        felt = f if felt is None else elastomer_follow(felt, f, (times_ms[i] - times_ms[i - 1]) / 1000.0)
        reading = inst.apply(felt, (times_ms[i] - times_ms[0]) / 1000.0)
        out.append(jpeg_roundtrip(counts_to_pixels(reading), 95))  # the dataset's JPEG, as the loop applies it
    return np.array(out)


def score(sim_root: Path, cases: list[Path], real_root: Path, tilt: float, mean: float) -> dict:
    """``compare`` of the untilted trials re-encoded with this tilt sd and mean."""
    model = replace(TactileSensorModel.fitted(), tilt_mm=tilt, tilt_mean_mm=mean)
    with tempfile.TemporaryDirectory() as tmp:
        for fp in cases:
            case = fp.parent
            rng = np.random.default_rng(zlib.crc32(str(case.relative_to(sim_root)).encode()))
            times = np.load(case / "tactile" / "tactile_time_list.npy")
            pixels = encode_case(np.load(fp).astype(np.float64), times, model, rng)
            write_tactile_csv(Path(tmp) / case.parent.name / case.name / "tactile_raw" / f"{case.name}.csv",
                              case.parent.name, case.name, times, pixels)
        return compare(tmp, real_root)


def top_share_distance(result: dict) -> float:
    """Sum over labels of the compare distance of ``x_top_share`` (the rows a grip loads first)."""
    return float(sum(r["distance"] for r in result["rows"] if r["statistic"] == "x_top_share"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sim_root", type=Path, help="a simulated dataset made with tactile_tilt_mm: 0")
    ap.add_argument("real_root", type=Path, help="real raw-tactile CSV recordings")
    ap.add_argument("--tilts", default="0,0.05,0.1,0.15,0.25,0.4", help="comma-separated tilts (mm per taxel pitch)")
    ap.add_argument("--means", default="0,0.05,0.1,0.15,0.2,0.3",
                    help="comma-separated mean row tilts (mm per taxel pitch; > 0: row 0 touches first)")
    args = ap.parse_args()
    cases = sorted(args.sim_root.glob("*/*/tactile_forces.npy"))
    if not cases:
        raise SystemExit(f"{args.sim_root}: no tactile_forces.npy (not a simulated dataset)")
    # 1. the tilt's spread, with no mean tilt, on the summary distance (every statistic)
    spread = []
    for tilt in (float(t) for t in args.tilts.split(",")):
        result = score(args.sim_root, cases, args.real_root, tilt, 0.0)
        spread.append((result["summary_distance"], tilt))
        print(f"tilt {tilt:.3f} mm per pitch: compare distance {result['summary_distance']:.3f}", flush=True)
    distance, tilt = min(spread)
    print(f"best tilt: {tilt:.3f} mm per pitch (distance {distance:.3f})")
    # 2. at that spread, the mean tilt on the statistic it alone moves: which rows a grip loads first
    means = []
    for mean in (float(m) for m in args.means.split(",")):
        result = score(args.sim_root, cases, args.real_root, tilt, mean)
        means.append((top_share_distance(result), mean, result["summary_distance"]))
        shares = " / ".join(f"{r['sim']:.3f} ({r['real']:.3f})" for r in result["rows"] if r["statistic"] == "x_top_share")
        print(f"mean {mean:.3f}: x_top_share sim (real) {shares}, distance {means[-1][0]:.3f}; "
              f"summary {result['summary_distance']:.3f}", flush=True)
    best = min(means)
    print(f"best mean tilt: {best[1]:.3f} mm per pitch (x_top_share distance {best[0]:.3f}, summary {best[2]:.3f})")


if __name__ == "__main__":
    main()
