"""Per-modality ablation over seeds: fusion, visual-only and tactile-only on the held-out objects,
each seed with its own simulated dataset, split and initialisation; mean, spread and the margin of
fusion over the best single modality on every seed.

``python -m graspstate.app.ablation [--config demo.yaml] [--seeds 0 1 2 3 4] [--out DIR]`` writes
``DIR/ablation.json`` and ``DIR/ablation.md`` (the demo's settings, without its closed loop).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np

from graspstate.app.demo import DemoConfig, choose_objects, simulate_cached, train_variant
from graspstate.domain import MODALITIES
from graspstate.atomic import write_text as atomic_write_text


def run_ablation(base: DemoConfig, seeds: Sequence[int], out: Path | str) -> dict:
    """Train and score every modality for every seed (finished runs and datasets are reused; the
    datasets live in ``base.data_cache`` when set, else ``out/data``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    per_seed: dict[int, dict[str, float]] = {}
    for seed in seeds:
        cfg = replace(base, seed=int(seed), out=str(out / f"seed{seed}"), data_cache=base.data_cache or str(out / "data"),
                      modalities=MODALITIES)
        objects, held = choose_objects(cfg)
        data, _ = simulate_cached(cfg, objects, held)
        trained: dict = {}
        per_seed[int(seed)] = {m: train_variant(cfg, data, held, m, trained)["evaluation"]["metrics"]["f1"]
                               for m in MODALITIES}
        print(f"      seed {seed}: " + ", ".join(f"{m} {100 * f:.1f}" for m, f in per_seed[int(seed)].items()), flush=True)
    result = {"seeds": list(per_seed), "f1": {str(s): v for s, v in per_seed.items()},
              "summary": summarise(per_seed), "config": {"trial": base.trial, "image_size": base.image_size}}
    atomic_write_text(out / "ablation.json", json.dumps(result, indent=1) + "\n")
    atomic_write_text(out / "ablation.md", format_ablation(result))
    return result


def summarise(per_seed: dict[int, dict[str, float]]) -> dict:
    """Mean and sample std (%) per modality; fusion minus the best single modality per seed."""
    table = {m: np.array([100 * v[m] for v in per_seed.values()]) for m in MODALITIES}
    margins = [100 * (v["fusion"] - max(v["visual"], v["tactile"])) for v in per_seed.values()]
    spread = {m: float(a.std(ddof=1)) if len(a) > 1 else 0.0 for m, a in table.items()}
    return {"mean": {m: float(a.mean()) for m, a in table.items()}, "std": spread,
            "min": {m: float(a.min()) for m, a in table.items()}, "max": {m: float(a.max()) for m, a in table.items()},
            "fusion_minus_best_single": margins, "mean_margin": float(np.mean(margins))}


def format_ablation(result: dict) -> str:
    s = result["summary"]
    lines = ["Held-out macro F1 (%) per seed; last column: fusion minus the better single modality.", "",
             "| seed | fusion | visual only | tactile only | fusion - best single |", "|---|---|---|---|---|"]
    for (seed, v), margin in zip(result["f1"].items(), s["fusion_minus_best_single"]):
        lines.append(f"| {seed} | {100 * v['fusion']:.1f} | {100 * v['visual']:.1f} | {100 * v['tactile']:.1f} | {margin:+.1f} |")
    lines.append("| **mean +- std** | " + " | ".join(f"**{s['mean'][m]:.1f}** +- {s['std'][m]:.1f}" for m in MODALITIES)
                 + f" | {s['mean_margin']:+.1f} |")
    lines.append("| min - max | " + " | ".join(f"{s['min'][m]:.1f} - {s['max'][m]:.1f}" for m in MODALITIES) + " | |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m graspstate.app.ablation", description=__doc__.split("\n")[0])
    parser.add_argument("--config", help="a demo config YAML (DemoConfig keys)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--out", default="runs/ablation")
    args = parser.parse_args(argv)
    base = DemoConfig.from_yaml(args.config, progress=False) if args.config else DemoConfig(progress=False)
    result = run_ablation(base, args.seeds, args.out)
    print(format_ablation(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
