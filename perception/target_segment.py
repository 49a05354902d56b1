"""The target's segment in a label occupancy map: its occupied shell, cleaned of specks, and the
solid under it (the part of the item no view could see).

This is the one segment the pipeline uses: the controller reaches to its centroid, the map
visualizer draws it, and measurement scores it.

The solid: the voxels of the shell's bounding box in the grid (= bin) axes, extended down to the
bin floor (an item rests on what is under it), that no view carved free and that no other item's
label occupies, stopping in each column at the first voxel of another item (an item the target
lies on). Background voxels do not stop a column: inside a bin the background is only its floor,
walls and ceiling, which nothing lies under, so a background voxel inside the target's box is a
segmentation error on the target's surface. The views look down through the bin's opening, so
the shell already spans the item's top to its back edge; what the completion adds is what the
bin's front lip and the item's own top hide.

(No ``from __future__ import annotations``: ``TargetSegmentConfig`` is loaded with
``yaml_load_typed``, which needs the field types as real types.)
"""

import dataclasses

import numpy as np
import scipy.ndimage

from shelfpick.models.catalog import BACKGROUND_LABEL
from shelfpick.perception.label_map import NO_LABEL, LabelOccupancyMap

# Shell pieces, joined across gaps of up to this many voxels, smaller than this fraction of the
# largest piece are specks (mislabelled pixels).
_JOIN_GAP_VOXELS = 2
_SPECK_FRACTION = 0.1


@dataclasses.dataclass
class TargetSegmentConfig:
    """How the target's segment is taken from the map.

    Attributes:
        solid_completion: Fill the target's occluded interior under its shell (beyond the
            paper); False keeps the occupied shell only.
    """

    solid_completion: bool = True


@dataclasses.dataclass(frozen=True)
class TargetSegment:
    """The target's voxels in a map.

    Attributes:
        mask: (nx, ny, nz) bool over the map's grid.
        points_W: (N, 3) float32 voxel centers in world.
        centroid_W: (3,) mean of ``points_W``; NaN when the segment is empty.
    """

    mask: np.ndarray | None
    points_W: np.ndarray
    centroid_W: np.ndarray

    @property
    def empty(self) -> bool:
        return self.points_W.shape[0] == 0


EMPTY_SEGMENT = TargetSegment(None, np.zeros((0, 3), np.float32), np.full(3, np.nan))


def target_segment_mask(
    label_map: LabelOccupancyMap, target_label: int, solid_completion: bool
) -> np.ndarray:
    """The target's voxels: its occupied shell without specks, and with ``solid_completion``
    the shell's solid (see the module's docstring).

    Args:
        label_map: The map.
        target_label: The target's label.
        solid_completion: Add the solid under the shell.

    Returns:
        (nx, ny, nz) bool over the map's grid.
    """
    shell = label_map.occupied_mask(target_label)
    if not shell.any():
        return shell
    # Components of the shell grown by the join gap, so that a segmenter's holes do not split one
    # item into pieces.
    cube = np.ones((3, 3, 3), dtype=bool)
    grown = scipy.ndimage.binary_dilation(shell, structure=cube, iterations=_JOIN_GAP_VOXELS)
    components, count = scipy.ndimage.label(grown, structure=cube)
    if count > 1:
        sizes = np.bincount(components[shell])[1:]
        keep = np.flatnonzero(sizes >= _SPECK_FRACTION * sizes.max()) + 1
        shell = shell & np.isin(components, keep)
    if not solid_completion:
        return shell
    ijk = np.nonzero(shell)
    lower = [int(axis.min()) for axis in ijk]
    upper = [int(axis.max()) + 1 for axis in ijk]
    box = np.zeros_like(shell)
    box[lower[0] : upper[0], lower[1] : upper[1], : upper[2]] = True
    labels = label_map.label_flat().reshape(shell.shape)
    other = (labels != NO_LABEL) & (labels != target_label) & (labels != BACKGROUND_LABEL) & box
    carved = label_map.miss_count.reshape(shell.shape) > 0
    # Below another label's voxel (at or above in the same column) the target cannot be.
    under_other = np.flip(np.cumsum(np.flip(other, axis=2), axis=2), axis=2) > 0
    return (box & ~carved & ~under_other) | shell


def target_segment(
    label_map: LabelOccupancyMap | None, target_label: int, config: TargetSegmentConfig
) -> TargetSegment:
    """The target's segment in ``label_map`` (:data:`EMPTY_SEGMENT` when there is none)."""
    if label_map is None:
        return EMPTY_SEGMENT
    mask = target_segment_mask(label_map, target_label, config.solid_completion)
    if not mask.any():
        return EMPTY_SEGMENT
    points_W = np.asarray(
        label_map.grid.centers_W(np.flatnonzero(mask.reshape(-1))), dtype=np.float32
    )
    return TargetSegment(mask, points_W, points_W.astype(np.float64).mean(axis=0))
