"""Segmentation measures with their uncertainty: a bootstrap over scenes and per-class support.

The views of one scene share its items, their poses and its lighting, so their pixels are not
independent draws: the unit of sampling is the scene (the split rule of
:mod:`~shelfpick.perception.dataset` is by scene as well). The input is one confusion matrix per
scene (:class:`~shelfpick.perception.seg_metrics.ConfusionMatrix`); their sum is the pooled matrix
whose pixel accuracy and IU are the point estimates, the definitions of
:mod:`~shelfpick.perception.seg_metrics`.

Class set of the headline mean IU: a class counts when it has at least ``min_class_pixels``
ground-truth pixels in at least ``min_class_scenes`` scenes; the others are flagged ``too_few``
(listed, and still in ``mean_iu_all_present``, today's nanmean over every class whose union is
non-empty). The background (label 0) is a class like the others, as in FCN's mean IU.

Bootstrap: ``num_resamples`` times, draw ``num_scenes`` scenes with replacement (a seeded
``numpy.random.Generator``), sum their matrices and compute the same measures with the same class
set rule on that sum (a scene drawn twice counts as two scenes); the interval is the percentile
interval of those values. With one scene every resample is that scene, so the interval is the
point itself and ``interval_degenerate`` says so.
"""

from __future__ import annotations

import numbers

import numpy as np

from shelfpick.perception.seg_metrics import per_class_iu
from shelfpick.perception.seg_metrics import pixel_accuracy as pooled_pixel_accuracy

# Stored images are 320x240 (76,800 px) and items at picking range are 20-60 px wide, i.e. about
# 400-3,600 px per view. 2,000 px is one to a few views of an item; below it the 1-2 px band of
# ambiguous boundary labels is over a tenth of the region, so its IU measures edge placement and
# a couple of poses, not recognition of the class.
MIN_CLASS_PIXELS = 2000
# One or two scenes are one or two placements of the item; its IU says little about the class,
# and a bootstrap over scenes cannot show the variation it does not sample.
MIN_CLASS_SCENES = 3
NUM_RESAMPLES = 1000
CONFIDENCE = 0.95
# Resamples summed at once: bounds the (chunk, n, n) float64 array to ~13 MB for 40 classes.
_CHUNK = 1000


def check_count(name: str, value, minimum: int) -> int:
    """Returns ``value`` as an int after checking it is an integer ``>= minimum``.

    Raises:
        ValueError: naming ``name`` and the value when it is not an integer (a bool or a float
            counts as not one) or is below ``minimum``.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_summary_settings(min_class_pixels=MIN_CLASS_PIXELS, min_class_scenes=MIN_CLASS_SCENES,
                           num_resamples=NUM_RESAMPLES, seed=0, confidence=CONFIDENCE) -> None:
    """Checks the thresholds and bootstrap settings of :func:`summarize_scene_matrices`.

    Raises:
        ValueError: naming the first bad setting and its value.
    """
    check_count("min_class_pixels", min_class_pixels, 0)
    check_count("min_class_scenes", min_class_scenes, 0)
    check_count("num_resamples", num_resamples, 1)
    check_count("bootstrap seed", seed, 0)
    if isinstance(confidence, bool) or not isinstance(confidence, numbers.Real) or not (
        0 < confidence < 1
    ):
        raise ValueError(f"confidence must be a number in (0, 1), got {confidence!r}")


def stack_scene_matrices(scene_matrices) -> np.ndarray:
    """Returns the per-scene matrices as one (S, n, n) int64 array.

    Args:
        scene_matrices: A sequence of (n, n) count arrays or ``ConfusionMatrix`` objects, or an
            (S, n, n) array.

    Raises:
        ValueError: when there is no scene, or the matrices are not square and of one size, or
            hold negative counts.
    """
    if isinstance(scene_matrices, np.ndarray):
        stacked = scene_matrices
    else:
        stacked = [getattr(m, "matrix", m) for m in scene_matrices]
        if not stacked:
            raise ValueError("no scene matrices: the bootstrap needs at least one scene")
        shapes = {np.shape(m) for m in stacked}
        if len(shapes) != 1:
            raise ValueError(f"scene matrices differ in shape: {sorted(shapes)}")
        stacked = np.stack(stacked)
    if stacked.ndim != 3 or stacked.shape[1] != stacked.shape[2] or stacked.shape[0] == 0:
        raise ValueError(f"scene matrices must be (S >= 1, n, n), got shape {stacked.shape}")
    if np.any(stacked < 0):
        raise ValueError("scene matrices must hold counts >= 0")
    return stacked.astype(np.int64)


def _class_mask(gt_pixels, scenes, min_class_pixels: int, min_class_scenes: int) -> np.ndarray:
    return (gt_pixels >= min_class_pixels) & (scenes >= min_class_scenes)


def _masked_nanmean(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Mean over the last axis of the finite ``values`` where ``mask``; NaN where there is none."""
    keep = mask & ~np.isnan(values)
    count = keep.sum(axis=-1)
    total = np.where(keep, values, 0.0).sum(axis=-1)
    mean = np.full(count.shape, np.nan)
    np.divide(total, count, out=mean, where=count > 0)
    return mean


