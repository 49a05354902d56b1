"""The target's model fit, robust to voxels the segmenter gave the target's label elsewhere.

The segmenter sometimes calls a patch of a neighbour the target: the map then holds the target's
voxels and, apart from them, a second blob with its label. No pose of the item's model explains
both, so the fit to all of them (:func:`shelfpick.perception.model_fit.fit_model`) is refused for
explaining too few. Then each blob (the voxels grouped as the target segment groups them, across
gaps of up to two voxels) large enough to fit is fitted alone, and of the fits that pass every
test of the fit the one that scores best stands (the blob the model matches most closely, free
space and neighbours counted: a neighbour's face can be as large as the target's, but the model
sticks out of it into carved space); the voxels it set aside are reported. A fit refused for
any other reason (too few voxels, out of the bin) stays refused.
"""

import dataclasses
import numbers

import numpy as np
import scipy.ndimage

from shelfpick.models.catalog import CatalogItem
from shelfpick.models.shelf import BinBox
from shelfpick.perception.label_map import LabelOccupancyMap
from shelfpick.perception.model_fit import (
    ModelFit,
    ModelFitConfig,
    fit_model,
    map_clip_box,
    map_evidence,
)

JOIN_GAP_VOXELS = 2
"""Target voxels this many voxels apart (or nearer) belong to one blob."""


@dataclasses.dataclass(frozen=True)
class TargetFit:
    """The fit that stands, and how many target voxels it set aside.

    Attributes:
        fit: The model fit (to all target voxels, or to one blob of them).
        other_points_W: (M, 3) the other items' voxels the fit was given.
        set_aside_points_W: (K, 3) the target voxels outside the blob the fit was made on
            (none when it was made on all of them): something occupies them, most likely a
            neighbour, so a grasp keeps clear of them as of another item's voxels.
        num_blobs: Blobs the target voxels form, counted when the fit to all of them explained
            too few; 1 when that fit stood, 0 when it was refused before fitting.
    """

    fit: ModelFit
    other_points_W: np.ndarray
    set_aside_points_W: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros((0, 3))
    )
    num_blobs: int = 0

    @property
    def set_aside_voxels(self) -> int:
        """How many target voxels the fit set aside."""
        return int(self.set_aside_points_W.shape[0])

    @property
    def obstacle_points_W(self) -> np.ndarray:
        """(M + K, 3) what a grasp keeps clear of: the other items' voxels and those set aside."""
        return np.concatenate([self.other_points_W, self.set_aside_points_W])


def blob_indices(points: np.ndarray, voxel_size_m: float,
                 join_gap_voxels: int = JOIN_GAP_VOXELS) -> list[np.ndarray]:
    """Groups voxel centers into blobs: voxels at most ``join_gap_voxels`` empty voxels apart
    (in any of the 26 directions) are one blob.

    Args:
        points: (N, 3) voxel centers of one grid (any frame the grid's axes are).
        voxel_size_m: The grid's voxel edge.
        join_gap_voxels: See above.

    Returns:
        Each blob's row indices into ``points``, the largest blob first.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if points.shape[0] == 0:
        return []
    ijk = np.round((points - points.min(axis=0)) / voxel_size_m).astype(np.int64)
    grid = np.zeros(ijk.max(axis=0) + 1 + 2 * join_gap_voxels, dtype=bool)
    ijk += join_gap_voxels
    grid[tuple(ijk.T)] = True
    cube = np.ones((3, 3, 3), dtype=bool)
    grown = scipy.ndimage.binary_dilation(grid, structure=cube, iterations=join_gap_voxels)
    labels, _ = scipy.ndimage.label(grown, structure=cube)
    of_point = labels[tuple(ijk.T)]
    blobs = [np.flatnonzero(of_point == label) for label in np.unique(of_point)]
    return sorted(blobs, key=len, reverse=True)


def _explains_too_few(fit: ModelFit, config: ModelFitConfig) -> bool:
    """Whether ``fit`` was fitted and refused for explaining too few of its voxels."""
    return (not fit.ok and fit.X_WModel is not None
            and fit.explained_fraction < config.min_explained_fraction)


def fit_target(
    shape: str,
    dims_m,
    target_points_W,
    free_points_W,
    other_points_W,
    voxel_size_m: float,
    bin_box: BinBox,
    config: ModelFitConfig | None = None,
    max_blobs: int = 3,
) -> TargetFit:
    """Fits the item's model to all target voxels, else to the blob of them it fits best.

    Args:
        shape, dims_m, target_points_W, free_points_W, other_points_W, voxel_size_m, bin_box,
            config: As :func:`shelfpick.perception.model_fit.fit_model` takes them.
        max_blobs: The largest blobs fitted alone, at most.

    Returns:
        The :class:`TargetFit`; its fit is the one to all voxels when that one is not refused
        for explaining too few, or when no blob's fit passes.

    Raises:
        ValueError: As :func:`shelfpick.perception.model_fit.fit_model` raises it, or for a
            ``max_blobs`` below 1.
    """
    if not (isinstance(max_blobs, numbers.Integral) and max_blobs >= 1):
        raise ValueError(f"max_blobs must be an integer >= 1, got {max_blobs!r}")
    config = config if config is not None else ModelFitConfig()

    def fit_on(points_W) -> ModelFit:
        return fit_model(shape, dims_m, points_W, free_points_W, other_points_W, voxel_size_m,
                         bin_box, config)

    # The fit to all of them checks the inputs (naming a bad array) before they are used here.
    whole = fit_on(target_points_W)
    target_W = np.asarray(target_points_W, dtype=np.float64).reshape(-1, 3)
    other_W = np.asarray(other_points_W, dtype=np.float64).reshape(-1, 3)
    if not _explains_too_few(whole, config):
        return TargetFit(whole, other_W, num_blobs=1 if whole.X_WModel is not None else 0)
    blobs = blob_indices(target_W, voxel_size_m)
    if len(blobs) < 2:
        return TargetFit(whole, other_W, num_blobs=len(blobs))
    best = None
    for rows in blobs[:max_blobs]:
        if len(rows) < config.min_target_voxels:
            break
        fit = fit_on(target_W[rows])
        if fit.ok and (best is None or fit.score > best[0].score):
            best = (fit, rows)
    if best is None:
        return TargetFit(whole, other_W, num_blobs=len(blobs))
    aside = np.ones(len(target_W), dtype=bool)
    aside[best[1]] = False
    return TargetFit(best[0], other_W, set_aside_points_W=target_W[aside], num_blobs=len(blobs))


def fit_target_to_map(
    label_map: LabelOccupancyMap,
    item: CatalogItem,
    bin_box: BinBox | None = None,
    config: ModelFitConfig | None = None,
) -> TargetFit:
    """:func:`fit_target` on ``label_map``'s evidence for ``item`` (its label is
    ``item.label``); ``bin_box`` None uses the map's clip box."""
    evidence = map_evidence(label_map, item.label)
    return fit_target(
        item.shape, item.dims_m, evidence.target_points_W, evidence.free_points_W,
        evidence.other_points_W, evidence.voxel_size_m,
        bin_box if bin_box is not None else map_clip_box(label_map), config,
    )


__all__ = ["JOIN_GAP_VOXELS", "TargetFit", "blob_indices", "fit_target", "fit_target_to_map"]
