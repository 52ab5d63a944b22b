"""The training loop: cross-entropy + Adam, model selection and early stopping on validation, the
test split scored once at the end; resumable bit-exactly, and DistributedDataParallel under
``torchrun``.

Determinism on resume comes from three things saved in ``last``: the RNG states (dropout), the
epoch index (the shuffle is ``DistributedSampler``'s, seeded by ``seed + epoch``) and the number
of batches already done in the epoch (those are skipped). Data loaders get their own generator so
creating one never advances the global RNG.
"""

from __future__ import annotations

import json
import math
import random
import queue
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Sampler
from tqdm.auto import tqdm

from graspstate import atomic
from graspstate.data.dataset import AugmentedWindows, TactileRedraw
from graspstate.domain import LABELS
from graspstate.models.checkpoint import load_model
from graspstate.config import ConfigError
from graspstate.errors import UserError
from graspstate.models.blocks import xavier_init  # the paper's init: Xavier-uniform weights, zero biases
from graspstate.runs import BEST_DIR, CHECKPOINT_DIR, CONFIG_FILE, LAST_FILE, RESULT_FILE
from graspstate.runs import CheckpointMismatchError, check_model_config, config_differences
from graspstate.training import checkpoints as ckpt
from graspstate.training.config import TrainConfig
from graspstate.training.distributed import (
    DistContext, init_distributed, local_rank_from_env, resolve_device, shutdown_distributed,
)
from graspstate.training.logs import MetricsLogger, default_tensorboard_factory
from graspstate.training.metrics import Metrics, compute_metrics, plot_confusion

# Keys that may change between an interrupted run and its resumption.
RESUMABLE_CHANGES = ("epochs", "patience", "data", "cache_dir", "num_workers", "device", "checkpoint_every_steps",
                     "tensorboard")


class DatasetError(ValueError):
    """A split cannot be trained or scored on (empty, or a class missing from training)."""


class DivergedError(UserError):
    """The loss, a gradient or a weight stopped being a finite number: training cannot go on."""


class NonFiniteStep(ArithmeticError):
    """Raised by :func:`train_step` before the optimiser step when the loss or gradient is not finite."""

    def __init__(self, loss: float, grad_norm: float | None):
        self.loss, self.grad_norm = loss, grad_norm
        super().__init__(f"loss {loss}, gradient norm {grad_norm}")


def _all_ranks_agree(flag: bool) -> bool:
    """True on every rank when ``flag`` is true on every rank (so all ranks stop at the same step)."""
    if not (torch.distributed.is_available() and torch.distributed.is_initialized()):
        return flag
    t = torch.tensor([0.0 if flag else 1.0], device="cuda" if torch.distributed.get_backend() == "nccl" else "cpu")
    torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
    return bool(t.item() == 0.0)


@dataclass
class RunData:
    """The three splits of one run, plus what the run folder records about them."""

    train: Dataset
    val: Dataset
    test: Dataset
    split: Any = None  # data.splits.Split, saved as split.json
    stats: Any = None  # data.normalize.ChannelStats, saved as stats.json
    dataset: dict | None = None  # {"hash", "cases", "windows"}: what --resume must find again


@dataclass
class TrainState:
    """Where training stands; saved in ``last`` with the weights."""

    epoch: int = 0  # epochs fully done
    step: int = 0  # batches done inside the current epoch
    global_step: int = 0
    best_f1: float = -1.0
    best_epoch: int = -1
    bad_epochs: int = 0
    done: bool = False
    epoch_loss_sum: float = 0.0
    epoch_samples: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class TrainResult:
    out: Path
    best_epoch: int
    best_val: dict[str, float]
    test: Metrics | None
    history: list[dict[str, Any]]
    stopped_early: bool


class SkipSampler(Sampler[int]):
    """The indices of a (distributed) sampler for one epoch, minus the first ``skip`` of them."""

    def __init__(self, indices: Sequence[int], skip: int = 0):
        self.indices = list(indices)[skip:]

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)