def _measures(matrices: np.ndarray, scenes: np.ndarray, min_class_pixels: int,
              min_class_scenes: int) -> dict[str, np.ndarray]:
    """Pixel accuracy, headline and all-present mean IU of (..., n, n) matrices.

    ``scenes`` is the (..., n) number of scenes in which each class occurs in ground truth.
    """
    matrices = np.asarray(matrices, dtype=np.float64)
    total = matrices.sum(axis=(-2, -1))
    correct = np.trace(matrices, axis1=-2, axis2=-1)
    accuracy = np.full(total.shape, np.nan)
    np.divide(correct, total, out=accuracy, where=total > 0)
    iu = per_class_iu(matrices)
    counted = _class_mask(matrices.sum(axis=-1), scenes, min_class_pixels, min_class_scenes)
    return {
        "pixel_accuracy": accuracy,
        "mean_iu": _masked_nanmean(iu, counted),
        "mean_iu_all_present": _masked_nanmean(iu, np.ones_like(counted)),
    }


def bootstrap_over_scenes(scene_matrices, min_class_pixels: int = MIN_CLASS_PIXELS,
                          min_class_scenes: int = MIN_CLASS_SCENES,
                          num_resamples: int = NUM_RESAMPLES, seed: int = 0,
                          confidence: float = CONFIDENCE) -> dict[str, list[float | None]]:
    """Percentile intervals of pixel accuracy and mean IU, scenes resampled with replacement.

    Args:
        scene_matrices: One (n, n) confusion matrix per scene (see :func:`stack_scene_matrices`).
        min_class_pixels: Ground-truth pixels a class needs to count in the headline mean IU.
        min_class_scenes: Scenes a class must occur in to count in the headline mean IU.
        num_resamples: Number of bootstrap resamples B.
        seed: Seed of the ``numpy.random.Generator`` that draws the scenes.
        confidence: Coverage of the interval (0.95: the 2.5th and 97.5th percentiles).

    Returns:
        ``{"pixel_accuracy": [low, high], "mean_iu": [..], "mean_iu_all_present": [..]}``; a
        bound is None when no resample defines the measure (e.g. no class passes the thresholds).

    Raises:
        ValueError: naming a bad setting, or on malformed matrices.
    """
    check_summary_settings(min_class_pixels, min_class_scenes, num_resamples, seed, confidence)
    stacked = stack_scene_matrices(scene_matrices)
    num_scenes, n = stacked.shape[0], stacked.shape[1]
    flat = stacked.reshape(num_scenes, n * n).astype(np.float64)
    occurs = (stacked.sum(axis=2) > 0).astype(np.float64)
    rng = np.random.default_rng(seed)
    values: dict[str, list[np.ndarray]] = {}
    for start in range(0, num_resamples, _CHUNK):
        size = min(_CHUNK, num_resamples - start)
        draws = rng.integers(0, num_scenes, size=(size, num_scenes))
        # How often each resample drew each scene: its weight in that resample's sum.
        cells = (np.arange(size)[:, None] * num_scenes + draws).ravel()
        weights = np.bincount(cells, minlength=size * num_scenes).reshape(size, num_scenes)
        weights = weights.astype(np.float64)
        sums = (weights @ flat).reshape(size, n, n)
        for key, value in _measures(sums, weights @ occurs, min_class_pixels,
                                    min_class_scenes).items():
            values.setdefault(key, []).append(value)
    tail = 100.0 * (1.0 - confidence) / 2.0
    intervals = {}
    for key, chunks in values.items():
        samples = np.concatenate(chunks)
        samples = samples[~np.isnan(samples)]
        if samples.size == 0:
            intervals[key] = [None, None]
        else:
            low, high = np.percentile(samples, [tail, 100.0 - tail])
            intervals[key] = [float(low), float(high)]
    return intervals


def _or_none(value) -> float | None:
    return None if value is None or np.isnan(value) else float(value)


