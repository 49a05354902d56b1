"""3D segmentation measures of a label map against ground truth (measurement code only).

All measures compare sets of voxels of one :class:`~shelfpick.perception.voxel_grid.VoxelGrid`:

* Box IU (the paper's): ``V_tp / (V_tp + V_fp + V_fn)`` between a label's occupied voxels and
  the voxels whose centers lie in the ground-truth oriented bounding box.
* Volume IU: the same against a voxelized ground-truth solid, given as a boolean grid or as an
  inside test evaluated at the voxel centers.
* Centroid error: the distance between the voxel centroid and the true center.

Ground truth enters here and in dataset generation only; the pipeline never reads it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from shelfpick.perception.camera_model import as_pose_matrix, invert_pose
from shelfpick.perception.label_map import LabelOccupancyMap
from shelfpick.perception.voxel_grid import VoxelGrid


@dataclasses.dataclass(frozen=True)
class VoxelCounts:
    """True positive, false positive and false negative voxel counts.

    Attributes:
        true_positive: Voxels predicted and in the truth.
        false_positive: Voxels predicted, not in the truth.
        false_negative: Voxels in the truth, not predicted.
    """

    true_positive: int
    false_positive: int
    false_negative: int

    @property
    def iou(self) -> float:
        """``tp / (tp + fp + fn)``; NaN when both sets are empty."""
        union = self.true_positive + self.false_positive + self.false_negative
        return self.true_positive / union if union else float("nan")


def _grid_of(grid_or_map) -> VoxelGrid:
    if isinstance(grid_or_map, LabelOccupancyMap):
        return grid_or_map.grid
    if isinstance(grid_or_map, VoxelGrid):
        return grid_or_map
    raise ValueError(f"expected a VoxelGrid or LabelOccupancyMap, got {type(grid_or_map).__name__}")


def _as_mask(grid: VoxelGrid, mask: np.ndarray, name: str) -> np.ndarray:
    """A flat (V,) bool view of a (nx, ny, nz) or (V,) mask."""
    mask = np.asarray(mask)
    if mask.dtype != bool:
        raise ValueError(f"{name} must be a boolean grid, got dtype {mask.dtype}")
    if mask.shape not in (grid.shape, (grid.num_voxels,)):
        raise ValueError(
            f"{name} has shape {mask.shape}, expected the grid's {grid.shape} or "
            f"({grid.num_voxels},)"
        )
    return mask.reshape(-1)


def voxel_counts(grid_or_map, predicted: np.ndarray, truth: np.ndarray) -> VoxelCounts:
    """Counts tp/fp/fn between two boolean grids of the same grid."""
    grid = _grid_of(grid_or_map)
    predicted = _as_mask(grid, predicted, "predicted")
    truth = _as_mask(grid, truth, "truth")
    true_positive = int(np.count_nonzero(predicted & truth))
    return VoxelCounts(
        true_positive=true_positive,
        false_positive=int(np.count_nonzero(predicted)) - true_positive,
        false_negative=int(np.count_nonzero(truth)) - true_positive,
    )


def voxels_in_oriented_box(grid_or_map, X_WB, size_m) -> np.ndarray:
    """(nx, ny, nz) bool: the voxels whose centers lie in an oriented box.

    Args:
        grid_or_map: The grid (or a map, for its grid).
        X_WB: The box's pose (frame at its center), RigidTransform or 4x4.
        size_m: The box's (3,) edge lengths.
    """
    grid = _grid_of(grid_or_map)
    size_m = np.asarray(size_m, dtype=np.float64)
    if size_m.shape != (3,) or not np.all(size_m > 0):
        raise ValueError(f"size_m must be 3 positive lengths, got {size_m.tolist()}")
    X_BW = invert_pose(as_pose_matrix(X_WB, "X_WB"))
    X_BBox = X_BW @ grid.X_WBox
    centers_B = X_BBox[:3, :3] @ grid.centers_Box().astype(np.float64)
    centers_B += X_BBox[:3, 3][:, np.newaxis]
    inside = np.all(np.abs(centers_B) <= 0.5 * size_m[:, np.newaxis], axis=0)
    return inside.reshape(grid.shape)


def voxelize_solid(grid_or_map, inside_test: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """(nx, ny, nz) bool: the voxels whose centers pass ``inside_test``.

    Args:
        grid_or_map: The grid (or a map).
        inside_test: Maps (N, 3) float64 world points to an (N,) bool array.
    """
    grid = _grid_of(grid_or_map)
    centers_W = grid.centers_W().astype(np.float64)
    inside = np.asarray(inside_test(centers_W))
    if inside.shape != (grid.num_voxels,):
        raise ValueError(
            f"inside_test returned shape {inside.shape}, expected ({grid.num_voxels},)"
        )
    return inside.astype(bool).reshape(grid.shape)


def box_iou(grid_or_map, predicted: np.ndarray, X_WGt, gt_size_m) -> float:
    """The paper's 3D box IU of a predicted voxel set against a ground-truth oriented box.

    Args:
        grid_or_map: The grid of ``predicted``.
        predicted: (nx, ny, nz) bool, e.g. ``label_map.occupied_mask(label)`` or a completion.
        X_WGt: The ground-truth box pose (frame at its center).
        gt_size_m: Its (3,) edge lengths.

    Returns:
        ``V_tp / (V_tp + V_fp + V_fn)``, NaN when both sets are empty.
    """
    truth = voxels_in_oriented_box(grid_or_map, X_WGt, gt_size_m)
    return voxel_counts(grid_or_map, predicted, truth).iou


def volume_iou(grid_or_map, predicted: np.ndarray, gt_solid) -> float:
    """3D volume IU of a predicted voxel set against a voxelized ground-truth solid.

    Args:
        grid_or_map: The grid of ``predicted``.
        predicted: (nx, ny, nz) bool.
        gt_solid: A boolean grid of the same shape, or an inside test mapping (N, 3) world points
            to (N,) bool (evaluated at the voxel centers).
    """
    grid = _grid_of(grid_or_map)
    if callable(gt_solid):
        truth = voxelize_solid(grid, gt_solid)
    else:
        truth = gt_solid
    return voxel_counts(grid, predicted, truth).iou


def label_box_iou(label_map: LabelOccupancyMap, label: int, X_WGt, gt_size_m) -> float:
    """Box IU of ``label``'s occupied voxels (the paper's measure)."""
    return box_iou(label_map, label_map.occupied_mask(label), X_WGt, gt_size_m)


def centroid_error_m(centroid_W, p_WGt) -> float:
    """Distance between a centroid and the true center; NaN when the centroid is None."""
    if centroid_W is None:
        return float("nan")
    centroid_W = np.asarray(centroid_W, dtype=np.float64)
    p_WGt = np.asarray(p_WGt, dtype=np.float64)
    if centroid_W.shape != (3,) or p_WGt.shape != (3,):
        raise ValueError(
            f"centroid_W and p_WGt must be 3-vectors, got shapes {centroid_W.shape} and "
            f"{p_WGt.shape}"
        )
    return float(np.linalg.norm(centroid_W - p_WGt))


def mask_centroid_W(grid_or_map, mask: np.ndarray) -> np.ndarray | None:
    """(3,) mean world center of a voxel set, None when empty."""
    grid = _grid_of(grid_or_map)
    flat = np.flatnonzero(_as_mask(grid, mask, "mask"))
    if flat.size == 0:
        return None
    return grid.centers_W(flat).astype(np.float64).mean(axis=0)