def dataset_labels(ds: Dataset) -> np.ndarray:
    """Labels of every sample, from ``ds.labels`` when the dataset has them (no image decoding)."""
    labels = getattr(ds, "labels", None)
    if labels is None and hasattr(ds, "tensors"):
        labels = ds.tensors[-1]
    if labels is None and hasattr(ds, "dataset") and hasattr(ds, "indices"):  # torch Subset
        labels = dataset_labels(ds.dataset)[np.asarray(ds.indices, dtype=np.int64)]
    if labels is None:
        labels = [ds[i][-1] for i in range(len(ds))]
    return np.asarray(labels, dtype=np.int64).reshape(-1)


def check_run_data(data: RunData, num_classes: int = len(LABELS)) -> None:
    """Clear errors before any training: empty splits, classes the training split never shows."""
    for name in ("train", "val", "test"):
        if len(getattr(data, name)) == 0:
            objects = getattr(data.split, name, None) if data.split is not None else None
            raise DatasetError(f"the {name} split is empty (0 windows)"
                               + (f"; its objects are {list(objects)}" if objects is not None else "")
                               + ": check the data root, the split and the window length/interval")
    present = set(dataset_labels(data.train).tolist())
    missing = [f"{i} ({LABELS[i] if i < len(LABELS) else i})" for i in range(num_classes) if i not in present]
    if missing:
        raise DatasetError(f"class(es) {', '.join(missing)} missing from the training split: "
                           "a classifier cannot learn a class it never sees; add cases or change the split")


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.backends.cudnn.deterministic = True
    torch.backends.cudnn.benchmark = False


class Prefetcher:
    """Iterates ``iterable`` in a background thread, ``depth`` items ahead of the consumer.

    With ``num_workers=0`` the next batch is assembled (uint8 -> float, normalised, stacked: numpy
    and torch release the GIL) while the model trains on the current one, so the step waits for
    data only when preparing a batch is slower than training on one. Order is unchanged.
    """

    _DONE = object()

    def __init__(self, iterable, depth: int = 2):
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._fill, args=(iterable,), daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _fill(self, iterable) -> None:
        try:
            for item in iterable:
                if not self._put(item):
                    return
        except BaseException as err:  # handed to the consumer, raised there
            self._put(err)
            return
        self._put(self._DONE)

    def __iter__(self):
        try:
            while True:
                item = self._queue.get()
                if item is self._DONE:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item
        finally:
            self._stop.set()
            self._thread.join(timeout=5)


def make_train_loader(ds: Dataset, batch_size: int, sampler: Sampler, num_workers: int, device: torch.device,
                      seed: int) -> DataLoader:
    """A loader with its own generator, so creating it never advances the global RNG."""
    return DataLoader(ds, batch_size=batch_size, sampler=sampler, shuffle=False, num_workers=num_workers,
                      pin_memory=device.type == "cuda", generator=torch.Generator().manual_seed(seed))


def _to_device(batch, device: torch.device):
    visual, tactile, label = batch
    return (visual.to(device, non_blocking=True), tactile.to(device, non_blocking=True),
            label.to(device, non_blocking=True))


def train_step(net: nn.Module, batch, optimizer: torch.optim.Optimizer, scaler: torch.amp.GradScaler,
               loss_fn: nn.Module, device: torch.device, amp: bool) -> tuple[float, int]:
    """One optimisation step (mixed precision on CUDA when ``amp``); returns (loss, batch size)."""
    visual, tactile, label = _to_device(batch, device)
    optimizer.zero_grad(set_to_none=True)
    with torch.autocast(device.type, enabled=amp):
        loss = loss_fn(net(visual, tactile), label)
    scaler.scale(loss).backward()
    value = float(loss.detach())
    # Without AMP a non-finite gradient is divergence; with AMP the scaler skips such steps itself.
    grad_norm = None if amp else float(torch.nn.utils.get_total_norm(
        [p.grad for p in net.parameters() if p.grad is not None]))
    if not _all_ranks_agree(math.isfinite(value) and (grad_norm is None or math.isfinite(grad_norm))):
        raise NonFiniteStep(value, grad_norm)  # before the step: the weights stay as they were
    scaler.step(optimizer)
    scaler.update()
    return value, int(label.shape[0])


