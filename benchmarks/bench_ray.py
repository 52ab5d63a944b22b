"""``simulate --executor ray``: scaling from 1 to 2 Ray workers, beside the local process pool.

The same planned trials (calibration precomputed and shared, so only the trials are timed) are
generated four times: local pool with 1 and 2 workers (the baseline, measured in the same run), and
a local Ray cluster with 1 and 2 CPUs (its start-up, timed separately, is left out of the trial
time; it is paid once per cluster, not per trial). The four datasets must hold the same bytes.

Run: MUJOCO_GL=egl .venv/bin/python benchmarks/bench_ray.py [--trials 12] [--image-size 112]
The machine is shared: rerun when the figures look off.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from graspstate.cluster import connected  # noqa: E402
from graspstate.sim import generate  # noqa: E402
from graspstate.sim.objects import load_catalogue  # noqa: E402
from graspstate.sim.trial import TrialConfig  # noqa: E402

NAMES = ["foam_cube", "stress_ball"]


def digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def run(tmp: Path, seed_root: Path, label: str, options: generate.GenerateOptions) -> tuple[float, str]:
    root = tmp / label
    root.mkdir()
    shutil.copy(seed_root / generate.CALIBRATION_JSON, root / generate.CALIBRATION_JSON)
    t0 = time.perf_counter()
    generate.simulate(root, NAMES, options)
    return time.perf_counter() - t0, digest(root)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=12)
    parser.add_argument("--image-size", type=int, default=112)
    args = parser.parse_args()
    per_object = max(1, args.trials // len(NAMES))
    base = dict(trials_per_object=per_object, image_size=args.image_size, progress=False)
    print(f"cores={os.cpu_count()}, load average {os.getloadavg()[0]:.1f}, {per_object * len(NAMES)} trials, "
          f"image {args.image_size}x{args.image_size}")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        seed_root = tmp / "calibrated"
        seed_root.mkdir()
        generate.calibrate_objects(seed_root, load_catalogue().select(NAMES), generate.GenerateOptions(**base),
                                   TrialConfig())
        times, digests = {}, set()
        for workers in (1, 2):
            times[f"local {workers}"], h = run(tmp, seed_root, f"local{workers}",
                                               generate.GenerateOptions(workers=workers, **base))
            digests.add(h)
        for cpus in (1, 2):
            t0 = time.perf_counter()
            with connected(None, num_cpus=cpus):
                startup = time.perf_counter() - t0
                times[f"ray {cpus}"], h = run(tmp, seed_root, f"ray{cpus}",
                                              generate.GenerateOptions(executor="ray", **base))
            digests.add(h)
            print(f"ray cluster with {cpus} CPU(s): start-up {startup:.1f} s (not in the trial time)")
    for key, seconds in times.items():
        print(f"{key:>8} worker(s): {seconds:6.1f} s")
    print(f"scaling 1 -> 2 workers: ray x{times['ray 1'] / times['ray 2']:.2f}, "
          f"local pool x{times['local 1'] / times['local 2']:.2f} (ideal 2.0); "
          f"ray 2 vs local 2: x{times['local 2'] / times['ray 2']:.2f}")
    print(f"datasets identical: {'yes' if len(digests) == 1 else 'NO'}")


if __name__ == "__main__":
    main()
