"""Checks of perception inputs that name the bad value instead of failing deep in numpy.

The map update trusts its probability image to be a per-pixel distribution (the FCN's softmax);
one that is not (a bad predictor, a replayed log of another format, logits instead of
probabilities) would silently bias every voxel it touches, so it is refused here, by name.
"""

from __future__ import annotations

import numpy as np

# Float32 softmax rows over 40 classes sum to 1 within ~1e-6; 1e-3 leaves room for float16 logs.
PROBABILITY_SUM_TOLERANCE = 1e-3


def check_probability_image(
    probabilities, num_labels: int | None = None, tolerance: float = PROBABILITY_SUM_TOLERANCE
) -> np.ndarray:
    """Returns ``probabilities`` as an array after checking it is an (H, W, N) image of
    per-pixel distributions: finite, in [0, 1], rows summing to 1 within ``tolerance``.

    Raises:
        ValueError: naming the shape, the number of labels, or the worst pixel and its value.
    """
    if probabilities is None:
        raise ValueError("probability image is missing (None)")
    array = np.asarray(probabilities)
    if array.ndim != 3 or array.shape[2] < 2:
        raise ValueError(
            f"probability image must be (H, W, N) with N >= 2 labels, got shape {array.shape}"
        )
    if num_labels is not None and array.shape[2] != num_labels:
        raise ValueError(
            f"probability image has {array.shape[2]} labels, the map expects {num_labels}"
        )
    if array.size == 0:
        raise ValueError(f"probability image is empty, shape {array.shape}")
    finite = np.isfinite(array)
    if not finite.all():
        row, col, _ = np.argwhere(~finite)[0]
        raise ValueError(
            f"probability image is not finite at pixel (row {row}, col {col}): "
            f"{array[row, col].tolist()[:4]}..."
        )
    low, high = float(array.min()), float(array.max())
    if low < -tolerance or high > 1 + tolerance:
        raise ValueError(
            f"probability image values must be in [0, 1], got the range [{low:.4g}, {high:.4g}]"
        )
    sums = array.sum(axis=2, dtype=np.float64)
    error = np.abs(sums - 1.0)
    worst = np.unravel_index(int(np.argmax(error)), error.shape)
    if error[worst] > tolerance:
        raise ValueError(
            "probability image is not normalized: the labels of pixel "
            f"(row {worst[0]}, col {worst[1]}) sum to {sums[worst]:.6g}, not 1 "
            f"(tolerance {tolerance:g})"
        )
    return array


def check_depth_range(prefix: str, min_depth_m: float, max_depth_m: float) -> None:
    """Checks a sensor's usable depth range: ``0 <= min_depth_m < max_depth_m``.

    Raises:
        ValueError: naming ``{prefix}.min_depth_m`` or ``{prefix}.max_depth_m`` and its value.
    """
    if not min_depth_m >= 0:
        raise ValueError(f"{prefix}.min_depth_m must be >= 0, got {min_depth_m!r}")
    if not max_depth_m > min_depth_m:
        raise ValueError(
            f"{prefix}.max_depth_m must be > min_depth_m ({min_depth_m!r}), got {max_depth_m!r}"
        )
