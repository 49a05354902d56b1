"""2D segmentation measures: one confusion matrix accumulated over a dataset, and what it yields.

Definitions (the paper's and FCN's, used by the whole project):

* ``n_ij``: number of pixels of ground-truth class i predicted as class j, summed over all images.
* ``t_i = sum_j n_ij``: number of ground-truth pixels of class i.
* pixel accuracy ``sum_i n_ii / sum_i t_i``.
* per-class IU ``n_ii / (t_i + sum_j n_ji - n_ii)`` (intersection over union); NaN where the union
  is empty (the class neither occurs nor is predicted).
* mean IU: the mean of the per-class IU over classes present (``nanmean``). As in FCN's reference
  code, a class is present when its union is non-empty, so a class that is predicted but absent
  from the ground truth counts with IU 0.
"""

from __future__ import annotations

import numpy as np


class ConfusionMatrix:
    """Accumulates ``n_ij`` (ground truth i, predicted j) over any number of label images.

    Args:
        num_classes: Number of classes; labels must be in ``[0, num_classes)``.
        ignore_label: Optional ground-truth value whose pixels are not counted (e.g. 255).
    """

    def __init__(self, num_classes: int, ignore_label: int | None = None):
        if num_classes < 1:
            raise ValueError(f"num_classes must be >= 1, got {num_classes}")
        self.num_classes = int(num_classes)
        self.ignore_label = ignore_label
        self.matrix = np.zeros((self.num_classes, self.num_classes), dtype=np.int64)

    def reset(self) -> None:
        """Clears the counts."""
        self.matrix[:] = 0

    def update(self, gt: np.ndarray, pred: np.ndarray) -> None:
        """Adds one (or a batch of) label image(s).

        Args:
            gt: Integer ground-truth labels, any shape.
            pred: Integer predicted labels, the same shape as ``gt``.

        Raises:
            ValueError: on a shape mismatch, non-integer labels, or labels out of range.
        """
        gt = np.asarray(gt)
        pred = np.asarray(pred)
        if gt.shape != pred.shape:
            raise ValueError(f"gt shape {gt.shape} != pred shape {pred.shape}")
        for name, array in (("gt", gt), ("pred", pred)):
            if array.size and not np.issubdtype(array.dtype, np.integer):
                raise ValueError(f"{name} must hold integer labels, got dtype {array.dtype}")
        gt = gt.reshape(-1).astype(np.int64)
        pred = pred.reshape(-1).astype(np.int64)
        if self.ignore_label is not None:
            keep = gt != self.ignore_label
            gt, pred = gt[keep], pred[keep]
        if gt.size == 0:
            return
        for name, array in (("gt", gt), ("pred", pred)):
            low, high = int(array.min()), int(array.max())
            if low < 0 or high >= self.num_classes:
                bad = low if low < 0 else high
                raise ValueError(
                    f"{name} label {bad} out of range [0, {self.num_classes - 1}]"
                )
        counts = np.bincount(
            self.num_classes * gt + pred, minlength=self.num_classes * self.num_classes
        )
        self.matrix += counts.reshape(self.num_classes, self.num_classes)

    def pixel_accuracy(self) -> float:
        """See :func:`pixel_accuracy`."""
        return pixel_accuracy(self.matrix)

    def mean_iu(self) -> float:
        """See :func:`mean_iu`."""
        return mean_iu(self.matrix)

    def per_class_iu(self) -> np.ndarray:
        """See :func:`per_class_iu`."""
        return per_class_iu(self.matrix)

    def summary(self) -> dict[str, float]:
        """Returns ``{"pixel_accuracy": .., "mean_iu": ..}``."""
        return {"pixel_accuracy": self.pixel_accuracy(), "mean_iu": self.mean_iu()}


def _check_matrix(confusion: np.ndarray) -> np.ndarray:
    confusion = np.asarray(confusion)
    if confusion.ndim != 2 or confusion.shape[0] != confusion.shape[1]:
        raise ValueError(f"confusion matrix must be square (n, n), got shape {confusion.shape}")
    return confusion.astype(np.float64)


def pixel_accuracy(confusion: np.ndarray) -> float:
    """Returns ``sum n_ii / sum t_i``; NaN for an empty matrix."""
    confusion = _check_matrix(confusion)
    total = confusion.sum()
    if total == 0:
        return float("nan")
    return float(np.trace(confusion) / total)


def per_class_iu(confusion: np.ndarray) -> np.ndarray:
    """Returns the (n,) IU per class, NaN where the class neither occurs nor is predicted.

    A stack of matrices (..., n, n) gives the (..., n) IU of each (the bootstrap's resamples).
    """
    confusion = np.asarray(confusion)
    if confusion.ndim < 2 or confusion.shape[-1] != confusion.shape[-2]:
        raise ValueError(f"confusion matrix must be square (n, n), got shape {confusion.shape}")
    confusion = confusion.astype(np.float64)
    intersection = np.diagonal(confusion, axis1=-2, axis2=-1)
    union = confusion.sum(axis=-1) + confusion.sum(axis=-2) - intersection
    iu = np.full(union.shape, np.nan)
    np.divide(intersection, union, out=iu, where=union > 0)
    return iu


def mean_iu(confusion: np.ndarray) -> float:
    """Returns the nanmean of :func:`per_class_iu` (NaN when no class is present)."""
    iu = per_class_iu(confusion)
    if np.all(np.isnan(iu)):
        return float("nan")
    return float(np.nanmean(iu))
