"""Unstack: an item lying on the target comes along when the target is pulled out of the bin.

Items dropped into a bin pile up; one resting on the target rides on it when the target is lifted
and carried, and falls off the shelf at the lip or beside the tote. Before the target is grasped,
the map is searched for another item's voxels just above the target's top
(:func:`find_resting_item`); such an item is moved aside first, within the bin, onto floor the
map shows free (:func:`set_down_offset_Box`), as the declutter move does for an occluder.

The target's extent is its fitted model (its box, which also covers the part of its top that the
item on it hides) together with its own voxels. Plain array code over a map's grid
(:class:`~shelfpick.planning.view_information.MapGrid` geometry and a per-voxel label array,
``-1`` where no label is occupied); axes are the grid box's (x toward the bin's opening, y across,
z up).
"""

import dataclasses
import math

import numpy as np

from shelfpick.planning.declutter import NO_LABEL, item_mask, mask_points_W
from shelfpick.planning.grasp_layout import TargetBox
from shelfpick.planning.view_information import MapGrid


@dataclasses.dataclass
class UnstackConfig:
    """When an item counts as lying on the target, and how many are moved off it.

    Attributes:
        max_moves: Items moved off the target before it is grasped; 0 (the default, as
            measured in the README's benchmark: no item found on a target there had observed
            free floor to go to): never, and the pick drags what lies on it.
        max_gap_m: Another item's voxels at most this far above the target's top count as
            lying on it (its underside, hidden by the target, is never seen).
        min_contact_columns: ...when at least this many map columns hold them.
        min_item_voxels: An item's largest piece needs this many voxels (a few mislabelled
            voxels on the target's top are not an item).
        set_down_clearance_m: The moved item is set down this far from the bin's walls, and
            this far from what the map shows beside its new place, at least.
        set_down_step_m: The set-down offsets are searched on a grid this fine.
    """

    max_moves: int = 0
    max_gap_m: float = 0.025
    min_contact_columns: int = 6
    min_item_voxels: int = 30
    set_down_clearance_m: float = 0.02
    set_down_step_m: float = 0.01

    def validate(self, prefix: str = "UnstackConfig") -> None:
        """Raises ValueError naming the first bad field and its value."""
        for name in ("max_moves", "min_contact_columns", "min_item_voxels"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ValueError(f"{prefix}.{name} must be an integer >= 0, got {value!r}")
        for name in ("max_gap_m", "set_down_clearance_m", "set_down_step_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{prefix}.{name} must be > 0, got {value!r}")


@dataclasses.dataclass(frozen=True)
class RestingItem:
    """An item lying on the target.

    Attributes:
        label: Its class id.
        contact_columns: Map columns where its voxels lie just above the target's top.
        points_W: (N, 3) its occupied voxel centers (its largest piece).
    """

    label: int
    contact_columns: int
    points_W: np.ndarray

    def record(self) -> dict:
        """A JSON-ready dict (without the points)."""
        return {"label": self.label, "contact_columns": self.contact_columns,
                "num_voxels": int(len(self.points_W))}


def target_solid_mask(
    grid: MapGrid, labels: np.ndarray, target_label: int, target_box: TargetBox | None = None
) -> np.ndarray:
    """(nx, ny, nz) bool: the target's largest piece of voxels, and the voxels whose centers lie
    inside ``target_box`` (its fitted model) when given."""
    labels = np.asarray(labels).reshape(grid.shape)
    mask = item_mask(labels, target_label)
    if target_box is None:
        return mask
    p_Item = target_box.X_WItem.inverse().multiply(
        mask_points_W(grid, np.ones(grid.shape, dtype=bool)).T
    )
    inside = np.all(np.abs(p_Item) <= 0.5 * np.asarray(target_box.size_m)[:, None], axis=0)
    return mask | inside.reshape(grid.shape)


def find_resting_item(
    grid: MapGrid,
    labels: np.ndarray,
    target_label: int,
    target_box: TargetBox | None = None,
    ignore_labels: tuple[int, ...] = (),
    config: UnstackConfig | None = None,
) -> RestingItem | None:
    """The other item with the most map columns just above the target's top, or None.

    Args:
        grid: The map's grid.
        labels: (V,) each voxel's occupied label (``-1``: none).
        target_label: The target's label.
        target_box: The target's fitted model, when the fit holds.
        ignore_labels: Labels that are no item (the background: floor and walls).
        config: The thresholds (defaults when None).

    Raises:
        ValueError: for labels that do not match the grid.
    """
    config = config if config is not None else UnstackConfig()
    labels = np.asarray(labels).reshape(-1)
    if labels.shape != (int(np.prod(grid.shape)),):
        raise ValueError(
            f"labels must have shape ({int(np.prod(grid.shape))},), got {labels.shape}"
        )
    labels = labels.reshape(grid.shape)
    target = target_solid_mask(grid, labels, target_label, target_box)
    if not target.any():
        return None
    nz = grid.shape[2]
    # Each column's highest target voxel (-1: none), and the layers just above it.
    top = np.where(target.any(axis=2), nz - 1 - np.argmax(target[:, :, ::-1], axis=2), -1)
    gap = max(1, int(math.ceil(config.max_gap_m / grid.voxel_size_m)))
    k = np.arange(nz)[None, None, :]
    above = (top[:, :, None] >= 0) & (k > top[:, :, None]) & (k <= top[:, :, None] + gap)
    skip = {NO_LABEL, int(target_label), *(int(label) for label in ignore_labels)}
    best: RestingItem | None = None
    for label in np.unique(labels[above]):
        if int(label) in skip:
            continue
        piece = item_mask(labels, int(label))
        if np.count_nonzero(piece) < config.min_item_voxels:
            continue
        columns = int(np.count_nonzero((piece & above).any(axis=2)))
        if columns < config.min_contact_columns:
            continue
        if best is None or columns > best.contact_columns:
            best = RestingItem(int(label), columns, mask_points_W(grid, piece))
    return best


def set_down_offset_Box(
    grid: MapGrid,
    labels: np.ndarray,
    label: int,
    room_Box_m: tuple[float, float] = (0.0, 0.0),
    config: UnstackConfig | None = None,
    passable_labels: tuple[int, ...] = (),
) -> np.ndarray | None:
    """Where on the bin's floor the item of ``label`` can be set down: the (2,) offset along the
    box's x and y (m) nearest its place, or None.

    Its footprint (its largest piece's extent in x and y), grown by ``room_Box_m`` on each side
    (the open fingers beside it) and by the clearance, must stay inside the bin's walls and
    stand on voxels observed free from the floor to the item's top (its own voxels, lifted,
    count as free; what lies under it, the target, does not). Voxels of
    ``passable_labels`` count as free (the background: the floor's surface layer).

    Raises:
        ValueError: when the map holds no voxel of ``label``.
    """
    config = config if config is not None else UnstackConfig()
    labels = np.asarray(labels).reshape(grid.shape)
    piece = item_mask(labels, label)
    if not piece.any():
        raise ValueError(f"the map holds no voxel of the item's label {label}")
    free = np.asarray(grid.observed, bool).reshape(grid.shape) & (
        (labels == NO_LABEL) | piece | np.isin(labels, list(passable_labels))
    )
    ijk = np.nonzero(piece)
    lower = np.array([axis.min() for axis in ijk])
    upper = np.array([axis.max() for axis in ijk]) + 1
    voxel = grid.voxel_size_m
    grow = [int(math.ceil((config.set_down_clearance_m + abs(room)) / voxel))
            for room in room_Box_m]
    step = max(1, int(round(config.set_down_step_m / voxel)))
    nx, ny = grid.shape[:2]
    offsets = sorted(
        ((dx, dy) for dx in range(-nx, nx + 1, step) for dy in range(-ny, ny + 1, step)),
        key=lambda d: (d[0] ** 2 + d[1] ** 2, d),
    )
    for dx, dy in offsets:
        low = [lower[0] + dx - grow[0], lower[1] + dy - grow[1]]
        high = [upper[0] + dx + grow[0], upper[1] + dy + grow[1]]
        if min(low) < 0 or high[0] > nx or high[1] > ny:
            continue
        footprint = free[low[0]:high[0], low[1]:high[1], :upper[2]]
        if footprint.size and footprint.all():
            return np.array([dx, dy], dtype=float) * voxel
    return None
