"""The order's list of a bin's contents as a prior on the segmentation.

An APC task file lists every bin's items by name (not where they lie). A pixel inside the bin
shows one of them or the shelf, so the segmenter's probabilities of every other item are
confusions: :func:`restrict_to_labels` removes them and renormalizes each pixel over the labels
the order allows (and the background, always). Plain code; ``systems/fcn_segmenter.py`` applies it
to every frame.
"""

from collections.abc import Iterable

import numpy as np

from shelfpick.models.catalog import BACKGROUND_LABEL


def allowed_label_mask(labels: Iterable[int], num_labels: int) -> np.ndarray:
    """Returns the (num_labels,) bool mask of ``labels`` and the background.

    Raises:
        ValueError: naming a label outside ``[0, num_labels)`` or not an integer.
    """
    mask = np.zeros(int(num_labels), dtype=bool)
    mask[BACKGROUND_LABEL] = True
    for label in labels:
        if isinstance(label, bool) or int(label) != label or not 0 <= int(label) < num_labels:
            raise ValueError(f"allowed labels must be integers in [0, {num_labels}), got {label!r}")
        mask[int(label)] = True
    return mask


def restrict_to_labels(probabilities: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Keeps the allowed labels' probabilities and renormalizes every pixel over them.

    A pixel whose whole mass was on labels that are not allowed becomes background: the network
    saw none of the items the bin holds there.

    Args:
        probabilities: (H, W, N) float32, rows summing to 1.
        allowed: (N,) bool mask (:func:`allowed_label_mask`).

    Returns:
        A new (H, W, N) float32 array whose rows sum to 1, zero outside ``allowed``.

    Raises:
        ValueError: when the mask's length is not the image's N.
    """
    probabilities = np.asarray(probabilities, dtype=np.float32)
    allowed = np.asarray(allowed, dtype=bool)
    if probabilities.ndim != 3 or allowed.shape != (probabilities.shape[2],):
        raise ValueError(
            f"allowed must be a mask of the probabilities' {probabilities.shape[2:]} labels, "
            f"got shape {allowed.shape} for an image of shape {probabilities.shape}"
        )
    restricted = probabilities * allowed.astype(np.float32)
    total = restricted.sum(axis=2, keepdims=True)
    empty = total[..., 0] <= 0
    np.divide(restricted, total, out=restricted, where=total > 0)
    restricted[empty] = 0.0
    restricted[empty, BACKGROUND_LABEL] = 1.0
    return restricted


__all__ = ["allowed_label_mask", "restrict_to_labels"]
