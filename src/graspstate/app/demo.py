"""``graspstate demo``: the main job, end to end on a fresh machine, on simulated data.

Stages (each prints its progress and time):

1. simulate a small GSA dataset in the simulator (cached: a second run with the same data settings
   reuses it; the folder name is a hash of those settings, so changing them never mixes datasets);
2. train the compact model with visual-tactile fusion and its visual-only and tactile-only
   variants, splitting by object (held-out test objects, validation drawn from the training ones);
3. evaluate each on the held-out objects (metrics, confusion matrices, size, latency);
4. run the closed-loop experiments on the held-out objects, both starts, every controller and
   without adjustment, with the variant of best validation F1 (or the one the config names; the
   test split never chooses);
5. write one markdown report with PNGs and print where it is.

The scale is :class:`DemoConfig` (defaults sized for <= 15 minutes on a 2-core CPU; tests run it
tiny). It loads from YAML with :meth:`DemoConfig.from_yaml`.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from graspstate.app.report import write_report
from graspstate.config import Config, ConfigError, option
from graspstate.atomic import write_text as atomic_write_text
from graspstate.control.experiments import DEFAULT_CONTROLLERS, STARTS, ExperimentConfig, run_batch
from graspstate.control.policies import list_controllers
from graspstate.domain import MODALITIES
from graspstate.runs import load_run
from graspstate.sim.camera import camera_ranges
from graspstate.sim.generate import GenerateOptions, simulate
from graspstate.sim.objects import load_catalogue
from graspstate.sim.sensors import PadRedraw
from graspstate.sim.trial import TrialConfig
from graspstate.training.api import train
from graspstate.training.config import TrainConfig
from graspstate.training.data_setup import build_run_data
from graspstate.training.evaluate import evaluate_run
# TrialConfig settings of the demo's simulated trials (``DemoConfig.trial`` overrides them): a
# procedural photo-like texture on every object instead of the checker, whose sharp squares make
# any slip trivially visible (issue 15; ``random_colours`` colours the checker when
# ``photo_textures`` is set to 0), and +-10 % depth/height, so the visual model cannot tell the
# training objects apart by their look and has to read squeeze and slip (docs/control.md, "The main
# job", and docs/results/camera.md, session 11, have the measurements).
DEMO_TRIAL = {"random_colours": 1.0, "size_jitter": 0.1, "photo_textures": 1.0}
DATA_STAMP = "demo_data.json"
# the experts' tactile weights tried on the validation split (DemoConfig.fusion_tactile_weight null);
# 0 is left out: the fusion variant always uses both streams
FUSION_WEIGHTS = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)


@dataclass(frozen=True)
class DemoConfig(Config):
    """Scale of the main job. ``train_objects`` objects (besides the held-out ones) are simulated.

    Why the defaults are what they are (with the figures that chose them): docs/control.md.
    """

    out: str = option("runs/demo", "output folder: data, runs, control, report")
    data_cache: str | None = option(None, "folder of the simulated datasets (default: <out>/data)")
    # data
    held_out: tuple[str, ...] | None = option(None, "held-out test objects (default: the catalogue's three)")
    train_objects: int = option(13, "catalogue objects (in order) used for training + validation", min=1)
    val_objects: int = option(2, "of those, objects drawn for validation", min=0)
    trials_per_object: int = option(24, "simulated trials per object", min=3)
    image_size: int = option(48, "camera frame side in pixels: as rendered, and as the models' input", min=1)
    workers: int = option(2, "simulation worker processes", min=1)
    trial: dict[str, Any] = option(default_factory=dict, help="sim.trial.TrialConfig fields over the demo's own")
    # training
    model: str = option("compact_c3d", "registered model trained in every modality")
    model_width: int = option(8, "the model's width option", min=1)
    model_options: dict[str, Any] = option(default_factory=lambda: {"modality_dropout": 0.4},
                                           help="further model options (the runs' model_config)")
    modalities: tuple[str, ...] = option(MODALITIES, "modality variants trained", choices=MODALITIES)
    epochs: int = option(12, "training epochs per variant (the visual variant's validation F1 still rose at 6)", min=1)
    patience: int = option(4, "early-stopping patience (epochs)", min=0)
    batch_size: int = option(32, "windows per batch", min=1)
    lr: float = option(1e-3, "learning rate", gt=0)
    data_fraction: float = option(0.5, "fraction of each split's windows used per run", gt=0, max=1)
    reference_frame: bool = option(True, "visual and fusion windows start with the frame at the lift start "
                                   "(TrainConfig.reference_frame; beyond the paper: a slip is a pixel per window, "
                                   "the whole slip so far against that frame; docs/results/camera.md)")
    fusion: str = option("experts", "the fusion variant: experts (the visual and tactile variants' log-probabilities "
                         "added, models.experts; one network trained on both leans on the tactile stream that "
                         "separates the training objects) or joint (one compact network on both)",
                         choices=("experts", "joint"))
    fusion_tactile_weight: float | None = option(
        None, "experts: the tactile expert's weight; null: chosen per job on the validation split from FUSION_WEIGHTS "
              "(never the test split; docs/results/camera.md)", min=0)
    start_offset: int | None = option(
        None, "visual frames skipped at the start of every case (default: up to the first frame of the lift)", min=0)
    augment: bool | dict[str, float] = option(
        True, "training-time visual jitter (TrainConfig.augment: VisualAugment fields, true: its defaults, false: off)")
    tactile_norm: str = option("global", "tactile input normalisation of every variant (TrainConfig.tactile_norm): "
                               "global (the training split's per-axis statistics; with the fitted pad's "
                               "gain spreads it scores higher on the real recordings, docs/results/sim-to-real.md) "
                               "or window (each window divided by its load level)", choices=("global", "window"))
    tactile_redraw: float = option(
        0.0, "share of the tactile variant's training windows re-encoded by a freshly drawn simulated pad "
             "(TrainConfig.tactile_redraw; teaches the tactile model that the pad's draw does not matter)", min=0, max=1)
    real_data: str | None = option(None, "real raw-tactile CSV recordings the tactile-only variant is also "
                                   "scored on, per object (default: ../shared/data/gsa-tactile-raw-3obj "
                                   "beside the repository when present; '': none)")
    # closed loop
    closed_loop_model: str = option("prefer-tactile", "modality in the closed loop; best-val: the best validation "
                                    "F1; prefer-tactile: the tactile variant when trained (else best-val). With a "
                                    "reference frame the camera models measure the slip since the lift start or the "
                                    "last grip change: good windows, a poor feedback signal (docs/control.md)")
    controllers: tuple[str, ...] = option(DEFAULT_CONTROLLERS, "controllers run against 'hold'",
                                          choices=tuple(list_controllers()))
    starts: tuple[str, ...] = option(STARTS, "closed-loop starting presets", choices=STARTS)
    loop_draws: int = option(4, "closed-loop trials per held-out object and start, each with its own scene and "
                             "sensor draw (ExperimentConfig.draws; one draw decides little, docs/control.md)", min=1)
    control: dict[str, Any] = option(default_factory=dict, help="control.experiments.ExperimentConfig overrides")
    seed: int = option(0, "seed of data, split, training and closed loop", min=0)
    progress: bool = option(True, "progress bars")

    def validate(self) -> None:
        if self.val_objects >= self.train_objects:
            raise ConfigError(f"DemoConfig.val_objects must be 0..train_objects-1 ({self.train_objects - 1}), "
                              f"got {self.val_objects!r}")
        for name in ("modalities", "starts", "controllers"):
            if not getattr(self, name):
                raise ConfigError(f"DemoConfig.{name}: empty; expected at least one")
        if self.closed_loop_model not in ("best-val", "prefer-tactile") and self.closed_loop_model not in self.modalities:
            raise ConfigError(f"DemoConfig.closed_loop_model must be 'best-val', 'prefer-tactile' or one of the trained "
                              f"modalities {list(self.modalities)}, got {self.closed_loop_model!r}")
        if self.fusion == "experts" and self.fusion_tactile_weight is None and self.val_objects == 0:
            raise ConfigError("DemoConfig.fusion_tactile_weight: null (chosen on validation) needs val_objects >= 1; "
                              "set a weight or validation objects")
        if {"width", "modality"} & set(self.model_options):
            raise ConfigError("DemoConfig.model_options: expected a mapping of model options other than width and "
                              f"modality (set model_width / modalities), got {self.model_options!r}")
        self.trial_config()  # unknown or bad trial / control / augment settings fail here, before any work
        TrainConfig(augment=self.augment)
        self.experiment_config()

    def trial_config(self) -> TrialConfig:
        known = {f.name for f in fields(TrialConfig)}
        unknown = sorted(set(self.trial) - known)
        if unknown:
            raise ValueError(f"DemoConfig.trial: unknown TrialConfig field(s) {unknown}; valid: {sorted(known)}")
        return TrialConfig(**{**DEMO_TRIAL, **self.trial})

    def window_start_offset(self) -> int:
        """``start_offset``, or the index of the first recorded camera frame at or after the lift start."""
        if self.start_offset is not None:
            return self.start_offset
        trial = self.trial_config()
        first_recorded = math.ceil(trial.record_start_s * trial.camera_hz - 1e-9)
        return max(0, math.ceil(trial.lift_start_s * trial.camera_hz - 1e-9) - first_recorded)

    def experiment_config(self) -> ExperimentConfig:
        return ExperimentConfig.from_dict({"seed": self.seed, "camera_size": self.image_size, "draws": self.loop_draws,
                                           **self.control},
                                          source="DemoConfig.control")

    def data_key(self, objects: list[str], held_out: list[str]) -> dict[str, Any]:
        """Everything that decides the simulated dataset (its cache key)."""
        # the whole trial config (not only the overrides): a change of the simulator's defaults,
        # e.g. its tactile sensor model, must not reuse a dataset made with the old ones
        # and the data files the simulator reads: the objects' catalogue entries and camera.yaml's ranges
        catalogue = load_catalogue()
        key = {"objects": objects, "held_out": held_out, "trials_per_object": self.trials_per_object,
                "image_size": self.image_size, "trial": asdict(self.trial_config()), "seed": self.seed,
                "object_specs": {name: asdict(catalogue.get(name)) for name in objects},
                "camera": asdict(camera_ranges())}
        return json.loads(json.dumps(key))  # as the stamp stores it (tuples as lists), so the two compare equal


class _Stages:
    """Numbered stage headers with elapsed time, so a long run shows where it is."""

    def __init__(self, total: int):
        self.total, self.index, self.started = total, 0, time.perf_counter()

    def __call__(self, title: str) -> None:
        self.index += 1
        print(f"[{self.index}/{self.total}] {title}  (t = {time.perf_counter() - self.started:.0f} s)", flush=True)

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.started


def choose_objects(config: DemoConfig) -> tuple[list[str], list[str]]:
    """(all simulated objects, held-out objects): held-out first, then the first training objects."""
    catalogue = load_catalogue()
    held = list(config.held_out if config.held_out is not None else catalogue.held_out)
    for name in held:
        catalogue.get(name)
    train = [n for n in catalogue.objects if n not in held][: config.train_objects]
    if len(train) < config.train_objects:
        raise ValueError(f"DemoConfig.train_objects={config.train_objects}, but the catalogue has only {len(train)} "
                         "objects besides the held-out ones")
    return sorted(train + held), held


def simulate_cached(config: DemoConfig, objects: list[str], held: list[str]) -> tuple[Path, bool]:
    """The simulated dataset for ``config``: reused when its stamp matches, else generated (resumably)."""
    key = config.data_key(objects, held)
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:10]
    root = Path(config.data_cache or Path(config.out) / "data") / f"sim-{digest}"
    stamp = root / DATA_STAMP
    if stamp.is_file() and json.loads(stamp.read_text()).get("key") == key:
        return root, True
    options = GenerateOptions(trials_per_object=config.trials_per_object, seed=config.seed, workers=config.workers,
                              image_size=config.image_size, held_out=tuple(held), progress=config.progress)
    simulate(root, objects, options, config.trial_config())
    atomic_write_text(stamp, json.dumps({"key": key}, indent=1) + "\n")
    return root, False


def train_variant(config: DemoConfig, data: Path, held: list[str], modality: str,
                  trained: dict[str, dict] | None = None) -> dict[str, Any]:
    """Train one modality variant into ``<out>/runs/<model>_<modality>`` and evaluate it on held-out objects
    (fusion with ``config.fusion == "experts"``: assembled from the visual and tactile variants).
    ``trained``: the variants already done in this job, by modality (filled here), so each is
    trained and evaluated once."""
    trained = {} if trained is None else trained
    if modality not in trained:
        trained[modality] = (compose_experts(config, data, held, trained) if modality == "fusion" and config.fusion == "experts"
                             else _train_one(config, data, held, modality))
    return trained[modality]


def _train_one(config: DemoConfig, data: Path, held: list[str], modality: str) -> dict[str, Any]:
    tc = TrainConfig.from_dict({
        "model": config.model,
        "model_config": {**config.model_options, "width": config.model_width, "modality": modality},
        "data": str(data), "image_size": config.image_size, "test_objects": list(held),
        "val_count": config.val_objects, "split_seed": config.seed, "epochs": config.epochs,
        "patience": config.patience, "batch_size": config.batch_size, "lr": config.lr, "seed": config.seed,
        "device": "cpu", "amp": False, "data_fraction": config.data_fraction, "augment": config.augment,
        "start_offset": config.window_start_offset(), "tactile_norm": config.tactile_norm,
        "cache_dir": str(data.parent / f"{data.name}-cache"),
        **({"reference_frame": True} if config.reference_frame and modality != "tactile" else {}),
        **({"tactile_redraw": config.tactile_redraw} if config.tactile_redraw and modality != "visual" else {}),
    }, source="demo")
    # one folder per training setting: a finished run is reused (resume returns at once), an
    # interrupted one continues, and a changed setting never collides with an old checkpoint
    digest = hashlib.sha1(json.dumps(tc.to_dict(), sort_keys=True).encode()).hexdigest()[:10]
    run = Path(config.out) / "runs" / f"{config.model}_{modality}-{digest}"
    result = train(tc, run, resume=True, progress=config.progress, tactile_redraw=PadRedraw.for_dataset)
    seconds = sum(r.get("seconds", 0.0) for r in result.history)  # epochs' own time, also when reused
    evaluation = evaluate_run(run, split="test", progress=config.progress)
    return {"modality": modality, "run": str(run), "best_epoch": result.best_epoch, "best_val": result.best_val,
            "epochs_run": len(result.history), "train_seconds": seconds, "evaluation": evaluation}


def compose_experts(config: DemoConfig, data: Path, held: list[str],
                    trained: dict[str, dict] | None = None) -> dict[str, Any]:
    """The fusion variant as a product of the visual and tactile variants (trained first, or reused):
    a run folder like any other (the visual run's config, split and statistics; ``best`` the
    assembled ``compact_experts``), so evaluation, the closed loop and export treat it as one model."""
    from graspstate.models.experts import CompactExperts
    from graspstate.runs import CONFIG_FILE, SPLIT_FILE, STATS_FILE
    from graspstate.training.checkpoints import save_best

    if config.model != "compact_c3d":
        raise ConfigError(f"DemoConfig.fusion: experts needs model compact_c3d, got {config.model!r} (or fusion: joint)")
    trained = {} if trained is None else trained
    runs = {m: Path(train_variant(config, data, held, m, trained)["run"]) for m in ("visual", "tactile")}
    texts = {name: {m: (runs[m] / name).read_text() for m in runs} for name in (STATS_FILE, SPLIT_FILE)}
    if any(json.loads(t["visual"]) != json.loads(t["tactile"]) for t in texts.values()):
        raise RuntimeError(f"{runs['visual']} and {runs['tactile']}: the experts were trained on other splits or "
                           "statistics; they cannot be combined")
    weight = config.fusion_tactile_weight
    digest = hashlib.sha1(json.dumps([r.name for r in runs.values()] + [weight]).encode()).hexdigest()[:10]
    run = Path(config.out) / "runs" / f"compact_experts_fusion-{digest}"
    visual_cfg = TrainConfig.from_yaml(runs["visual"] / CONFIG_FILE)
    fused_cfg = visual_cfg.replace(model="compact_experts", model_config={
        **visual_cfg.model_config, "modality": "fusion", "tactile_weight": 0.5 if weight is None else weight})
    choice_file = run / "tactile_weight.json"
    if not (run / CONFIG_FILE).is_file():  # assembled once; the config is written last, so a killed one is redone
        run.mkdir(parents=True, exist_ok=True)
        for name, text in texts.items():
            atomic_write_text(run / name, text["visual"])
        loaded = {m: load_run(runs[m]).model for m in runs}
        experts = CompactExperts.from_experts(loaded["visual"], loaded["tactile"], fused_cfg.model_config["tactile_weight"])
        if weight is None:
            val_set = build_run_data(fused_cfg, run_dir=run, progress=config.progress).val
            weight, scores = choose_tactile_weight(experts, val_set)
            experts = CompactExperts.from_experts(loaded["visual"], loaded["tactile"], weight)
            fused_cfg = fused_cfg.replace(model_config={**fused_cfg.model_config, "tactile_weight": weight})
            atomic_write_text(choice_file, json.dumps({"tactile_weight": weight, "split": "val",
                                                       "val_f1": {str(w): f for w, f in scores.items()}}, indent=1))
        save_best(run, experts)
        atomic_write_text(run / CONFIG_FILE, fused_cfg.to_yaml())
    val = evaluate_run(run, split="val", progress=config.progress)["metrics"]
    evaluation = evaluate_run(run, split="test", progress=config.progress)
    chosen = TrainConfig.from_yaml(run / CONFIG_FILE).model_config["tactile_weight"]
    return {"modality": "fusion", "run": str(run), "best_epoch": "experts", "best_val": val, "epochs_run": 0,
            "train_seconds": 0.0, "evaluation": evaluation, "tactile_weight": chosen,
            "tactile_weight_source": "validation" if choice_file.is_file() else "config",
            "experts": {m: str(r) for m, r in runs.items()}}


def choose_tactile_weight(experts, dataset, weights: tuple[float, ...] = FUSION_WEIGHTS,
                          batch_size: int = 128) -> tuple[float, dict[float, float]]:
    """The tactile weight of best macro F1 on ``dataset`` (the validation split, never the test one)
    and every weight's F1; the experts' log-probabilities are computed once. Ties: the smaller weight."""
    import torch
    from torch.utils.data import DataLoader

    from graspstate.training.metrics import compute_metrics

    if len(dataset) == 0:
        raise ValueError("choose_tactile_weight: the validation split is empty")
    v, t, y = [], [], []
    experts.eval()
    with torch.no_grad():
        for visual, tactile, label in DataLoader(dataset, batch_size=batch_size):
            v.append(torch.log_softmax(experts.visual_expert(visual, None), dim=1))
            t.append(torch.log_softmax(experts.tactile_expert(None, tactile), dim=1))
            y.append(label)
    lv, lt, labels = torch.cat(v), torch.cat(t), torch.cat(y).numpy()
    scores = {float(w): compute_metrics(labels, (lv + w * lt).argmax(dim=1).numpy()).f1 for w in weights}
    return max(scores, key=lambda w: (scores[w], -w)), scores


def real_data_root(config: DemoConfig) -> Path | None:
    """The real raw-tactile recordings to score the tactile variant on (None: none)."""
    if config.real_data == "":
        return None
    if config.real_data is not None:
        root = Path(config.real_data)
        if not root.is_dir():
            raise ValueError(f"DemoConfig.real_data: {root} is not a folder of raw-tactile CSV cases")
        return root
    default = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "gsa-tactile-raw-3obj"
    return default if default.is_dir() else None


def closed_loop_variant(config: DemoConfig, variants: list[dict]) -> tuple[dict, str]:
    """The variant that drives the closed loop, and why: named, or the best validation F1 (never test)."""
    tactile = next((v for v in variants if v["modality"] == "tactile"), None)
    if config.closed_loop_model == "prefer-tactile" and tactile is not None:
        return tactile, ("prefer-tactile: the tactile variant (the camera variants' reference frame measures the slip "
                         "since the lift start or the last grip change, a poor feedback signal; docs/control.md)")
    if config.closed_loop_model not in ("best-val", "prefer-tactile"):
        return next(v for v in variants if v["modality"] == config.closed_loop_model), "chosen in the config"
    best = max(variants, key=lambda v: v["best_val"].get("f1", -1.0))
    scores = ", ".join(f"{v['modality']} {100 * v['best_val'].get('f1', float('nan')):.1f} %" for v in variants)
    return best, f"best validation F1 of the variants: {scores}"


def run_demo(config: DemoConfig = DemoConfig()) -> Path:
    """The whole main job; returns the report's path."""
    stages = _Stages(4)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    objects, held = choose_objects(config)
    stages(f"simulate {len(objects)} objects x {config.trials_per_object} trials ({config.image_size} px), "
           f"held out: {', '.join(held)}")
    data, cached = simulate_cached(config, objects, held)
    print(f"      dataset {data} ({'reused from cache' if cached else 'generated'})", flush=True)
    stages(f"train {config.model} ({', '.join(config.modalities)}) and evaluate on the held-out objects")
    variants, trained = [], {}
    for modality in config.modalities:
        print(f"      {modality}: training", flush=True)
        variants.append(train_variant(config, data, held, modality, trained))
        m = variants[-1]["evaluation"]["metrics"]
        print(f"      {modality}: held-out F1 {100 * m['f1']:.1f} %, accuracy {100 * m['accuracy']:.1f} %", flush=True)
    real = real_data_root(config)
    tactile = next((v for v in variants if v["modality"] == "tactile"), None)
    if real is not None and tactile is not None:
        tactile["real"] = evaluate_run(Path(tactile["run"]), data=real, progress=config.progress, latency_repeats=3)
        m = tactile["real"]["metrics"]
        print(f"      tactile on the real recordings ({real}): F1 {100 * m['f1']:.1f} %", flush=True)
    chosen, reason = closed_loop_variant(config, variants)
    stages(f"closed loop with the {chosen['modality']} model on {', '.join(held)}: starts {', '.join(config.starts)}; "
           f"controllers hold, {', '.join(config.controllers)}")
    batch = run_batch(chosen["run"], held, config.starts, config.controllers, out / "control",
                      config.experiment_config(), config.trial_config(), config.progress, load_run(chosen["run"]))
    batch.update(model=f"{chosen['evaluation'].get('model', config.model)} ({chosen['modality']})", model_reason=reason)
    stages("write the report")
    report = write_report(out / "report", config=asdict(config), data=data, data_cached=cached, held_out=held,
                          variants=variants, batch=batch, elapsed_s=stages.elapsed)
    print(f"report: {report.resolve()}  (total {stages.elapsed / 60:.1f} min)", flush=True)
    return report
