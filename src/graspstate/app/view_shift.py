"""The paper's stated limitation, measured: a model trained at one camera view, tested at moved ones.

Two training regimes on the demo's dataset settings: the camera fixed at its nominal pose, and the
camera pose jittered per trial (``TrialConfig.view_jitter``, ranges in ``sim/camera.yaml``). Both are
scored on the held-out objects simulated again with the camera moved by fixed shifts (the same
trials, presets and physics: only the camera differs, since the look has its own random stream).

``python -m graspstate.app.view_shift [--config demo.yaml] [--out DIR] [--modalities visual fusion]``
writes ``DIR/view_shift.json`` and ``DIR/view_shift.md``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from graspstate.app.demo import DemoConfig, choose_objects, simulate_cached, train_variant
from graspstate.app.scoring import score_run_on
from graspstate.atomic import write_text as atomic_write_text

# The shifted test views (TrialConfig camera_* fields): each at the edge of camera.yaml's jitter
# ranges, so the randomised regime has seen views this far from nominal, the fixed one has not.
VIEWS: dict[str, dict[str, float]] = {
    "nominal": {},
    "pitch +8 deg": {"camera_pitch_deg": 8.0},
    "pitch -8 deg": {"camera_pitch_deg": -8.0},
    "roll +8 deg": {"camera_roll_deg": 8.0},
    "moved 12 mm (x, -y, +z)": {"camera_dx_mm": 12.0, "camera_dy_mm": -12.0, "camera_dz_mm": 12.0},
}
REGIMES = {"fixed view": 0.0, "randomised view": 1.0}


def _regime_config(base: DemoConfig, out: Path, name: str, jitter: float, modalities: Sequence[str]) -> DemoConfig:
    slug = name.replace(" ", "_")
    trial = {**base.trial, "view_jitter": jitter}
    return replace(base, out=str(out / slug), data_cache=_data_cache(base, out), trial=trial, modalities=tuple(modalities))


def _data_cache(base: DemoConfig, out: Path) -> str:
    """Datasets live in ``base.data_cache`` when set (so a demo's dataset and runs are reused), else ``out/data``."""
    return base.data_cache or str(out / "data")


def run_view_shift(base: DemoConfig, out: Path | str, modalities: Sequence[str] = ("visual", "fusion"),
                   views: dict[str, dict[str, float]] = VIEWS, regimes: dict[str, float] = REGIMES) -> dict:
    """Train each regime, score each run at each view; returns (and writes) the table."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    objects, held = choose_objects(base)
    # every regime's config first: a bad one (e.g. view_jitter out of range) fails before any training
    configs = {name: _regime_config(base, out, name, jitter, modalities) for name, jitter in regimes.items()}
    runs: dict[str, dict[str, str]] = {}
    for name, cfg in configs.items():
        data, _ = simulate_cached(cfg, objects, held)
        trained: dict = {}
        runs[name] = {m: train_variant(cfg, data, held, m, trained)["run"] for m in modalities}
        print(f"      trained {name}: {', '.join(modalities)}", flush=True)
    scores: dict[str, dict[str, dict[str, float]]] = {r: {m: {} for m in modalities} for r in regimes}
    for view, shift in views.items():
        vcfg = replace(base, data_cache=_data_cache(base, out), trial={**base.trial, "view_jitter": 0.0, **shift})
        # the nominal view is the fixed regime's own dataset; a shifted view needs the held-out objects only
        data, _ = simulate_cached(vcfg, objects if not shift else list(held), held)
        for regime in regimes:
            for m in modalities:
                scores[regime][m][view] = score_run_on(runs[regime][m], data, held).f1
        print(f"      {view}: " + ", ".join(f"{r} {m} {100 * scores[r][m][view]:.1f}" for r in regimes for m in modalities),
              flush=True)
    result = {"held_out": held, "views": views, "regimes": regimes, "runs": runs, "f1": scores, "seed": base.seed}
    atomic_write_text(out / "view_shift.json", json.dumps(result, indent=1) + "\n")
    atomic_write_text(out / "view_shift.md", format_view_shift(result))
    return result


def format_view_shift(result: dict) -> str:
    """Markdown: held-out macro F1 per view, regime and modality, and each view's gap to nominal."""
    views = list(result["views"])
    lines = [f"Held-out objects ({', '.join(result['held_out'])}), seed {result['seed']}: macro F1 (%) per camera view; "
             "in brackets the difference to the nominal (training) view.", "",
             "| regime | model | " + " | ".join(views) + " | worst gap |", "|---|---|" + "---|" * (len(views) + 1)]
    for regime, per_model in result["f1"].items():
        for model, per_view in per_model.items():
            ref = per_view[views[0]]
            cells = [f"{100 * per_view[views[0]]:.1f}"]
            cells += [f"{100 * per_view[v]:.1f} ({100 * (per_view[v] - ref):+.1f})" for v in views[1:]]
            worst = min(100 * (per_view[v] - ref) for v in views[1:]) if len(views) > 1 else 0.0
            lines.append(f"| {regime} | {model} | " + " | ".join(cells) + f" | {worst:+.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m graspstate.app.view_shift", description=__doc__.split("\n")[0])
    parser.add_argument("--config", help="a demo config YAML (DemoConfig keys) for the dataset and training settings")
    parser.add_argument("--out", default="runs/view-shift")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--modalities", nargs="+", default=["visual", "fusion"])
    parser.add_argument("--jitter", type=float, default=REGIMES["randomised view"],
                        help="the randomised regime's view_jitter (1: camera.yaml's ranges; 1.5: half as wide again, "
                             "so the shifted views lie inside the training views)")
    args = parser.parse_args(argv)
    if not args.jitter > 0:
        parser.error(f"--jitter must be > 0, got {args.jitter}")
    overrides = {"progress": False, **({"seed": args.seed} if args.seed is not None else {})}
    base = DemoConfig.from_yaml(args.config, **overrides) if args.config else DemoConfig(**overrides)
    result = run_view_shift(base, args.out, args.modalities, regimes={**REGIMES, "randomised view": args.jitter})
    print(format_view_shift(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
