"""Simulator speed: simulated seconds per wall second for whole trials, and generator scaling.

1. Whole trial (physics + 30 Hz rendering + 60 Hz taxels + writing the GSA case files) on one core,
   one trial per label region of a box, a cylinder and an ellipsoid. Target >= 3.0. The baseline,
   measured in the same run, is the same trial with the reference settings of DESIGN.md §5's probes
   (1 ms step instead of 1/360 s, default visual quality: shadows and multisampling on). The same
   trials are timed again with the camera's full visual randomisation on (RANDOM_LOOK).
2. Generator scaling: ``simulate`` with 2 workers against 1 worker on the same planned trials
   (calibration precomputed and shared, so only the trials are timed), next to the 2-vs-1 scaling
   of a pure CPU loop measured in the same run (on a shared machine the cores may not both be free).

Run: MUJOCO_GL=egl .venv/bin/python benchmarks/bench_sim.py [--image-size 112] [--trials 12]
The machine is shared: rerun when the figures look off.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from graspstate.data.layout import write_case  # noqa: E402
from graspstate.sim import generate, scene  # noqa: E402
from graspstate.sim.objects import load_catalogue  # noqa: E402
from graspstate.sim.trial import TrialConfig, run_trial  # noqa: E402

CASES = (("foam_cube", 4.0), ("soda_can", 14.0), ("stress_ball", 30.0))


# the camera's full visual randomisation (procedural textures, lighting/exposure/clutter, pose jitter)
RANDOM_LOOK = TrialConfig(photo_textures=1.0, scene_randomisation=1.0, view_jitter=1.0)


def whole_trial_rate(image_size: int, out: Path, config: TrialConfig = TrialConfig()) -> tuple[float, float]:
    """Simulated seconds per wall second and per CPU second over CASES, files written included.

    The CPU-time figure is what the wall figure would be on an idle core; on a shared machine the
    wall figure also counts the time other processes held the core.
    """
    cat = load_catalogue()
    sim_s, wall, cpu = 0.0, 0.0, 0.0
    for i, (name, force) in enumerate(CASES):
        t0, c0 = time.perf_counter(), time.process_time()
        result = run_trial(cat.get(name), 0.0, force, seed=i, image_size=image_size, config=config)
        write_case(out, name, result.case_name, result.recording, overwrite=True)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        sim_s += config.duration_s
    return sim_s / wall, sim_s / cpu


def reference_settings():
    """Context that swaps in DESIGN.md §5's reference settings (1 ms step instead of 1/360 s, default visual quality)."""
    original = scene.build_mjcf

    def build(*a, **k):
        xml = original(*a, **k)
        return (xml.replace(f'timestep="{scene.TIMESTEP_S:.10g}"', 'timestep="0.001"')
                   .replace('<quality shadowsize="0" offsamples="0"/>', ""))

    class _Ctx:
        def __enter__(self):
            scene.build_mjcf = build
            import graspstate.sim.trial as trial
            trial.build_mjcf = build

        def __exit__(self, *exc):
            scene.build_mjcf = original
            import graspstate.sim.trial as trial
            trial.build_mjcf = original

    return _Ctx()


def scaling(image_size: int, trials: int, tmp: Path) -> tuple[float, float]:
    """Wall seconds of simulate() with 1 and with 2 workers on the same trials."""
    names = ["foam_cube", "stress_ball"]
    per_object = max(1, trials // len(names))
    opts = generate.GenerateOptions(trials_per_object=per_object, image_size=image_size, progress=False)
    seed_root = tmp / "calibrated"
    seed_root.mkdir()
    generate.calibrate_objects(seed_root, load_catalogue().select(names), opts, TrialConfig())
    times = []
    for workers in (1, 2):
        root = tmp / f"w{workers}"
        root.mkdir()
        shutil.copy(seed_root / generate.CALIBRATION_JSON, root / generate.CALIBRATION_JSON)
        t0 = time.perf_counter()
        generate.simulate(root, names, generate.GenerateOptions(
            trials_per_object=per_object, image_size=image_size, workers=workers, progress=False))
        times.append(time.perf_counter() - t0)
    return times[0], times[1]


def _burn(_: int) -> float:
    x = 0
    for i in range(5_000_000):
        x += i
    return float(x)


def machine_parallelism() -> float:
    """2-process / 1-process throughput of a pure CPU loop: what the shared cores give right now."""
    import multiprocessing as mp

    t0 = time.perf_counter()
    for i in range(4):
        _burn(i)
    one = time.perf_counter() - t0
    with mp.get_context("fork").Pool(2) as pool:  # the children only burn CPU: fork is safe here
        t0 = time.perf_counter()
        pool.map(_burn, range(4))
        two = time.perf_counter() - t0
    return one / two


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image-size", type=int, default=112)
    parser.add_argument("--trials", type=int, default=12, help="trials in the scaling run")
    args = parser.parse_args()
    print(f"mujoco {mujoco.__version__}, MUJOCO_GL={os.environ.get('MUJOCO_GL')}, cores={os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.1f}, image {args.image_size}x{args.image_size}, "
          f"trial {TrialConfig().duration_s:.2f} s simulated")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        rate, rate_cpu = whole_trial_rate(args.image_size, tmp / "fast")
        look, look_cpu = whole_trial_rate(args.image_size, tmp / "look", RANDOM_LOOK)
        with reference_settings():
            base, base_cpu = whole_trial_rate(args.image_size, tmp / "ref")
        verdict = "PASS" if rate >= 3.0 else "FAIL"
        print(f"whole trial, one core: {rate:.2f} simulated s / wall s (target >= 3.0: {verdict}); "
              f"{rate_cpu:.2f} per CPU s")
        print(f"same with the camera's full visual randomisation (textures, lights, exposure, clutter, pose "
              f"jitter): {look:.2f} simulated s / wall s ({'PASS' if look >= 3.0 else 'FAIL'}); {look_cpu:.2f} per CPU s")
        print(f"baseline (1 ms step, shadows+multisampling on): {base:.2f} simulated s / wall s, "
              f"{base_cpu:.2f} per CPU s; speed-up x{rate / base:.2f}")
        t1, t2 = scaling(args.image_size, args.trials, tmp)
        par = machine_parallelism()
        print(f"generator, {args.trials} trials: 1 worker {t1:.1f} s, 2 workers {t2:.1f} s; scaling x{t1 / t2:.2f} "
              f"(ideal 2.0; a pure CPU loop scales x{par:.2f} on this machine right now, "
              f"so the generator reaches {100 * (t1 / t2) / par:.0f} % of what the cores allow)")


if __name__ == "__main__":
    main()
