"""The main job's report: one self-contained folder with ``report.md`` and its PNGs.

Sections: dataset summary, metrics of each modality variant on the held-out objects, confusion
matrices, the modality comparison, the closed-loop curves (the paper's Figs. 7-8) and success rates
per controller and start. Every figure is copied or drawn into the report folder, so the folder
can be moved or attached as a whole.
"""

from __future__ import annotations

import datetime
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from graspstate import atomic
from graspstate.control.experiments import summary_markdown
from graspstate.data.summary import summarize
from graspstate.domain import LABELS


def _pyplot():
    # lazy: choosing the headless backend is a process-wide setting, made only when a plot is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> str:
    try:
        atomic.write_file(path, lambda tmp: fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png"))
    finally:
        _pyplot().close(fig)
    return path.name


def _copy(src: Path | str, dst: Path) -> str:
    atomic.copy_file(src, dst)
    return dst.name


def plot_dataset(rows: Sequence[Any], held: Sequence[str], path: Path) -> str:
    """Stacked bars of cases per label per object (held-out objects marked with *)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(max(5.0, 0.55 * len(rows) + 2), 3.2))
    names = [f"{r.object}*" if r.object in held else r.object for r in rows]
    bottom = np.zeros(len(rows))
    for k, label in enumerate(LABELS):
        counts = np.array([r.cases_per_label[k] for r in rows], float)
        ax.bar(names, counts, bottom=bottom, label=label, color=f"C{k}")
        bottom += counts
    ax.set_ylabel("cases")
    ax.set_title("simulated dataset: cases per label (* held out)", fontsize=10)
    ax.legend(fontsize=7)
    ax.tick_params(axis="x", rotation=45, labelsize=7)
    fig.tight_layout()
    return _save(fig, path)


def grouped_bars(groups: Sequence[str], series: dict[str, Sequence[float]], ylabel: str, title: str,
                 path: Path) -> str:
    """Percent bars, one group per x label and one bar per series (values in [0, 1])."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    x = np.arange(len(groups))
    width = 0.8 / max(len(series), 1)
    for k, (name, values) in enumerate(series.items()):
        ax.bar(x + (k - (len(series) - 1) / 2) * width, [100 * v for v in values], width, label=name)
    ax.set_xticks(x, list(groups), fontsize=8)
    ax.set_ylim(0, 100)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def plot_modalities(variants: Sequence[dict], path: Path) -> str:
    """Held-out precision / recall / F1 per modality (the paper's Table V)."""
    series = {name: [v["evaluation"]["metrics"][name] for v in variants] for name in ("precision", "recall", "f1")}
    return grouped_bars([v["modality"] for v in variants], series, "% (macro, held-out objects)",
                        "modality comparison", path)


def plot_success(summary: Sequence[dict], path: Path) -> str:
    """Success rate per controller, one bar per start."""
    controllers = sorted({r["controller"] for r in summary}, key=lambda c: (c != "hold", c))
    series = {}
    for start in sorted({r["start"] for r in summary}):
        rate = {r["controller"]: r["success_rate"] for r in summary if r["start"] == start}
        series[f"{start} start"] = [rate.get(c, np.nan) for c in controllers]
    return grouped_bars(["without adjustment" if c == "hold" else c for c in controllers], series,
                        "success rate (%)", "closed loop on held-out objects", path)


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f}"


