"""Is the item in the tote? The head camera's frame, segmented, back-projected into the tote.

The place check after a release: the pixels the segmenter labels as the target whose depth
returns fall inside the tote's inner box (above its floor, inside its walls) are the evidence that
the item lies in the tote. Plain code; ``systems/tote_check.py`` is its adapter.
"""

import dataclasses

import numpy as np

from shelfpick.models.catalog import BACKGROUND_LABEL
from shelfpick.perception.camera_model import (
    CameraIntrinsics,
    check_probability_image,
    depth_image_to_points_W,
    points_in_box_mask,
)


@dataclasses.dataclass(frozen=True)
class ToteBox:
    """The tote's inner box in world (axis-aligned).

    Attributes:
        center_W: (3,) its center.
        size_m: (3,) its extents.
    """

    center_W: np.ndarray
    size_m: np.ndarray

    @staticmethod
    def from_tote(p_WToteBottom_m, size_m, wall_thickness_m: float) -> "ToteBox":
        """The inside of a tote whose outer bottom center is ``p_WToteBottom_m``."""
        outer = np.asarray(size_m, dtype=float)
        inner = outer - np.array([2, 2, 1]) * wall_thickness_m
        bottom = np.asarray(p_WToteBottom_m, dtype=float)
        center = bottom + np.array([0.0, 0.0, wall_thickness_m + inner[2] / 2])
        return ToteBox(center_W=center, size_m=inner)


@dataclasses.dataclass(frozen=True)
class ToteView:
    """What one frame shows inside the tote.

    Attributes:
        object_pixels: Depth returns inside the tote above its floor (something lies there).
        target_pixels: Those of them the segmenter labels as the target (argmax).
        other_label: The label (not the target's, not the background's) the segmenter gives
            most of the others, -1 when none.
        other_label_pixels: How many it gives that label.
    """

    object_pixels: int
    target_pixels: int
    other_label: int = -1
    other_label_pixels: int = 0


def pixels_in_tote(
    depth: np.ndarray,
    probabilities: np.ndarray,
    intrinsics: CameraIntrinsics,
    X_WC,
    target_label: int,
    box: ToteBox,
    floor_margin_m: float = 0.005,
    wall_margin_m: float = 0.01,
) -> ToteView:
    """Counts the depth returns inside ``box`` above its floor, and the target's among them.

    Args:
        depth: (H, W) z-depth in meters.
        probabilities: (H, W, N) the segmenter's output for the same frame.
        intrinsics: The camera's intrinsics.
        X_WC: The camera's pose.
        target_label: The target's label.
        box: The tote's inner box; returns within ``floor_margin_m`` of its floor are the floor,
            within ``wall_margin_m`` of a wall the wall (depth noise puts some inside).
        floor_margin_m: See ``box``.
        wall_margin_m: See ``box``.

    Raises:
        ValueError: for images that do not match the intrinsics, or a label out of range.
    """
    probabilities = check_probability_image(probabilities, intrinsics)
    if not 0 <= int(target_label) < probabilities.shape[2]:
        raise ValueError(
            f"target_label must be in [0, {probabilities.shape[2]}), got {target_label!r}"
        )
    points_W, pixels = depth_image_to_points_W(depth, intrinsics, X_WC)
    size = np.asarray(box.size_m, dtype=float).copy()
    center = np.asarray(box.center_W, dtype=float).copy()
    size -= np.array([2 * wall_margin_m, 2 * wall_margin_m, floor_margin_m])
    center[2] += floor_margin_m / 2
    X_WBox = np.eye(4)
    X_WBox[:3, 3] = center
    inside = points_in_box_mask(points_W, X_WBox, size)
    flat = probabilities.reshape(-1, probabilities.shape[2])
    labels = np.argmax(flat[pixels[inside]], axis=1)
    counts = np.bincount(labels, minlength=probabilities.shape[2])
    others = counts.copy()
    others[[int(target_label), BACKGROUND_LABEL]] = 0
    other_label = int(np.argmax(others))
    return ToteView(
        object_pixels=int(np.count_nonzero(inside)),
        target_pixels=int(counts[int(target_label)]),
        other_label=other_label if others[other_label] > 0 else -1,
        other_label_pixels=int(others[other_label]),
    )
