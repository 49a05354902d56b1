"""Training FCN-32s / FCN-8s from scratch on a shelfpick segmentation dataset.

Softmax cross-entropy over all pixels, Adam with the paper's betas (0.9, 0.99) and, since there are
no ImageNet weights to fine-tune, a from-scratch learning rate (1e-3 by default instead of the
paper's 1e-5) decayed polynomially (power 0.9) to zero at the end of training (the last iteration,
or the wall-time budget ``max_wall_s`` if that comes first). Every
``val_every`` iterations the model is evaluated on the validation split; the checkpoint with the
best validation mean IU is kept as ``best.pt`` (as the paper picked its iteration 6000), the
latest as ``last.pt``. The output directory also gets ``history.json``, ``train.log`` and
``learning_curve.png`` (loss, pixel accuracy and mean IU, train and validation).

Checkpoint dictionary keys: ``model_state``, ``optimizer_state``, ``iteration``, ``config`` (model
name, width, num_classes, image_size, lr, ...; see :class:`TrainConfig` and :func:`model_config`),
``git_revision``, ``val_metrics`` (loss, pixel_accuracy, mean_iu, per_class_iu), ``label_names``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import subprocess
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from matplotlib.figure import Figure
from torch.utils.data import ConcatDataset, DataLoader, Dataset

from shelfpick.models.catalog import NUM_CLASSES, label_names
from shelfpick.perception.dataset import AugmentConfig, SegmentationDataset
from shelfpick.perception.fcn import DEFAULT_WIDTH, create_model, model_names
from shelfpick.perception.seg_metrics import ConfusionMatrix
from shelfpick.progress import Progress

LOGGER = logging.getLogger(__name__)


@dataclasses.dataclass
class TrainConfig:
    """Everything a training run depends on (recorded in every checkpoint).

    Attributes:
        data_dir: Dataset directory (see :mod:`shelfpick.perception.dataset`).
        extra_data_dirs: Further dataset directories (e.g. rendered with other seeds) whose train
            and val splits are concatenated with ``data_dir``'s; all must share one image size.
        out_dir: Where checkpoints, logs and the learning curve go.
        model: ``fcn32s`` or ``fcn8s``.
        width: Channel-width multiplier (1.0 = VGG16).
        fc6_kernel_size: fc6 kernel (VGG: 7; 3 by default at reduced width).
        batch_norm: BatchNorm after every convolution (needed from scratch).
        dropout: Dropout2d after fc6/fc7 (0 disables).
        num_classes: Output classes.
        iters: Training iterations (optimizer steps).
        batch_size: Images per iteration.
        crop_size: ``(height, width)`` random training crop; None = whole images.
        lr: Adam learning rate (peak; decays as ``(1 - progress)^0.9`` with ``lr_schedule="poly"``,
            see :func:`training_progress`).
        lr_schedule: ``poly`` or ``constant``.
        beta1, beta2: Adam betas (the paper's 0.9, 0.99).
        weight_decay: L2 weight decay.
        val_every: Validation period in iterations.
        max_val_images: Validate on at most this many validation images (0 = all).
        max_wall_s: Stop early (with a final validation) after this much wall time; 0 = no limit.
        seed: Seed of initialization, shuffling and augmentation.
        num_threads: torch intra-op threads.
        init_checkpoint: Start from this checkpoint's weights (and Adam state) instead of a
            random initialization; the schedule starts anew. Model fields must match.
    """

    data_dir: str = ""
    extra_data_dirs: list[str] = dataclasses.field(default_factory=list)
    out_dir: str = ""
    model: str = "fcn8s"
    width: float = DEFAULT_WIDTH
    fc6_kernel_size: int = 3
    batch_norm: bool = True
    dropout: float = 0.0
    num_classes: int = NUM_CLASSES
    iters: int = 4000
    batch_size: int = 8
    crop_size: tuple[int, int] | None = (224, 224)
    lr: float = 1e-3
    lr_schedule: str = "poly"
    beta1: float = 0.9
    beta2: float = 0.99
    weight_decay: float = 1e-5
    val_every: int = 250
    max_val_images: int = 0
    max_wall_s: float = 0.0
    seed: int = 0
    num_threads: int = 2
    init_checkpoint: str = ""

    def validate(self, prefix: str = "TrainConfig") -> None:
        """Raises ValueError naming the first bad field (``{prefix}.field``) and its value."""
        if self.model not in model_names():
            raise ValueError(
                f"{prefix}.model must be one of {', '.join(model_names())}, got {self.model!r}"
            )
        positive = {"width": self.width, "iters": self.iters, "batch_size": self.batch_size,
                    "lr": self.lr, "val_every": self.val_every, "num_threads": self.num_threads}
        for name, value in positive.items():
            if not value > 0:
                raise ValueError(f"{prefix}.{name} must be > 0, got {value!r}")
        if self.lr_schedule not in ("poly", "constant"):
            raise ValueError(
                f"{prefix}.lr_schedule must be 'poly' or 'constant', got {self.lr_schedule!r}"
            )
        if not self.data_dir:
            raise ValueError(f"{prefix}.data_dir is required, got {self.data_dir!r}")
        if not self.out_dir:
            raise ValueError(f"{prefix}.out_dir is required, got {self.out_dir!r}")


def git_revision() -> str:
    """Returns ``git rev-parse HEAD`` of this source tree, or ``"unknown"``."""
    try:
        result = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
            capture_output=True, text=True, timeout=10, check=True,
        )
        return result.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def model_config(config: TrainConfig, image_size: tuple[int, int]) -> dict:
    """Returns the ``config`` dictionary stored in checkpoints (all of TrainConfig + image size)."""
    record = dataclasses.asdict(config)
    record["crop_size"] = list(config.crop_size) if config.crop_size else None
    record["image_size"] = {"width": int(image_size[0]), "height": int(image_size[1])}
    return record


def evaluate(model: torch.nn.Module, dataset: Dataset, num_classes: int,
             batch_size: int = 4, max_images: int = 0) -> dict:
    """Returns loss, pixel accuracy, mean IU and per-class IU of ``model`` over ``dataset``."""
    was_training = model.training
    model.eval()
    confusion = ConfusionMatrix(num_classes)
    total_loss = 0.0
    total_pixels = 0
    count = len(dataset) if max_images <= 0 else min(max_images, len(dataset))
    # Evenly spaced, so a capped validation still covers every concatenated dataset.
    positions = np.linspace(0, len(dataset) - 1, count).round().astype(int) if count else []
    with torch.inference_mode():
        for start in range(0, count, batch_size):
            items = [dataset[int(i)] for i in positions[start:start + batch_size]]
            rgb = torch.stack([item[0] for item in items])
            label = torch.stack([item[1] for item in items])
            logits = model(rgb)
            total_loss += float(F.cross_entropy(logits, label, reduction="sum"))
            total_pixels += label.numel()
            confusion.update(label.numpy(), logits.argmax(dim=1).numpy())
    model.train(was_training)
    return {
        "loss": total_loss / max(total_pixels, 1),
        "pixel_accuracy": confusion.pixel_accuracy(),
        "mean_iu": confusion.mean_iu(),
        "per_class_iu": [None if math.isnan(v) else float(v) for v in confusion.per_class_iu()],
    }


def plot_learning_curve(history: list[dict], path: Path, title: str = "") -> None:
    """Saves loss / pixel accuracy / mean IU over iterations (train and validation) as a PNG."""
    iterations = [h["iteration"] for h in history]
    # A Figure of its own, not pyplot's: no backend or global figure state is involved.
    fig = Figure(figsize=(13, 3.6))
    axes = fig.subplots(1, 3)
    for axis, key, name in zip(axes, ("loss", "pixel_accuracy", "mean_iu"),
                               ("loss", "pixel accuracy", "mean IU"), strict=True):
        axis.plot(iterations, [h[f"train_{key}"] for h in history], "o-", ms=3, label="train")
        axis.plot(iterations, [h[f"val_{key}"] for h in history], "s-", ms=3, label="validation")
        axis.set_xlabel("iteration")
        axis.set_title(name)
        axis.grid(alpha=0.3)
        if key != "loss":
            axis.set_ylim(0, 1)
    axes[0].set_yscale("log")
    axes[0].legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def training_progress(config: TrainConfig, iteration: int, elapsed_s: float) -> float:
    """Returns how far training is, in [0, 1]: by iterations, or by wall time if that is nearer.

    With ``max_wall_s`` the schedule follows whichever budget runs out first, so a run slowed by a
    busy machine still decays its learning rate to zero by the end.
    """
    progress = iteration / config.iters
    if config.max_wall_s > 0:
        progress = max(progress, elapsed_s / config.max_wall_s)
    return min(progress, 1.0)


def learning_rate(config: TrainConfig, progress: float) -> float:
    """Returns the learning rate at ``progress`` (poly: ``lr * (1 - progress)^0.9``)."""
    if config.lr_schedule == "constant":
        return config.lr
    return config.lr * (1.0 - progress) ** 0.9


def _load_initial_weights(config: TrainConfig, model: torch.nn.Module,
                          optimizer: torch.optim.Optimizer) -> None:
    path = Path(config.init_checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"init_checkpoint not found: {path}")
    initial = torch.load(path, map_location="cpu", weights_only=True)
    for field in ("model", "width", "num_classes", "fc6_kernel_size", "batch_norm"):
        theirs = initial["config"].get(field)
        if theirs != getattr(config, field):
            raise ValueError(
                f"init_checkpoint {path}: {field} is {theirs!r}, this run has "
                f"{getattr(config, field)!r}")
    model.load_state_dict(initial["model_state"])
    if initial.get("optimizer_state"):
        optimizer.load_state_dict(initial["optimizer_state"])


def _concatenated_split(data_dirs: list[str], split: str, augment: AugmentConfig | None = None,
                        seed: int = 0) -> ConcatDataset:
    """One split of several datasets, end to end; raises ValueError if their image sizes differ."""
    parts = [SegmentationDataset(root, split, augment=augment, seed=seed + position)
             for position, root in enumerate(data_dirs)]
    sizes = {(p.header["image_size"]["width"], p.header["image_size"]["height"]) for p in parts}
    if len(sizes) > 1:
        raise ValueError(
            f"datasets {', '.join(data_dirs)} have different image sizes {sorted(sizes)}; "
            f"render them at one size")
    return ConcatDataset(parts)


def train(config: TrainConfig, progress: bool = True) -> dict:
    """Runs training; returns ``{"best_checkpoint", "last_checkpoint", "best_val", ...}``.

    Args:
        config: The run's settings.
        progress: Show progress (a bar on a terminal, a line every few seconds in a log).

    Raises:
        ValueError: for a bad config field.
        FileNotFoundError: when the dataset header is missing.
    """
    config.validate()
    torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    out_dir = Path(config.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with _TrainLog(out_dir / "train.log") as log:
        data = _TrainingData.load(config)
        model = create_model(config.model, num_classes=config.num_classes, width=config.width,
                             fc6_kernel_size=config.fc6_kernel_size,
                             batch_norm=config.batch_norm, dropout=config.dropout)
        trainable = [p for p in model.parameters() if p.requires_grad]
        optimizer = torch.optim.Adam(trainable, lr=config.lr, betas=(config.beta1, config.beta2),
                                     weight_decay=config.weight_decay)
        if config.init_checkpoint:
            _load_initial_weights(config, model, optimizer)
        loader = DataLoader(data.train_set, batch_size=config.batch_size, shuffle=True,
                            drop_last=True, num_workers=0,
                            generator=torch.Generator().manual_seed(config.seed))
        run = _TrainingRun(config, data, model, optimizer, out_dir, log, git_revision())
        log(f"train {config.model} width {config.width}: {len(data.train_set)} train / "
            f"{len(data.val_set)} val images of {data.image_size[0]}x{data.image_size[1]} from "
            f"{data.names}; {sum(p.numel() for p in trainable)} parameters; config "
            f"{json.dumps(data.record)}")
        with Progress(config.iters, f"train {config.model}", enabled=progress) as bar:
            run.loop(loader, bar)
        return run.finish()


class _TrainLog:
    """``train.log`` in the output directory, each line time-stamped, echoed to the logger."""

    def __init__(self, path: Path):
        self._file = path.open("a")

    def __call__(self, message: str) -> None:
        line = f"[{time.strftime('%H:%M:%S')}] {message}"
        self._file.write(line + "\n")
        self._file.flush()
        LOGGER.info(message)

    def __enter__(self) -> _TrainLog:
        return self

    def __exit__(self, *exc) -> None:
        self._file.close()


@dataclasses.dataclass
class _TrainingData:
    """The splits of a run and what its checkpoints record about them."""

    train_set: ConcatDataset
    val_set: ConcatDataset
    train_eval_set: ConcatDataset
    header: dict
    image_size: tuple[int, int]
    record: dict
    names: str

    @staticmethod
    def load(config: TrainConfig) -> _TrainingData:
        """Opens the datasets; raises ValueError when a split is too small for the run."""
        augment = AugmentConfig(crop_size=tuple(config.crop_size) if config.crop_size else None)
        data_dirs = [config.data_dir, *config.extra_data_dirs]
        names = ", ".join(data_dirs)
        train_set = _concatenated_split(data_dirs, "train", augment=augment, seed=config.seed)
        val_set = _concatenated_split(data_dirs, "val")
        train_eval_set = _concatenated_split(data_dirs, "train")
        if len(train_set) < config.batch_size:
            raise ValueError(
                f"the train split of {names} has {len(train_set)} samples, fewer than "
                f"batch_size {config.batch_size}"
            )
        if len(val_set) == 0:
            raise ValueError(f"the val split of {names} is empty")
        headers = [part.header for part in train_set.datasets]
        header = headers[0]
        image_size = (header["image_size"]["width"], header["image_size"]["height"])
        record = model_config(config, image_size)
        record["dataset_seed"] = header.get("seed")
        record["dataset_num_samples"] = sum(h.get("num_samples") or 0 for h in headers)
        record["dataset_seeds"] = [h.get("seed") for h in headers]
        return _TrainingData(train_set, val_set, train_eval_set, header, image_size, record,
                             names)


class _TrainingRun:
    """The state of a run: the iteration, the interval's training metrics and the best
    validation so far; it steps, validates and writes the checkpoints."""

    def __init__(self, config: TrainConfig, data: _TrainingData, model: torch.nn.Module,
                 optimizer: torch.optim.Optimizer, out_dir: Path, log: _TrainLog,
                 revision: str):
        self.config = config
        self.data = data
        self.model = model
        self.optimizer = optimizer
        self.out_dir = out_dir
        self.log = log
        self.revision = revision
        self.history: list[dict] = []
        self.best_val: dict | None = None
        self.best_iteration = -1
        self.interval_loss = 0.0
        self.interval_batches = 0
        self.interval_confusion = ConfusionMatrix(config.num_classes)
        self.start_time = time.monotonic()
        self.iteration = 0

    def loop(self, loader: DataLoader, bar: Progress) -> None:
        """Trains until the iterations or the wall-time budget run out."""
        config = self.config
        batches = iter(loader)
        self.model.train()
        stop = False
        while not stop:
            try:
                rgb, label = next(batches)
            except StopIteration:
                batches = iter(loader)
                rgb, label = next(batches)
            current_lr = learning_rate(
                config, training_progress(config, self.iteration, self._elapsed_s()))
            loss_value = self._step(rgb, label, current_lr)
            bar.set(self.iteration)
            bar.set_postfix(loss=f"{loss_value:.3f}")
            out_of_time = config.max_wall_s > 0 and self._elapsed_s() >= config.max_wall_s
            stop = self.iteration >= config.iters or out_of_time
            if self.iteration % config.val_every == 0 or stop:
                self._validate(current_lr)
                if out_of_time and self.iteration < config.iters:
                    self.log(f"stopping at iteration {self.iteration}: max_wall_s "
                             f"{config.max_wall_s} reached")

    def _elapsed_s(self) -> float:
        return time.monotonic() - self.start_time

    def _step(self, rgb: torch.Tensor, label: torch.Tensor, current_lr: float) -> float:
        """One optimizer step; returns its loss."""
        for group in self.optimizer.param_groups:
            group["lr"] = current_lr
        logits = self.model(rgb)
        loss = F.cross_entropy(logits, label)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.iteration += 1
        loss_value = loss.item()
        if not math.isfinite(loss_value):
            raise RuntimeError(
                f"training diverged at iteration {self.iteration}: loss {loss_value}")
        self.interval_loss += loss_value
        self.interval_batches += 1
        self.interval_confusion.update(label.numpy(), logits.detach().argmax(dim=1).numpy())
        return loss_value

    def _validate(self, current_lr: float) -> None:
        """Validates, records the interval, writes the checkpoints, history and curve."""
        config = self.config
        val = evaluate(self.model, self.data.val_set, config.num_classes,
                       max_images=config.max_val_images)
        confusion = self.interval_confusion
        entry = {
            "iteration": self.iteration,
            "elapsed_s": round(self._elapsed_s(), 1),
            "lr": current_lr,
            "train_loss": self.interval_loss / max(self.interval_batches, 1),
            "train_pixel_accuracy": confusion.pixel_accuracy(),
            "train_mean_iu": confusion.mean_iu(),
            "val_loss": val["loss"],
            "val_pixel_accuracy": val["pixel_accuracy"],
            "val_mean_iu": val["mean_iu"],
        }
        self.history.append(entry)
        self.interval_loss, self.interval_batches = 0.0, 0
        confusion.reset()
        improved = self.best_val is None or val["mean_iu"] > self.best_val["mean_iu"]
        if improved:
            self.best_val, self.best_iteration = val, self.iteration
            torch.save(self._checkpoint(val), self.out_dir / "best.pt")
        torch.save(self._checkpoint(val), self.out_dir / "last.pt")
        (self.out_dir / "history.json").write_text(json.dumps(self.history, indent=1) + "\n")
        plot_learning_curve(self.history, self.out_dir / "learning_curve.png",
                            title=f"{config.model} width {config.width}")
        self.log(f"it {self.iteration} ({entry['elapsed_s']:.0f} s) train loss "
                 f"{entry['train_loss']:.4f} acc {entry['train_pixel_accuracy']:.4f} mIU "
                 f"{entry['train_mean_iu']:.4f} | val loss {val['loss']:.4f} acc "
                 f"{val['pixel_accuracy']:.4f} mIU {val['mean_iu']:.4f}"
                 f"{' (best)' if improved else ''}")

    def _checkpoint(self, val_metrics: dict) -> dict:
        return {
            "model_state": self.model.state_dict(),
            "optimizer_state": self.optimizer.state_dict(),
            "iteration": self.iteration,
            "config": self.data.record,
            "git_revision": self.revision,
            "val_metrics": val_metrics,
            "label_names": list(self.data.header.get("label_names") or label_names()),
            "wall_time_s": self._elapsed_s(),
        }

    def finish(self) -> dict:
        """Evaluates on (up to 200 images of) the train split; writes and returns the summary."""
        wall_time_s = self._elapsed_s()
        train_val = evaluate(self.model, self.data.train_eval_set, self.config.num_classes,
                             max_images=200)
        summary = {
            "best_checkpoint": str(self.out_dir / "best.pt"),
            "last_checkpoint": str(self.out_dir / "last.pt"),
            "best_iteration": self.best_iteration,
            "best_val": {k: v for k, v in self.best_val.items() if k != "per_class_iu"},
            "iterations": self.iteration,
            "wall_time_s": round(wall_time_s, 1),
            "last_train_eval_200": {k: v for k, v in train_val.items() if k != "per_class_iu"},
            "history": self.history,
        }
        (self.out_dir / "summary.json").write_text(
            json.dumps({k: v for k, v in summary.items() if k != "history"}, indent=1) + "\n")
        self.log(f"done: {self.iteration} iterations in {wall_time_s:.0f} s; best val mIU "
                 f"{self.best_val['mean_iu']:.4f} at iteration {self.best_iteration}")
        return summary
