"""A checkpoint's segmentation measures over a split of a rendered dataset, with their support.

Every image of the split is segmented by :class:`~shelfpick.perception.segmenter.Segmenter`
(``predict``, at the checkpoint's stored size, then the argmax) and counted in the
:class:`~shelfpick.perception.seg_metrics.ConfusionMatrix` of its scene (``scene_index`` of the
sample's meta). The per-scene matrices sum to the pooled matrix, whose pixel accuracy and IU are
the definitions of :mod:`~shelfpick.perception.seg_metrics`; :mod:`~.seg_bootstrap` adds the
bootstrap interval over scenes and flags the classes with too little support.

With ``bin_contents_prior`` each frame's probabilities are first restricted to the items its
meta says the shelf holds (every bin's: a view sees the neighbouring bins too) and the background
(:func:`~shelfpick.perception.label_prior.restrict_to_labels`), as the picker does with the
order's list of the bin's contents.
"""

from pathlib import Path

import numpy as np

from shelfpick.models.catalog import label_names
from shelfpick.perception.dataset import (
    read_color,
    read_dataset_meta,
    read_label,
    read_sample_meta,
    sample_stem,
    split_indices,
)
from shelfpick.perception.label_prior import allowed_label_mask, restrict_to_labels
from shelfpick.perception.seg_bootstrap import (
    MIN_CLASS_PIXELS,
    MIN_CLASS_SCENES,
    NUM_RESAMPLES,
    check_summary_settings,
    summarize_scene_matrices,
)
from shelfpick.perception.seg_metrics import ConfusionMatrix
from shelfpick.perception.segmenter import Segmenter
from shelfpick.progress import Progress


def sample_allowed_labels(meta: dict, names: list[str], sample: str = "sample") -> list[int]:
    """Returns the label ids a sample's frame may show besides the background: every item of its
    scene.

    A task file lists every bin's contents, and a view into one bin also sees its neighbours, so
    the frame is restricted to the shelf's items, not to the viewed bin's: restricting a whole
    frame to one bin's items turns every neighbour's pixels into a wrong label (the picker may
    restrict to the target bin because its map only holds that bin). Read from ``bin_contents``
    (all bins), else ``item_labels``, else ``item_names``.

    Args:
        meta: The per-sample dictionary (``NNNNNN_meta.json``).
        names: Class names indexed by label id (the dataset header's ``label_names``).
        sample: How errors name the sample.

    Raises:
        ValueError: naming the sample when the meta records no contents, or an item that is not
            one of ``names``.
    """
    contents = meta.get("bin_contents")
    if isinstance(contents, dict):
        item_names = [name for items in contents.values() for name in items]
    elif meta.get("item_labels") is not None:
        return sorted({int(label) for label in meta["item_labels"]})
    elif meta.get("item_names") is not None:
        item_names = list(meta["item_names"])
    else:
        raise ValueError(
            f"{sample}: its meta records neither the shelf's contents (bin_contents) nor the "
            "scene's items (item_labels, item_names), so --bin-contents-prior cannot apply")
    unknown = [name for name in item_names if name not in names]
    if unknown:
        raise ValueError(f"{sample}: items {unknown} are not among the dataset's label names")
    return sorted({names.index(name) for name in item_names})


def scene_confusion_matrices(data_dir: str | Path, indices: list[int], segmenter,
                             names: list[str], bin_contents_prior: bool = False,
                             bar: Progress | None = None) -> dict[int, ConfusionMatrix]:
    """Segments the samples ``indices`` and counts each in its scene's confusion matrix.

    Args:
        data_dir: The dataset directory.
        indices: Sample indices.
        segmenter: Anything with ``num_classes`` and ``predict(rgb) -> (H, W, N)``.
        names: Class names indexed by label id.
        bin_contents_prior: Restrict each frame to its scene's items before the argmax.
        bar: Progress to advance by one per image.

    Returns:
        ``{scene_index: ConfusionMatrix}``, in scene order.
    """
    matrices: dict[int, ConfusionMatrix] = {}
    for index in indices:
        meta = read_sample_meta(data_dir, index)
        if "scene_index" not in meta:
            raise ValueError(f"sample {sample_stem(index)} of {data_dir}: meta has no scene_index")
        probabilities = segmenter.predict(read_color(data_dir, index))
        if bin_contents_prior:
            allowed = sample_allowed_labels(meta, names, f"sample {sample_stem(index)} of "
                                            f"{data_dir}")
            probabilities = restrict_to_labels(
                probabilities, allowed_label_mask(allowed, segmenter.num_classes))
        scene = int(meta["scene_index"])
        if scene not in matrices:
            matrices[scene] = ConfusionMatrix(segmenter.num_classes)
        matrices[scene].update(read_label(data_dir, index),
                               probabilities.argmax(axis=2).astype(np.uint8))
        if bar is not None:
            bar.update(1)
    return dict(sorted(matrices.items()))


def class_names(header: dict, num_classes: int) -> list[str]:
    """The dataset header's class names (the catalog's when it has none), one per network
    class."""
    names = list(header.get("label_names") or label_names())[:num_classes]
    # A dataset naming fewer classes than the network predicts still gets a row for each.
    return names + [f"class_{k}" for k in range(len(names), num_classes)]