def class_records(pooled: np.ndarray, scenes: np.ndarray, label_names, min_class_pixels: int,
                  min_class_scenes: int) -> list[dict]:
    """Returns one record per class of the pooled (n, n) matrix.

    Each record: ``id``, ``name``, ``iu`` (None where the union is empty), ``gt_pixels``,
    ``predicted_pixels``, ``scenes`` (scenes whose ground truth holds the class), ``present``
    (union non-empty: counted in ``mean_iu_all_present``), ``too_few`` (below either threshold,
    so not counted in the headline mean IU) and ``reason`` (why it is flagged, or "").
    """
    iu = per_class_iu(pooled)
    gt_pixels = pooled.sum(axis=1)
    predicted = pooled.sum(axis=0)
    records = []
    for k, name in enumerate(label_names):
        few_pixels = gt_pixels[k] < min_class_pixels
        few_scenes = scenes[k] < min_class_scenes
        reasons = []
        if few_pixels and gt_pixels[k] == 0 and predicted[k] > 0:
            # A false positive only: say so rather than "0 GT pixels < 2000; 0 scenes < 3".
            reasons.append(f"not in ground truth, {int(predicted[k])} pixels predicted")
        elif few_pixels:
            reasons.append(f"{int(gt_pixels[k])} GT pixels < {min_class_pixels}")
        if few_scenes and (gt_pixels[k] > 0 or not few_pixels):
            reasons.append(f"{int(scenes[k])} scenes < {min_class_scenes}")
        records.append({
            "id": k, "name": str(name), "iu": _or_none(iu[k]),
            "gt_pixels": int(gt_pixels[k]), "predicted_pixels": int(predicted[k]),
            "scenes": int(scenes[k]), "present": bool(not np.isnan(iu[k])),
            "too_few": bool(few_pixels or few_scenes), "reason": "; ".join(reasons),
        })
    return records


def summarize_scene_matrices(scene_matrices, label_names, min_class_pixels: int = MIN_CLASS_PIXELS,
                             min_class_scenes: int = MIN_CLASS_SCENES,
                             num_resamples: int = NUM_RESAMPLES, seed: int = 0,
                             confidence: float = CONFIDENCE) -> dict:
    """Point estimates, bootstrap intervals and per-class support from per-scene matrices.

    Args:
        scene_matrices: One (n, n) confusion matrix per scene (see :func:`stack_scene_matrices`).
        label_names: The n class names, indexed by label id.
        min_class_pixels, min_class_scenes, num_resamples, seed, confidence: See
            :func:`bootstrap_over_scenes`.

    Returns:
        A JSON-ready dict: ``pixel_accuracy``, ``pixel_accuracy_ci``, ``mean_iu`` (unflagged
        classes), ``mean_iu_ci``, ``mean_iu_all_present``, ``mean_iu_all_present_ci``,
        ``num_mean_iu_classes``, ``min_class_iu`` and ``min_class_iu_class`` (lowest unflagged
        class), ``flagged_classes`` (present but too few, by name), ``per_class`` (see
        :func:`class_records`), ``per_class_iu`` ({name: IU or None}), ``num_scenes``,
        ``interval_degenerate`` (fewer than two scenes: the interval is the point),
        ``thresholds`` and ``bootstrap`` (its settings). NaN measures are None.

    Raises:
        ValueError: naming a bad setting, on malformed matrices, or when the number of names is
            not the matrices' number of classes.
    """
    stacked = stack_scene_matrices(scene_matrices)
    names = list(label_names)
    if len(names) != stacked.shape[1]:
        raise ValueError(f"{len(names)} label names for {stacked.shape[1]}-class matrices")
    intervals = bootstrap_over_scenes(stacked, min_class_pixels, min_class_scenes, num_resamples,
                                      seed, confidence)
    pooled = stacked.sum(axis=0)
    scenes = (stacked.sum(axis=2) > 0).sum(axis=0)
    point = _measures(pooled, scenes, min_class_pixels, min_class_scenes)
    records = class_records(pooled, scenes, names, min_class_pixels, min_class_scenes)
    counted = [r for r in records if not r["too_few"] and r["iu"] is not None]
    lowest = min(counted, key=lambda r: r["iu"], default=None)
    return {
        "pixel_accuracy": _or_none(pooled_pixel_accuracy(pooled)),
        "pixel_accuracy_ci": intervals["pixel_accuracy"],
        "mean_iu": _or_none(point["mean_iu"]),
        "mean_iu_ci": intervals["mean_iu"],
        "mean_iu_all_present": _or_none(point["mean_iu_all_present"]),
        "mean_iu_all_present_ci": intervals["mean_iu_all_present"],
        "num_mean_iu_classes": len(counted),
        "min_class_iu": None if lowest is None else lowest["iu"],
        "min_class_iu_class": None if lowest is None else lowest["name"],
        "flagged_classes": [r["name"] for r in records if r["too_few"] and r["present"]],
        "per_class": records,
        "per_class_iu": {r["name"]: r["iu"] for r in records},
        "num_scenes": int(stacked.shape[0]),
        "interval_degenerate": bool(stacked.shape[0] < 2),
        "thresholds": {"min_class_pixels": int(min_class_pixels),
                       "min_class_scenes": int(min_class_scenes)},
        "bootstrap": {"num_resamples": int(num_resamples), "seed": int(seed),
                      "confidence": float(confidence), "unit": "scene",
                      "interval": "percentile"},
    }


__all__ = [
    "CONFIDENCE", "MIN_CLASS_PIXELS", "MIN_CLASS_SCENES", "NUM_RESAMPLES",
    "bootstrap_over_scenes", "check_count", "check_summary_settings", "class_records",
    "stack_scene_matrices", "summarize_scene_matrices",
]