def non_finite_weights(model: nn.Module) -> tuple[int, int]:
    """(non-finite, total) floating-point values among the model's weights and buffers."""
    bad = total = 0
    for t in model.state_dict().values():
        if t.is_floating_point():
            bad += int((~torch.isfinite(t)).sum())
            total += t.numel()
    return bad, total


@torch.no_grad()
def predict(model: nn.Module, loader: DataLoader, device: torch.device, amp: bool = False,
            progress: bool = False, desc: str = "eval") -> tuple[np.ndarray, np.ndarray]:
    """True and predicted labels over a loader (model in eval mode)."""
    was_training = model.training
    model.eval()
    trues, preds = [], []
    try:
        for batch in tqdm(loader, desc=desc, leave=False, disable=not progress):
            visual, tactile, label = _to_device(batch, device)
            with torch.autocast(device.type, enabled=amp and device.type == "cuda"):
                logits = model(visual, tactile)
            trues.append(label.cpu())
            preds.append(logits.argmax(dim=1).cpu())
    finally:
        model.train(was_training)
    return torch.cat(trues).numpy(), torch.cat(preds).numpy()


def score_dataset(model: nn.Module, ds: Dataset, batch_size: int, device: torch.device, amp: bool = False,
                  progress: bool = False, desc: str = "eval", num_workers: int = 0) -> Metrics:
    """Metrics of ``model`` over a whole dataset, in this process alone."""
    return score_shards(model, ds, DistContext(), batch_size, device, amp, progress, desc, num_workers)


def score_shards(model: nn.Module, ds: Dataset, ctx: DistContext, batch_size: int, device: torch.device,
                 amp: bool = False, progress: bool = False, desc: str = "eval", num_workers: int = 0) -> Metrics:
    """Metrics over the whole of ``ds``, each rank predicting every ``world_size``-th window.

    The predictions are gathered, so every rank computes the same metrics from all windows (each
    window once: no padding), and decisions taken from them agree.
    """
    from torch.utils.data import Subset

    shard = Subset(ds, range(ctx.rank, len(ds), ctx.world_size)) if ctx.distributed else ds
    trues = preds = np.zeros(0, dtype=np.int64)
    if len(shard):
        loader = DataLoader(shard, batch_size=batch_size, shuffle=False, num_workers=num_workers,
                            pin_memory=device.type == "cuda")
        trues, preds = predict(model, loader, device, amp, progress, desc)
    parts = ctx.gather((trues, preds))
    return compute_metrics(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))


def _check_resume_dataset(saved: dict | None, current: dict | None, config: TrainConfig, where: Path) -> None:
    """``--data`` may move (a new path), but a resumed run must find the same cases and windows."""
    if saved is None or current is None or saved.get("hash") == current.get("hash"):
        return
    raise CheckpointMismatchError(
        f"{where}: resumed with a different dataset: the run was trained on {saved.get('cases')} case(s) / "
        f"{saved.get('windows')} window(s) (fingerprint {saved.get('hash')}), --data {config.data} has "
        f"{current.get('cases')} / {current.get('windows')} ({current.get('hash')}); use the run's own "
        "dataset or start a new run")


def _check_resume_config(saved: dict[str, Any], config: TrainConfig, where: Path) -> None:
    current = config.to_dict()
    diffs = config_differences({k: v for k, v in saved.items() if k not in RESUMABLE_CHANGES},
                                    {k: v for k, v in current.items() if k not in RESUMABLE_CHANGES})
    if diffs:
        raise CheckpointMismatchError(
            f"{where}: cannot resume with a different training configuration ({'; '.join(diffs)}); "
            f"only {', '.join(RESUMABLE_CHANGES)} may change")


