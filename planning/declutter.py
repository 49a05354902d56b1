"""Declutter: which item hides the unseen part of the bin, and where in the bin it can go.

When no view finds the target, it is behind something. Each voxel the map never observed is
traced toward the camera; the first item voxel on the way is what hides it. The item that hides
the most unobserved voxels is moved aside, within the bin, to where the map shows free space:
its footprint shifted along the bin's width onto voxels observed free, far enough that most of
what it hid comes into the open.

Plain array code over a map's grid (:class:`~shelfpick.planning.view_information.MapGrid`
geometry and a per-voxel label array, ``-1`` where no label is occupied).
"""

import dataclasses
import math

import numpy as np
import scipy.ndimage
from pydrake.math import RigidTransform

from shelfpick.planning.grasp import GraspDecision
from shelfpick.planning.view_information import MapGrid

NO_LABEL = -1


@dataclasses.dataclass(frozen=True)
class Occluder:
    """The item that hides the most of the unobserved bin.

    Attributes:
        label: Its class id.
        hidden_voxels: Unobserved voxels it is the first item in front of (sampled, scaled back
            to all voxels).
        points_W: (N, 3) its occupied voxel centers.
    """

    label: int
    hidden_voxels: int
    points_W: np.ndarray

    def record(self) -> dict:
        """A JSON-ready dict (without the points)."""
        return {"label": self.label, "hidden_voxels": self.hidden_voxels,
                "num_voxels": int(len(self.points_W))}


