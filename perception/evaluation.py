"""A checkpoint's segmentation measures over a split of a rendered dataset.

Every image of the split is segmented by :class:`~shelfpick.perception.segmenter.Segmenter`
(``predict_labels``, at the checkpoint's stored size) and counted in one
:class:`~shelfpick.perception.seg_metrics.ConfusionMatrix`: pixel accuracy, mean IU and the
per-class IU, the definitions of :mod:`shelfpick.perception.seg_metrics`.
"""

from pathlib import Path

import numpy as np

from shelfpick.models.catalog import label_names
from shelfpick.perception.dataset import read_color, read_dataset_meta, read_label, split_indices
from shelfpick.perception.seg_metrics import ConfusionMatrix
from shelfpick.perception.segmenter import Segmenter
from shelfpick.progress import Progress


def evaluate_checkpoint(
    data_dir: str | Path,
    checkpoint: str | Path | None = None,
    split: str = "val",
    max_images: int = 0,
    num_threads: int = 2,
    progress: bool = False,
    flip_average: bool = False,
) -> dict:
    """Segments every image of a split with :class:`Segmenter` and measures it.

    Args:
        data_dir: The dataset directory.
        checkpoint: The checkpoint (None: the shipped one).
        split: ``train``, ``val`` or ``test``.
        max_images: Evaluate the first N images of the split only (0: all).
        num_threads: torch intra-op threads.
        progress: Show progress (a bar on a terminal, a line every few seconds in a log).
        flip_average: Average each frame's probabilities with its mirror's.

    Returns:
        ``{"pixel_accuracy", "mean_iu", "per_class_iu": {name: IU or None}, "num_images",
        "split", "data", "checkpoint", "flip_average"}``.

    Raises:
        ValueError: When the split is empty.
    """
    header = read_dataset_meta(data_dir)
    indices = split_indices(header, split)
    if max_images > 0:
        indices = indices[:max_images]
    if not indices:
        raise ValueError(f"split {split!r} of {data_dir} is empty")
    segmenter = Segmenter(checkpoint, num_threads=num_threads, flip_average=flip_average)
    confusion = ConfusionMatrix(segmenter.num_classes)
    with Progress(len(indices), f"eval {split}", unit="images", enabled=progress) as bar:
        for count, index in enumerate(indices, start=1):
            confusion.update(read_label(data_dir, index),
                             segmenter.predict_labels(read_color(data_dir, index)))
            bar.set(count)
    names = list(header.get("label_names") or label_names())
    per_class = confusion.per_class_iu()
    return {
        "pixel_accuracy": confusion.pixel_accuracy(),
        "mean_iu": confusion.mean_iu(),
        "per_class_iu": {names[k]: (None if np.isnan(v) else float(v))
                         for k, v in enumerate(per_class)},
        "num_images": len(indices),
        "split": split,
        "data": str(data_dir),
        "checkpoint": str(segmenter.checkpoint_path),
        "flip_average": flip_average,
    }


def format_metrics_table(metrics: dict) -> str:
    """Returns a plain-text table of the metrics from :func:`evaluate_checkpoint`."""
    lines = [
        f"checkpoint : {metrics['checkpoint']}",
        f"data       : {metrics['data']} ({metrics['split']}, {metrics['num_images']} images)",
        f"pixel accuracy : {metrics['pixel_accuracy']:.4f}",
        f"mean IU        : {metrics['mean_iu']:.4f}",
        "",
        f"{'id':>3}  {'class':<36} {'IU':>6}",
    ]
    for class_id, (name, iu) in enumerate(metrics["per_class_iu"].items()):
        lines.append(f"{class_id:>3}  {name:<36} {'  -   ' if iu is None else f'{iu:6.3f}'}")
    return "\n".join(lines)