def evaluate_checkpoint(
    data_dir: str | Path,
    checkpoint: str | Path | None = None,
    split: str = "val",
    max_images: int = 0,
    num_threads: int = 2,
    progress: bool = False,
    flip_average: bool = False,
    bin_contents_prior: bool = False,
    min_class_pixels: int = MIN_CLASS_PIXELS,
    min_class_scenes: int = MIN_CLASS_SCENES,
    num_resamples: int = NUM_RESAMPLES,
    bootstrap_seed: int = 0,
) -> dict:
    """Segments every image of a split with :class:`Segmenter` and measures it.

    Args:
        data_dir: The dataset directory.
        checkpoint: The checkpoint (None: the shipped one).
        split: ``train``, ``val`` or ``all``.
        max_images: Evaluate the first N images of the split only (0: all).
        num_threads: torch intra-op threads.
        progress: Show progress (a bar on a terminal, a line every few seconds in a log).
        flip_average: Average each frame's probabilities with its mirror's.
        bin_contents_prior: Restrict each frame to its scene's items and the background.
        min_class_pixels: Ground-truth pixels a class needs to count in the headline mean IU.
        min_class_scenes: Scenes a class must occur in to count in the headline mean IU.
        num_resamples: Bootstrap resamples of the scenes.
        bootstrap_seed: Seed of the bootstrap's random generator.

    Returns:
        The dict of :func:`~shelfpick.perception.seg_bootstrap.summarize_scene_matrices` plus
        ``num_images``, ``scenes`` (scene indices), ``split``, ``data``, ``checkpoint``,
        ``flip_average`` and ``bin_contents_prior``.

    Raises:
        ValueError: When the split is empty, a setting is bad (named), or the prior is asked
            for and a sample's meta does not record what its bin holds (named).
    """
    # Before the minutes of segmentation, not after.
    check_summary_settings(min_class_pixels, min_class_scenes, num_resamples, bootstrap_seed)
    header = read_dataset_meta(data_dir)
    indices = split_indices(header, split)
    if max_images > 0:
        indices = indices[:max_images]
    if not indices:
        raise ValueError(f"split {split!r} of {data_dir} is empty")
    segmenter = Segmenter(checkpoint, num_threads=num_threads, flip_average=flip_average)
    names = class_names(header, segmenter.num_classes)
    with Progress(len(indices), f"eval {split}", unit="images", enabled=progress) as bar:
        matrices = scene_confusion_matrices(data_dir, indices, segmenter, names,
                                            bin_contents_prior, bar)
    summary = summarize_scene_matrices(list(matrices.values()), names, min_class_pixels,
                                       min_class_scenes, num_resamples, bootstrap_seed)
    return {
        **summary,
        "num_images": len(indices),
        "scenes": list(matrices),
        "split": split,
        "data": str(data_dir),
        "checkpoint": str(segmenter.checkpoint_path),
        "flip_average": flip_average,
        "bin_contents_prior": bin_contents_prior,
    }


def _number(value: float | None, digits: int = 4) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def _interval(bounds: list[float | None]) -> str:
    return f"[{_number(bounds[0])}, {_number(bounds[1])}]"


def _head_lines(metrics: dict) -> list[str]:
    boot = metrics["bootstrap"]
    thresholds = metrics["thresholds"]
    level = f"{100 * boot['confidence']:g} %"
    lines = [
        f"checkpoint : {metrics['checkpoint']}",
        f"data       : {metrics['data']} ({metrics['split']}, {metrics['num_images']} images, "
        f"{metrics['num_scenes']} scenes)"
        + (", bin-contents prior" if metrics.get("bin_contents_prior") else ""),
        f"pixel accuracy : {_number(metrics['pixel_accuracy'])}  "
        f"{level} interval {_interval(metrics['pixel_accuracy_ci'])}",
        f"mean IU        : {_number(metrics['mean_iu'])}  "
        f"{level} interval {_interval(metrics['mean_iu_ci'])}  "
        f"({metrics['num_mean_iu_classes']} classes with >= {thresholds['min_class_pixels']} GT "
        f"pixels in >= {thresholds['min_class_scenes']} scenes, background included)",
        f"mean IU, every class present : {_number(metrics['mean_iu_all_present'])}  "
        f"{level} interval {_interval(metrics['mean_iu_all_present_ci'])}",
        f"bootstrap      : {boot['num_resamples']} resamples of the scenes, seed {boot['seed']}",
    ]
    if metrics["interval_degenerate"]:
        lines.append(f"                 degenerate: {metrics['num_scenes']} scene, so every "
                     "resample is the same and the interval is the point")
    return lines


def format_metrics_table(metrics: dict) -> str:
    """Returns a plain-text report of the metrics from :func:`evaluate_checkpoint`."""
    lines = _head_lines(metrics)
    lines += ["", f"{'id':>3}  {'class':<36} {'IU':>6} {'GT pixels':>10} {'scenes':>6}  flag"]
    for record in metrics["per_class"]:
        if not record["present"]:
            flag = "absent"
        elif record["too_few"]:
            flag = f"too few ({record['reason']})"
        else:
            flag = ""
        iu = "  -   " if record["iu"] is None else f"{record['iu']:6.3f}"
        lines.append(f"{record['id']:>3}  {record['name']:<36} {iu} {record['gt_pixels']:>10} "
                     f"{record['scenes']:>6}  {flag}".rstrip())
    lines.append("")
    flagged = ", ".join(metrics["flagged_classes"]) or "none"
    lines.append(f"flagged (too few, left out of mean IU): {flagged}")
    if metrics["min_class_iu_class"] is None:
        lines.append("lowest unflagged class: none")
    else:
        lines.append(f"lowest unflagged class: {metrics['min_class_iu_class']} "
                     f"{metrics['min_class_iu']:.3f}")
    return "\n".join(lines)