def _dataset_section(data: Path, held: Sequence[str], out: Path) -> list[str]:
    rows = summarize(data)
    lines = ["## Dataset", "", f"Simulated GSA layout at `{data}`.", "",
             "| object | split | cases | sliding | appropriate | excessive | camera frames | tactile frames |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        vf = f"{min(r.visual_frames)}-{max(r.visual_frames)}" if r.visual_frames else "–"
        tf = f"{min(r.tactile_frames)}-{max(r.tactile_frames)}" if r.tactile_frames else "–"
        lines.append(f"| {r.object} | {'test' if r.object in held else 'train/val'} | {sum(r.cases_per_label)} | "
                     + " | ".join(str(c) for c in r.cases_per_label) + f" | {vf} | {tf} |")
    totals = np.sum([r.cases_per_label for r in rows], axis=0) if rows else np.zeros(3, int)
    lines += [f"| **total** | | {int(totals.sum())} | " + " | ".join(str(int(c)) for c in totals) + " | | |", ""]
    if rows:
        lines += [f"![cases per label]({plot_dataset(rows, held, out / 'dataset.png')})", ""]
    return lines


def _model_section(variants: Sequence[dict], out: Path) -> list[str]:
    lines = ["## Grasp state assessment on held-out objects", "",
             "Macro averages over the three classes (the paper's convention); windows of the held-out objects only.", "",
             "| model | modality | accuracy | precision | recall | F1 | params (M) | latency (ms) | best epoch | train (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for v in variants:
        ev = v["evaluation"]
        m, cost = ev["metrics"], ev.get("cost", {})
        lines.append(f"| {ev.get('model', '')} | {v['modality']} | {_pct(m['accuracy'])} | {_pct(m['precision'])} | "
                     f"{_pct(m['recall'])} | {_pct(m['f1'])} | {cost.get('params_m', float('nan')):.3f} | "
                     f"{cost.get('latency_ms', float('nan')):.2f} | {v['best_epoch']} | {v['train_seconds']:.0f} |")
    for v in variants:
        if v.get("experts"):
            weight = v.get("tactile_weight")
            how = ("chosen on the validation split" if v.get("tactile_weight_source") == "validation"
                   else "`fusion_tactile_weight`")
            lines += ["", f"The {v['modality']} variant is `compact_experts` (`models.experts`): the visual and the tactile "
                      f"variants' log-probabilities added, the tactile one weighted by {weight} ({how}); "
                      "assembled from their trained weights, so it has no training of its own."]
    for v in variants:
        real = v.get("real")
        if real:
            lines += ["", f"### Sim-to-real: the {v['modality']}-only model (trained on simulated data only) on real recordings", "",
                      f"Every window of `{real['data']}` (raw-tactile CSVs of the real rig), beside the held-out "
                      "simulated objects; chance is 33 %.", "",
                      "| data | windows | accuracy | F1 |", "|---|---|---|---|",
                      f"| held-out simulated objects | {v['evaluation']['metrics']['count']} | "
                      f"{_pct(v['evaluation']['metrics']['accuracy'])} | {_pct(v['evaluation']['metrics']['f1'])} |"]
            for obj, m in real["per_object"].items():
                lines.append(f"| real {obj} | {m['count']} | {_pct(m['accuracy'])} | {_pct(m['f1'])} |")
            lines.append(f"| **real, all** | {real['metrics']['count']} | {_pct(real['metrics']['accuracy'])} | "
                         f"**{_pct(real['metrics']['f1'])}** |")
    lines += ["", f"![modality comparison]({plot_modalities(variants, out / 'modalities.png')})", "",
              "### Confusion matrices (normalised per true class)", ""]
    for v in variants:
        png = v["evaluation"].get("confusion_png")
        if png and Path(png).is_file():
            name = _copy(png, out / f"confusion_{v['modality']}.png")
            lines.append(f"![{v['modality']}]({name})")
    return lines + [""]


def _latency_line(trials: Sequence[dict]) -> str:
    medians = [r["median_latency_ms"] for r in trials if r.get("median_latency_ms") is not None]
    if not medians:
        return ""
    return (f"Assessor latency per camera tick (window build + preprocessing + model, one torch thread): "
            f"median of the trials' medians {np.median(medians):.2f} ms, worst trial median {max(medians):.2f} ms.\n")


def _control_section(batch: dict, out: Path) -> list[str]:
    summary = batch["summary"]
    lines = ["## Closed-loop grasp adjustment (paper section IV-C)", "",
             f"Model in the loop: **{batch.get('model', 'fusion')}**"
             + (f" ({batch['model_reason']})" if batch.get("model_reason") else "") + ". "
             "It assesses every camera tick; the controller adjusts width and force at once. *hold* = "
             "without adjustment. *paper* is the rule as printed (excessive -> w+1, f+1: raises force on a "
             "crushing grasp), *paper-corrected* lowers force instead (w+1, f-1), *adaptive* halves its steps "
             "on every sliding/excessive flip, acts only on a state seen on two consecutive ticks, holds after "
             "each release, probes a grasp read as appropriate (releases it a little, at most a few times, "
             "until the first slip or until the object no longer pushes the fingers open; past the measured "
             "finger gap while no crush has been read) and respects the gripper's limits.", "",
             "Success (at the end of the trial): the object is carried, not slipping, and squeezed no more than "
             "its damage limit. Clean: the physics label of the whole trial is appropriate (never slipped, never "
             "crushed). Time to appropriate: from the first tick until the true state is appropriate for good. "
             "Predicted = true: share of assessed ticks during lift and hold.", "", summary_markdown(summary),
             _latency_line(batch["trials"]),
             f"![success rates]({plot_success(summary, out / 'success.png')})", "",
             "### Per trial", "",
             "| object | start | draw | controller | success | clean | time to appropriate (s) | predicted = true | "
             "final width (mm) | final force (N) | physics label |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in batch["trials"]:
        t = "–" if r["time_to_appropriate_s"] is None else f"{r['time_to_appropriate_s']:.2f}"
        lines.append(f"| {r['object']} | {r['start']} | {r.get('draw', 0)} | {r['controller']} | {'yes' if r['success'] else 'no'} | "
                     f"{'yes' if r['clean'] else 'no'} | {t} | {_pct(r['agreement'])} | {r['final_width_mm']:.1f} | "
                     f"{r['final_force_n']:.1f} | {r['label']} |")
    lines += ["", "### Control curves (solid: with adjustment, dashed: without)", ""]
    for png in batch["pngs"]:
        lines += [f"![{Path(png).stem}]({_copy(png, out / f'control_{Path(png).name}')})", ""]
    return lines


def write_report(out: Path | str, *, config: dict, data: Path, data_cached: bool, held_out: Sequence[str],
                 variants: Sequence[dict], batch: dict, elapsed_s: float) -> Path:
    """Write ``<out>/report.md`` (atomically) and its PNGs; returns the markdown path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# graspstate demo report", "",
             f"Generated {when} in {elapsed_s / 60:.1f} min; dataset {'reused from cache' if data_cached else 'simulated'}; "
             f"held-out objects: {', '.join(held_out)}.", "",
             "Settings: " + ", ".join(f"`{k}={v}`" for k, v in config.items() if k not in ("progress",)), ""]
    lines += _dataset_section(Path(data), held_out, out)
    lines += _model_section(variants, out)
    lines += _control_section(batch, out)
    return atomic.write_text(out / "report.md", "\n".join(lines) + "\n")