class Trainer:
    """One run in one folder; ``fit()`` trains (or resumes), selects on validation, tests once."""

    def __init__(self, config: TrainConfig, out: Path | str, data: RunData,
                 model_factory: Callable[[TrainConfig], nn.Module], *, resume: bool = False,
                 progress: bool = True, tensorboard_factory=default_tensorboard_factory,
                 tactile_redraw: Callable[[Any, float], TactileRedraw] | None = None):
        self.config, self.out, self.data = config, Path(out), data
        self.device = resolve_device(config.device, local_rank_from_env())
        self.ctx: DistContext = init_distributed(self.device)
        self.progress = progress and self.ctx.is_main
        self.amp = config.amp and self.device.type == "cuda"
        check_run_data(data)
        augment, redraw = config.visual_augment(), None
        if config.tactile_redraw > 0:  # the simulator's pad model, handed in from above (training never imports sim)
            if tactile_redraw is None:
                raise ConfigError("tactile_redraw: re-encoding the tactile stream needs the simulator's pad model; pass "
                                  "tactile_redraw=graspstate.sim.sensors.PadRedraw.for_dataset to train() "
                                  "(`graspstate train` and the demo do)")
            redraw = tactile_redraw(config.data, config.tactile_redraw)
        if augment is not None or redraw is not None:  # the training split only: validation and test stay as recorded
            self.data = data = replace(data, train=AugmentedWindows(data.train, augment, config.seed,
                                                                   dataset_labels(data.train), tactile=redraw))
        seed_everything(config.seed)
        self.model = model_factory(config)
        if config.init == "xavier":
            # Every registered family already Xavier-initialises itself; this second draw is kept
            # because removing it changes the RNG stream and so every trained run (and the demo's
            # figures). It matters only for a model_factory whose model does not.
            xavier_init(self.model)
        if not isinstance(getattr(self.model, "config", None), dict):
            raise TypeError(f"model {config.model!r} has no JSON-able .config dict (the models contract)")
        self.model.to(self.device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp)
        self.loss_fn = nn.CrossEntropyLoss()
        self.state = TrainState()
        self.ckpt_dir = self.out / CHECKPOINT_DIR
        self._start(resume)
        self.net: nn.Module = self.model
        if self.ctx.distributed:
            self.net = DistributedDataParallel(self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        self.logger = MetricsLogger(self.out, enabled=self.ctx.is_main,
                                    tensorboard_factory=tensorboard_factory if config.tensorboard else None,
                                    already_logged=len(self.state.history))

    # --------------------------------------------------------------------------- setup

    def _start(self, resume: bool) -> None:
        last = self.ckpt_dir / LAST_FILE
        # Rank 0's folder is the run: with node-local --out the other nodes hold none of it, so
        # every rank takes rank 0's answer and, resuming, rank 0's checkpoint (sent to all).
        exists = self.ctx.broadcast(last.exists())
        if exists and not resume:
            raise FileExistsError(f"{self.out}: the run folder already has a checkpoint ({last}); "
                                  "pass --resume to continue it or choose another --out")
        if resume and exists:
            saved = self.ctx.broadcast(ckpt.load_last(self.ckpt_dir, self.model.config) if self.ctx.is_main else None)
            try:
                _check_resume_config(saved["train_config"], self.config, last)
                _check_resume_dataset(saved.get("dataset"), self.data.dataset, self.config, last)
                problem = None
            except CheckpointMismatchError as err:
                problem = f"rank {self.ctx.rank}: {err}"
            problems = [p for p in self.ctx.gather(problem) if p]  # all ranks stop, none waits for the rest
            if problems:
                raise CheckpointMismatchError(
                    "; ".join(problems) + ("" if not self.ctx.distributed else
                                           " (with node-local --out folders, give every node the same --config)"))
            self.model.load_state_dict(saved["model"])
            self.optimizer.load_state_dict(saved["optimizer"])
            self.scaler.load_state_dict(saved["scaler"])
            self.state = TrainState(**{k: saved[k] for k in asdict(TrainState())})
            if not self.ctx.is_main:  # the saved partial-epoch sums are already summed over the ranks
                self.state.epoch_loss_sum, self.state.epoch_samples = 0.0, 0
            if self.state.done and self.state.epoch < self.config.epochs:  # resumed with more epochs
                self.state.done = bool(self.config.patience) and self.state.bad_epochs >= self.config.patience
            ckpt.restore_rng(saved["rng"])
        if self.ctx.is_main:
            self.out.mkdir(parents=True, exist_ok=True)
            atomic.write_text(self.out / CONFIG_FILE, self.config.to_yaml())
            if self.data.split is not None:
                self.data.split.save(self.out / "split.json")
            if self.data.stats is not None:
                self.data.stats.save(self.out / "stats.json")

    def _save_last(self) -> None:
        """Write ``last`` (rank 0); every rank calls it, as the partial-epoch loss is summed over all."""
        loss_sum, samples = self.ctx.sum([self.state.epoch_loss_sum, self.state.epoch_samples])
        if self.ctx.is_main:
            state = {**asdict(self.state), "epoch_loss_sum": loss_sum, "epoch_samples": int(samples)}
            ckpt.save_last(self.ckpt_dir, {
                "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "scaler": self.scaler.state_dict(), "model_config": self.model.config,
                "train_config": self.config.to_dict(), "rng": ckpt.capture_rng(), **state,
                "dataset": self.data.dataset,
            })

    # --------------------------------------------------------------------------- epochs

    def _train_epoch(self, epoch: int) -> tuple[float, int]:
        """Train one epoch; the mean loss and the window count over all ranks."""
        cfg, st = self.config, self.state
        sampler = DistributedSampler(self.data.train, num_replicas=self.ctx.world_size, rank=self.ctx.rank,
                                     shuffle=True, seed=cfg.seed, drop_last=False)
        sampler.set_epoch(epoch)
        if hasattr(self.data.train, "set_epoch"):  # augmentation draws per (seed, epoch, window)
            self.data.train.set_epoch(epoch)
        loader = make_train_loader(self.data.train, cfg.batch_size, SkipSampler(list(sampler), st.step * cfg.batch_size),
                                   cfg.num_workers, self.device, cfg.seed + epoch)
        total = math.ceil(len(sampler) / cfg.batch_size)
        self.net.train()
        # Prefetch only beside a GPU: on a CPU the prefetch thread competes with the model for the
        # same cores (measured by benchmarks/bench_training.py: ~1/3 fewer samples/s on 2 cores).
        batches = Prefetcher(loader) if cfg.num_workers == 0 and self.device.type == "cuda" else loader
        bar = tqdm(batches, desc=f"epoch {epoch + 1}", total=total, initial=st.step, leave=False,
                   disable=not self.progress)
        for batch in bar:
            try:
                loss, count = train_step(self.net, batch, self.optimizer, self.scaler, self.loss_fn, self.device,
                                         self.amp)
            except NonFiniteStep as bad:
                what = (f"the loss is {bad.loss}" if not math.isfinite(bad.loss)
                        else f"the gradient norm is {bad.grad_norm}")
                raise self._diverged(f"at epoch {epoch + 1}, batch {st.step + 1}: {what}") from None
            st.step += 1
            st.global_step += 1
            st.epoch_loss_sum += loss * count
            st.epoch_samples += count
            bar.set_postfix(loss=f"{st.epoch_loss_sum / st.epoch_samples:.4f}")
            if cfg.checkpoint_every_steps and st.step % cfg.checkpoint_every_steps == 0 and st.step < total:
                self._save_last()
        loss_sum, samples = self.ctx.sum([st.epoch_loss_sum, st.epoch_samples])
        return loss_sum / max(samples, 1), int(samples)

    def _diverged(self, where: str) -> DivergedError:
        cfg = self.config
        last = self.ckpt_dir / ckpt.LAST_FILE
        kept = f"the last good state is {last}" if last.exists() else "no checkpoint was written"
        return DivergedError(self.out, f"training diverged {where} (not a finite number); nothing from this "
                                       f"step was saved and {kept}. Lower lr (now {cfg.lr:g}) or weight_decay "
                                       f"(now {cfg.weight_decay:g}), or use another seed")

    def _validate(self) -> Metrics:
        return score_shards(self.model, self.data.val, self.ctx, 2 * self.config.batch_size, self.device, self.amp,
                            self.progress, "validate", self.config.num_workers)

    def fit(self) -> TrainResult:
        cfg, st = self.config, self.state
        epochs = tqdm(range(st.epoch, cfg.epochs), desc="train", initial=st.epoch, total=cfg.epochs,
                      disable=not self.progress)
        stopped_early = st.done and st.epoch < cfg.epochs
        for epoch in epochs:
            if st.done:
                break
            started = time.perf_counter()
            train_loss, train_windows = self._train_epoch(epoch)
            bad, total = non_finite_weights(self.model)
            if bad:
                raise self._diverged(f"in epoch {epoch + 1}: {bad} of {total} weights are no longer finite")
            val = self._validate()
            record = {"epoch": epoch + 1, "train_loss": train_loss, "train_windows": train_windows,
                      "train_windows_per_rank": train_windows // self.ctx.world_size,
                      **{f"val_{k}": v for k, v in val.summary().items()},
                      "lr": self.optimizer.param_groups[0]["lr"], "seconds": time.perf_counter() - started}
            if self.ctx.broadcast(val.f1 > st.best_f1):  # one decision for all ranks: rank 0's
                st.best_f1, st.best_epoch, st.bad_epochs = val.f1, epoch + 1, 0
                if self.ctx.is_main:
                    ckpt.save_best(self.out, self.model)
            else:
                st.bad_epochs += 1
            record["best_epoch"] = st.best_epoch
            st.history.append(record)
            stopped_early = self.ctx.broadcast(bool(cfg.patience) and st.bad_epochs >= cfg.patience
                                               and epoch + 1 < cfg.epochs)
            st.epoch, st.step, st.epoch_loss_sum, st.epoch_samples = epoch + 1, 0, 0.0, 0
            st.done = stopped_early or st.epoch >= cfg.epochs
            self._save_last()
            self.logger.write(st.history)
            epochs.set_postfix(val_f1=f"{val.f1:.3f}", best=st.best_epoch)
            if stopped_early:
                break
        self.logger.write(st.history)  # also when resuming a run killed between its last two writes
        self.logger.close()
        self.ctx.barrier()
        test = self._final_test()
        shutdown_distributed(self.ctx)
        best_val = next((
            {k[4:]: v for k, v in r.items() if k.startswith("val_")}
            for r in st.history if r["epoch"] == st.best_epoch), {})
        return TrainResult(self.out, st.best_epoch, best_val, test, list(st.history), stopped_early)

    def _final_test(self) -> Metrics | None:
        """Score the best model on the test split, once, on rank 0."""
        if not self.ctx.is_main:
            return None
        best = load_model(self.out / BEST_DIR)
        check_model_config(best.config, self.model.config, self.out / BEST_DIR)
        self.model.load_state_dict(best.state_dict())
        test = score_dataset(self.model, self.data.test, 2 * self.config.batch_size, self.device, self.amp,
                             self.progress, "test", self.config.num_workers)
        result = {"best_epoch": self.state.best_epoch, "best_val_f1": self.state.best_f1,
                  "epochs_run": self.state.epoch, "world_size": self.ctx.world_size,
                  "device": str(self.device), "test": test.to_dict()}
        plot_confusion(np.array(test.confusion), self.out / "confusion_test.png",
                       title=f"{self.config.model} test (best epoch {self.state.best_epoch})")
        # result.json last: it marks the run done (a sweep reuses a finished column), so a run killed
        # before it redoes the final test and writes every output (found by benchmarks/fault_injection.py)
        atomic.write_text(self.out / RESULT_FILE, json.dumps(result, indent=2) + "\n")
        return test
