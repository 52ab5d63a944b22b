"""``graspstate compare SIM_ROOT REAL_ROOT``: does the simulated pad look like the real one?

Per label, the statistics of :func:`graspstate.sim.sensor_fit.trial_statistics` (mean x/y/z,
x early -> late, channels reading 0 throughout, saturated share, spread of x over the taxels,
row-to-row noise) plus the clock (rows per trial, step between rows), averaged per object, then
over objects. For each statistic the real objects' range (min-max over objects) widened by 25 % of
its width on both sides is the acceptance band; early->late trends must have the same sign.

Summary distance: the mean over labels and statistics of ``|sim - real| / (|sim| + |real|)``
(0 = identical, 1 = unrelated); it weighs every statistic alike whatever its unit.

Writes ``compare.md``, ``compare.json`` and ``compare_timecourse.png`` (per label, the three axes'
mean over the taxels against the share of the trial, simulated beside real).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from graspstate import atomic
from graspstate.data.layout import LABELS, list_cases
from graspstate.data.sources import tactile_stream
from graspstate.sim.sensor_fit import trial_statistics

WIDEN = 0.25
COURSE_POINTS = 40
STATS = ("mean_x", "mean_y", "mean_z", "x_early", "x_late", "x_trend", "zero_channels", "saturated_share",
         "x_taxel_std", "x_top_share", "noise_x", "noise_y", "noise_z", "rows", "step_ms")


def case_statistics(counts: np.ndarray, times: np.ndarray) -> dict[str, float]:
    """The compared statistics of one case (``counts`` uint8 [N, 4, 4, 3], ``times`` ms)."""
    st = trial_statistics(np.asarray(counts).reshape(len(counts), 16, 3))
    out = {f"mean_{a}": st["mean"][i] for i, a in enumerate("xyz")}
    out.update({k: st[k] for k in ("x_early", "x_late", "zero_channels", "saturated_share", "x_taxel_std", "x_top_share")})
    out["x_trend"] = st["x_late"] - st["x_early"]
    out.update({f"noise_{a}": st["step_noise_counts"][i] for i, a in enumerate("xyz")})
    out["rows"] = float(len(counts))
    out["step_ms"] = float(np.diff(times).mean()) if len(times) > 1 else float("nan")
    return out


def time_course(counts: np.ndarray) -> np.ndarray:
    """Mean over the taxels per axis, resampled to ``COURSE_POINTS`` over the trial: [P, 3] in [0, 1]."""
    v = np.asarray(counts, np.float64).reshape(len(counts), 16, 3).mean(axis=1) / 255.0
    src = np.linspace(0.0, 1.0, len(v))
    dst = np.linspace(0.0, 1.0, COURSE_POINTS)
    return np.stack([np.interp(dst, src, v[:, a]) for a in range(3)], axis=1)


def summarise(root: os.PathLike | str) -> dict:
    """Per label: per-object means of every statistic, their mean over objects, and the time course."""
    per = {}
    for ref in list_cases(root):
        counts, times = tactile_stream(ref)
        per.setdefault(ref.label, {}).setdefault(ref.object, []).append((case_statistics(counts, times), time_course(counts)))
    out = {}
    for label, objects in sorted(per.items()):
        by_object = {obj: {k: float(np.mean([s[k] for s, _ in items])) for k in STATS} for obj, items in objects.items()}
        courses = np.concatenate([[c for _, c in items] for items in objects.values()])
        out[LABELS[label]] = {
            "cases": sum(len(v) for v in objects.values()),
            "objects": by_object,
            "mean": {k: float(np.mean([o[k] for o in by_object.values()])) for k in STATS},
            "course": courses.mean(axis=0).tolist(),
        }
    return out


def compare(sim_root: os.PathLike | str, real_root: os.PathLike | str) -> dict:
    """Side-by-side statistics, acceptance bands, trend signs and the summary distance."""
    sim, real = summarise(sim_root), summarise(real_root)
    rows, distances = [], []
    for label in LABELS:
        if label not in sim or label not in real:
            continue
        for key in STATS:
            s = sim[label]["mean"][key]
            r = real[label]["mean"][key]
            values = [o[key] for o in real[label]["objects"].values()]
            lo, hi = min(values), max(values)
            pad = WIDEN * (hi - lo)
            d = abs(s - r) / (abs(s) + abs(r)) if abs(s) + abs(r) > 0 else 0.0
            distances.append(d)
            row = {"label": label, "statistic": key, "sim": s, "real": r, "real_min": lo, "real_max": hi,
                   "inside": bool(lo - pad <= s <= hi + pad), "distance": d}
            if key == "x_trend":
                row["same_sign"] = bool(np.sign(s) == np.sign(r))
            rows.append(row)
    means = [r for r in rows if r["statistic"].startswith("mean_")]
    return {
        "sim_root": str(sim_root), "real_root": str(real_root), "rows": rows,
        "summary_distance": float(np.mean(distances)) if distances else float("nan"),
        "means_inside": sum(r["inside"] for r in means), "means_total": len(means),
        "trends_same_sign": sum(r.get("same_sign", False) for r in rows if r["statistic"] == "x_trend"),
        "trends_total": sum(1 for r in rows if r["statistic"] == "x_trend"),
        "courses": {"sim": {k: v["course"] for k, v in sim.items()}, "real": {k: v["course"] for k, v in real.items()}},
        "cases": {"sim": {k: v["cases"] for k, v in sim.items()}, "real": {k: v["cases"] for k, v in real.items()}},
    }


def format_markdown(result: dict) -> str:
    lines = [f"# Simulated vs real tactile statistics", "",
             f"sim: `{result['sim_root']}` ({result['cases']['sim']}), real: `{result['real_root']}` ({result['cases']['real']})", "",
             f"Summary distance (mean |sim - real| / (|sim| + |real|)): **{result['summary_distance']:.3f}**; "
             f"per-label means inside the real objects' range widened by {int(100 * WIDEN)} %: "
             f"{result['means_inside']} / {result['means_total']}; early->late trends of the same sign: "
             f"{result['trends_same_sign']} / {result['trends_total']}.", "",
             "| label | statistic | sim | real (mean of objects) | real objects' range | inside | distance |",
             "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        ok = "yes" if r["inside"] else "**no**"
        if "same_sign" in r:
            ok += ", same sign" if r["same_sign"] else ", **sign differs**"
        lines.append(f"| {r['label']} | {r['statistic']} | {r['sim']:.4g} | {r['real']:.4g} | "
                     f"{r['real_min']:.4g} - {r['real_max']:.4g} | {ok} | {r['distance']:.3f} |")
    lines += ["", "Values are tactile pixel / 255 except zero_channels (of 48), noise (counts, mean |row-to-row "
              "change|), rows (per trial) and step_ms (between rows).", ""]
    return "\n".join(lines)


def plot_courses(result: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    labels = [l for l in LABELS if l in result["courses"]["sim"] and l in result["courses"]["real"]]
    fig, axes = plt.subplots(1, max(1, len(labels)), figsize=(4.2 * max(1, len(labels)), 3.4), squeeze=False)
    t = np.linspace(0, 1, COURSE_POINTS)
    colours = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}
    for ax, label in zip(axes[0], labels):
        sim, real = np.array(result["courses"]["sim"][label]), np.array(result["courses"]["real"][label])
        for i, a in enumerate("xyz"):
            ax.plot(t, real[:, i], color=colours[a], lw=2, label=f"real {a}")
            ax.plot(t, sim[:, i], color=colours[a], lw=1.5, ls="--", label=f"sim {a}")
        ax.set_title(label)
        ax.set_xlabel("share of the trial")
        ax.set_ylim(0, 1)
    axes[0][0].set_ylabel("mean over taxels (pixel / 255)")
    axes[0][-1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return path


def run_compare(sim_root: os.PathLike | str, real_root: os.PathLike | str, out: os.PathLike | str) -> dict:
    """Compare and write ``compare.md`` / ``compare.json`` / ``compare_timecourse.png`` into ``out``."""
    from graspstate.data.jsonio import write_json, write_text

    result = compare(sim_root, real_root)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    png = out / "compare_timecourse.png"
    atomic.write_file(png, lambda tmp: plot_courses(result, tmp))
    result["timecourse_png"] = str(png)
    write_json(out / "compare.json", result)
    write_text(out / "compare.md", format_markdown(result) + f"\n![time courses]({png.name})\n")
    return result