def _box_frame(grid: MapGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    X_WBox = np.asarray(grid.X_WBox, dtype=np.float64)
    return X_WBox[:3, :3], X_WBox[:3, 3], 0.5 * np.asarray(grid.size_m, dtype=np.float64)


def _ijk_Box(grid: MapGrid, flat: np.ndarray) -> np.ndarray:
    ijk = np.stack(np.unravel_index(flat, grid.shape), axis=1)
    return -0.5 * np.asarray(grid.size_m) + (ijk + 0.5) * grid.voxel_size_m


def mask_points_W(grid: MapGrid, mask: np.ndarray) -> np.ndarray:
    """(N, 3) the world centers of the voxels set in ``mask`` (the grid's shape, or flat)."""
    R_WBox, p_WBox, _ = _box_frame(grid)
    return _ijk_Box(grid, np.flatnonzero(mask)) @ R_WBox.T + p_WBox


def find_occluder(
    grid: MapGrid,
    labels: np.ndarray,
    p_WCamera: np.ndarray,
    ignore_labels: tuple[int, ...] = (),
    sample_stride: int = 2,
) -> Occluder | None:
    """The item in front of the most unobserved voxels, seen from ``p_WCamera``.

    Args:
        grid: The map's grid (``observed`` is read).
        labels: (V,) each voxel's occupied label (``-1``: none).
        p_WCamera: Where the camera looks from (the standing point's view).
        ignore_labels: Labels that hide nothing movable (the background: floor and walls; the
            target itself).
        sample_stride: Every this many voxels along each axis is traced.

    Returns:
        The occluder, or None when no unobserved voxel is hidden by an item.
    """
    labels = np.asarray(labels).reshape(-1)
    shape = grid.shape
    if labels.shape != (int(np.prod(shape)),):
        raise ValueError(f"labels must have shape ({int(np.prod(shape))},), got {labels.shape}")
    if int(sample_stride) != sample_stride or sample_stride < 1:
        raise ValueError(f"sample_stride must be a positive integer, got {sample_stride!r}")
    unknown = ~np.asarray(grid.observed, dtype=bool).reshape(shape)
    sampled = np.zeros(shape, dtype=bool)
    sampled[::sample_stride, ::sample_stride, ::sample_stride] = True
    flat = np.flatnonzero(unknown & sampled)
    if not len(flat):
        return None
    R_WBox, p_WBox, half = _box_frame(grid)
    p_BoxCamera = R_WBox.T @ (np.asarray(p_WCamera, dtype=np.float64) - p_WBox)
    start = _ijk_Box(grid, flat)
    direction = p_BoxCamera - start
    length = np.linalg.norm(direction, axis=1)
    direction /= length[:, np.newaxis]
    step = grid.voxel_size_m
    num_steps = int(math.ceil(2.0 * float(np.linalg.norm(half)) / step))
    t = (np.arange(1, num_steps + 1) * step)[np.newaxis, :]
    points = start[:, np.newaxis, :] + t[..., np.newaxis] * direction[:, np.newaxis, :]
    inside = np.all(np.abs(points) < half, axis=2) & (t < length[:, np.newaxis])
    ijk = np.clip(np.floor((points + half) / step).astype(np.int64), 0, np.asarray(shape) - 1)
    along = labels[(ijk[..., 0] * shape[1] + ijk[..., 1]) * shape[2] + ijk[..., 2]]
    blocking = inside & (along != NO_LABEL) & ~np.isin(along, list(ignore_labels))
    hidden = np.any(blocking, axis=1)
    if not np.any(hidden):
        return None
    first = np.argmax(blocking[hidden], axis=1)
    blockers = along[hidden][np.arange(len(first)), first]
    values, counts = np.unique(blockers, return_counts=True)
    best = int(np.argmax(counts))
    label = int(values[best])
    points_W = mask_points_W(grid, item_mask(labels.reshape(shape), label))
    return Occluder(label=label, hidden_voxels=int(counts[best]) * sample_stride**3,
                    points_W=points_W)


def item_mask(labels: np.ndarray, label: int) -> np.ndarray:
    """(nx, ny, nz) bool: the largest 26-connected piece of ``label``'s voxels (mislabelled
    specks elsewhere, on walls or other items, are left out)."""
    mask = np.asarray(labels) == label
    pieces, count = scipy.ndimage.label(mask, structure=np.ones((3, 3, 3), dtype=bool))
    if count <= 1:
        return mask
    sizes = np.bincount(pieces.reshape(-1))[1:]
    return pieces == int(np.argmax(sizes)) + 1


def set_down_shift(
    grid: MapGrid,
    labels: np.ndarray,
    occluder_label: int,
    clearance_m: float = 0.03,
    step_m: float = 0.01,
    passable_labels: tuple[int, ...] = (),
    min_shift_fraction: float = 0.75,
) -> float | None:
    """How far along the bin's width (the box's y, m) the occluder can be set down, or None.

    The occluder's footprint (its largest piece's extent in x and y, from the floor to its top;
    :func:`item_mask`) is moved sideways by at least ``min_shift_fraction`` of its own width
    (then most of what it hid is in the open) and must land on voxels observed free (or inside
    its own box: free once it is lifted), at ``clearance_m`` from the bin's walls (the fingers
    stand beside it). The smallest such shift is returned, either way. Voxels of
    ``passable_labels`` count as free (the background: the floor's surface layer).

    Raises:
        ValueError: when the occluder has no voxels.
    """
    labels = np.asarray(labels).reshape(grid.shape)
    if not (labels == occluder_label).any():
        raise ValueError(f"the map holds no voxel of the occluder's label {occluder_label}")
    passable = (labels == NO_LABEL) | (labels == occluder_label) | np.isin(
        labels, list(passable_labels)
    )
    free = np.asarray(grid.observed, bool).reshape(grid.shape) & passable
    ijk = np.nonzero(item_mask(labels, occluder_label))
    lower = np.array([axis.min() for axis in ijk])
    upper = np.array([axis.max() for axis in ijk]) + 1
    # Where the item stands now is free once it is lifted (its inside was never observed).
    free[lower[0]:upper[0], lower[1]:upper[1], :upper[2]] = True
    voxel = grid.voxel_size_m
    width_voxels = int(upper[1] - lower[1])
    clearance_voxels = int(math.ceil(clearance_m / voxel))
    ny = grid.shape[1]
    shifts = sorted(
        {s for s in range(-ny, ny + 1) if abs(s) >= min_shift_fraction * width_voxels},
        key=lambda s: (abs(s), s),
    )
    step_voxels = max(1, int(round(step_m / voxel)))
    for shift in shifts:
        if shift % step_voxels:
            continue
        low_y, high_y = lower[1] + shift, upper[1] + shift
        if low_y < clearance_voxels or high_y > ny - clearance_voxels:
            continue
        # From the floor (the box's bottom layer) to the occluder's top.
        footprint = free[lower[0]:upper[0], low_y:high_y, :upper[2]]
        if footprint.size and footprint.all():
            return float(shift * voxel)
    return None


def width_axis_W(grid: MapGrid) -> np.ndarray:
    """The grid box's y axis in world: the bin's width, along which items are set down."""
    return np.asarray(grid.X_WBox, dtype=np.float64)[:3, 1]


def offset_grasp(grasp: GraspDecision, offset_W: np.ndarray) -> GraspDecision:
    """The grasp moved by ``offset_W`` (3,), its orientation kept."""
    offset_W = np.asarray(offset_W, dtype=float)
    moved = {
        name: getattr(grasp, name) + offset_W
        for name in ("p_WToolAbove", "p_WToolPregrasp", "p_WToolEntry")
        if getattr(grasp, name) is not None
    }
    X_WTool = grasp.X_WToolGrasp
    return dataclasses.replace(
        grasp, X_WToolGrasp=RigidTransform(X_WTool.rotation(), X_WTool.translation() + offset_W),
        **moved,
    )
