"""The geometry of a voxel grid over an oriented clip box, and of voxel segments.

The clip box frame ``Box`` sits at the box center with its axes along the box edges; the box spans
``[-size_m/2, size_m/2)``. Voxel ``(i, j, k)`` covers
``[-size_m/2 + (i, j, k) * voxel_size_m, ... + voxel_size_m)`` in Box, so the grid starts at the box
corner and has ``ceil(size_m / voxel_size_m)`` voxels per axis (the last layer overhangs the box
when the size is not a multiple of the voxel size; points outside the box are still ignored).
Flat voxel indices are C-order over ``(nx, ny, nz)``.

The segment functions take a segment's voxel centers (one label's occupied voxels, or a completed
segment) and return its centroid and bounding boxes.
"""

import math

import numpy as np

from shelfpick.perception.camera_model import as_pose_matrix, invert_pose


class VoxelGrid:
    """The geometry of a grid aligned with an oriented clip box (immutable).

    Args:
        X_WBox: The clip box's pose (frame at its center), RigidTransform or 4x4.
        size_m: The box's (3,) edge lengths along its own axes.
        voxel_size_m: The voxel edge length.

    Raises:
        ValueError: On a bad pose, a non-positive size or voxel size.
    """

    def __init__(self, X_WBox, size_m, voxel_size_m: float):
        self._X_WBox = as_pose_matrix(X_WBox, "X_WBox")
        size_m = np.asarray(size_m, dtype=np.float64)
        if size_m.shape != (3,) or not np.all(np.isfinite(size_m)) or not np.all(size_m > 0):
            raise ValueError(f"size_m must be 3 finite positive lengths, got {size_m.tolist()}")
        if not (math.isfinite(voxel_size_m) and voxel_size_m > 0):
            raise ValueError(f"voxel_size_m must be finite and > 0, got {voxel_size_m}")
        self._size_m = size_m
        self._voxel_size_m = float(voxel_size_m)
        # The tolerance keeps 0.30 / 0.005 at 60 voxels despite float rounding.
        self._shape = tuple(int(n) for n in np.ceil(size_m / voxel_size_m - 1e-6))
        self._centers_Box = None
        for array in (self._X_WBox, self._size_m):
            array.flags.writeable = False

    @property
    def X_WBox(self) -> np.ndarray:
        """The clip box pose as a read-only 4x4 array."""
        return self._X_WBox

    @property
    def size_m(self) -> np.ndarray:
        return self._size_m

    @property
    def voxel_size_m(self) -> float:
        return self._voxel_size_m

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxels along the box's x, y, z axes."""
        return self._shape

    @property
    def num_voxels(self) -> int:
        return self._shape[0] * self._shape[1] * self._shape[2]

    @property
    def voxel_volume_m3(self) -> float:
        return self._voxel_size_m**3

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, VoxelGrid)
            and np.array_equal(self._X_WBox, other._X_WBox)
            and np.array_equal(self._size_m, other._size_m)
            and self._voxel_size_m == other._voxel_size_m
        )

    def __repr__(self) -> str:
        return (
            f"VoxelGrid(shape={self._shape}, voxel_size_m={self._voxel_size_m}, "
            f"size_m={self._size_m.tolist()})"
        )

    def centers_Box(self) -> np.ndarray:
        """(3, V) float32 voxel centers in the box frame (cached, read-only)."""
        if self._centers_Box is None:
            axes = [
                -0.5 * self._size_m[axis] + (np.arange(n) + 0.5) * self._voxel_size_m
                for axis, n in enumerate(self._shape)
            ]
            grids = np.meshgrid(*axes, indexing="ij")
            centers = np.stack([g.reshape(-1) for g in grids]).astype(np.float32)
            centers.flags.writeable = False
            self._centers_Box = centers
        return self._centers_Box

    def centers_W(self, flat_indices: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) float32 world positions of the given voxels' centers (all voxels if None)."""
        if flat_indices is None:
            flat_indices = np.arange(self.num_voxels)
        ijk = np.stack(np.unravel_index(np.asarray(flat_indices), self._shape), axis=1)
        p_Box = -0.5 * self._size_m + (ijk + 0.5) * self._voxel_size_m
        return (p_Box @ self._X_WBox[:3, :3].T + self._X_WBox[:3, 3]).astype(np.float32)

    def points_to_voxels(self, points_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Finds the voxels of world points.

        Returns:
            ``(flat_indices, inside)``: the (M,) int64 voxel index of each point inside the clip
            box, and the (N,) bool mask saying which points were inside.
        """
        points_W = np.asarray(points_W, dtype=np.float64).reshape(-1, 3)
        X_BoxW = invert_pose(self._X_WBox)
        scaled = (points_W @ X_BoxW[:3, :3].T + X_BoxW[:3, 3] + 0.5 * self._size_m) / (
            self._voxel_size_m
        )
        with np.errstate(invalid="ignore"):
            inside = np.all((scaled >= 0) & (scaled < self._size_m / self._voxel_size_m), axis=1)
        ijk = np.minimum(np.floor(scaled[inside]).astype(np.int64), np.array(self._shape) - 1)
        return np.ravel_multi_index(ijk.T, self._shape), inside


def segment_centroid_W(points_W: np.ndarray) -> np.ndarray | None:
    """Mean of (N, 3) points as float64, or None when N is 0."""
    if len(points_W) == 0:
        return None
    return np.asarray(points_W, dtype=np.float64).mean(axis=0)


def segment_axis_aligned_box_W(
    points_W: np.ndarray, voxel_size_m: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """World-axis bounds of the voxel cubes centered at ``points_W`` (the grid's own axes are the
    box's; this bounds the cubes' centers padded by half a voxel), or None when empty."""
    if len(points_W) == 0:
        return None
    points_W = np.asarray(points_W, dtype=np.float64)
    half = 0.5 * voxel_size_m
    return points_W.min(axis=0) - half, points_W.max(axis=0) + half


def segment_oriented_box_W(
    points_W: np.ndarray, voxel_size_m: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """PCA-oriented bounding box of voxel centers, padded by one voxel per axis.

    Returns:
        ``(X_WObb, size_m)``: a 4x4 pose whose axes are the principal axes (largest extent
        first, right-handed) centered on the box, and its (3,) edge lengths; None when empty.
    """
    if len(points_W) == 0:
        return None
    points_W = np.asarray(points_W, dtype=np.float64)
    mean = points_W.mean(axis=0)
    centered = points_W - mean
    if len(points_W) >= 3:
        _, eigenvectors = np.linalg.eigh(centered.T @ centered)
        R_WObb = eigenvectors[:, ::-1].copy()
    else:
        R_WObb = np.eye(3)
    if np.linalg.det(R_WObb) < 0:
        R_WObb[:, 2] *= -1
    p_Obb = centered @ R_WObb
    lower, upper = p_Obb.min(axis=0), p_Obb.max(axis=0)
    X_WObb = np.eye(4)
    X_WObb[:3, :3] = R_WObb
    X_WObb[:3, 3] = mean + R_WObb @ (0.5 * (lower + upper))
    return X_WObb, (upper - lower) + voxel_size_m
