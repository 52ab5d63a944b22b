"""Fit the pad-object contact tilt (``sim.sensors.CONTACT_TILT_MM``) to real recordings.

The tilt cannot be read off the real CSVs directly (the real contact forces are unknown), so it is
fitted through the simulator: simulate once with no tilt, then for each tilt on a grid redistribute
every recorded row's true taxel forces through the tilted elastic foundation
(``sim.sensors.foundation_shares``, one tilt draw per trial), encode them with the fitted pad
(``TactileSensorModel.fitted()``, its own draws per trial) and the dataset's JPEG, and score the
result with ``graspstate compare`` against the real recordings. The tilt with the least summary
distance wins.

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sim_root", type=Path, help="a simulated dataset made with tactile_tilt_mm: 0")
    ap.add_argument("real_root", type=Path, help="real raw-tactile CSV recordings")
    ap.add_argument("--tilts", default="0,0.05,0.1,0.15,0.25,0.4", help="comma-separated tilts (mm per taxel pitch)")
    args = ap.parse_args()
    cases = sorted(args.sim_root.glob("*/*/tactile_forces.npy"))
    if not cases:
        raise SystemExit(f"{args.sim_root}: no tactile_forces.npy (not a simulated dataset)")
    results = []
    for tilt in (float(t) for t in args.tilts.split(",")):
        model = replace(TactileSensorModel.fitted(), tilt_mm=tilt)
        with tempfile.TemporaryDirectory() as tmp:
            for fp in cases:
                case = fp.parent
                rng = np.random.default_rng(zlib.crc32(str(case.relative_to(args.sim_root)).encode()))
                times = np.load(case / "tactile" / "tactile_time_list.npy")
                pixels = encode_case(np.load(fp).astype(np.float64), times, model, rng)
                write_tactile_csv(Path(tmp) / case.parent.name / case.name / "tactile_raw" / f"{case.name}.csv",
                                  case.parent.name, case.name, times, pixels)
            result = compare(tmp, args.real_root)
        results.append((result["summary_distance"], tilt))
        print(f"tilt {tilt:.3f} mm per pitch: compare distance {result['summary_distance']:.3f}", flush=True)
    best = min(results)
    print(f"best: {best[1]:.3f} mm per pitch (distance {best[0]:.3f})")


if __name__ == "__main__":
    main()
