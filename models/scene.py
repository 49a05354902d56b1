"""Scene-population helpers: put catalog items into a shelf bin.

:func:`sample_drop_poses` places items a little above a bin's floor without overlapping, to be
dropped to rest by the physics; :func:`add_bin_contents` parses the items and makes those poses
the plant's default free-body poses. The bin's z axis is assumed to point up (the shelf stands
upright), which every shelf pose in this project satisfies.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from shelfpick.models.catalog import item_by_name
from shelfpick.models.items import ITEM_BODY_NAME, add_item, item_half_extents_m
from shelfpick.models.shelf import BinBox, bin_inner_box_W

# Items whose long axis is the axis of a round body may also be stood upright on their base.
_UPRIGHT_SHAPES = frozenset({"cylinder", "bottle", "cup", "sippy_cup"})
_BOXY_SHAPES = frozenset({"box", "slab"})

# How far above the floor (or the item below) a dropped item starts. The plant detects a contact
# only once the bodies already overlap at the start of a time step, so an item landing at speed v
# is first seen about v * time_step deep: from 1.5 cm (0.54 m/s) that is ~3 mm at 5 ms, and the
# stiff item contact then throws light items back out faster than they came (an 18 g toothbrush
# left bin_K over its 3 cm lip at 1.3 m/s). From 2 mm (0.2 m/s, ~1 mm) they land and stay.
DROP_HEIGHT_M = 0.002


def _resting_orientations(name: str, max_height_m: float) -> list[tuple[RotationMatrix, float]]:
    """Returns (R_BinItem before yaw, probability weight) choices that fit under max_height_m."""
    half = item_half_extents_m(name)
    shape = item_by_name(name).shape
    choices = [(RotationMatrix(), 1.0)]  # flat on the largest face: shortest dim up
    if shape in _BOXY_SHAPES and 2 * half[1] <= max_height_m:
        choices.append((RotationMatrix.MakeXRotation(np.pi / 2), 0.25))  # on its long edge
    if shape in _UPRIGHT_SHAPES and 2 * half[0] <= max_height_m:
        choices.append((RotationMatrix.MakeYRotation(-np.pi / 2), 0.5))  # standing: x up
    return choices


def sample_drop_poses(
    rng: np.random.Generator,
    bin_box_W: BinBox,
    item_names: Sequence[str],
    drop_height_m: float = DROP_HEIGHT_M,
    margin_m: float = 0.008,
    max_tries: int = 300,
) -> list[RigidTransform]:
    """Samples non-overlapping initial poses ``X_WItem`` inside a bin, to be dropped to rest.

    Each item lies on its largest face (or, for some, on its long edge or standing upright), with
    a random yaw, its bottom ``drop_height_m`` above the floor. Items are placed largest
    footprint first; when the floor is full an item is stacked above the ones it overlaps, but
    only where it would rest: its center over the footprint of a boxy item (box or slab, whose top
    is flat) that is the highest of those. The items' axis-aligned footprints (in the bin frame)
    never overlap at one level, with ``margin_m`` clearance, and stay ``margin_m`` inside the
    walls.

    Args:
        rng: The random source (the only randomness).
        bin_box_W: The bin's free inside, ``bin_inner_box_W(...)``.
        item_names: Catalog item names, repeats allowed.
        drop_height_m: Clearance above the floor (or the item below).
        margin_m: Clearance to walls and between items.
        max_tries: Random tries per item before stacking.

    Returns:
        One pose per item, in the order of ``item_names``.

    Raises:
        KeyError: naming an unknown item.
        ValueError: if an item cannot fit in the bin.
    """
    if drop_height_m < 0 or margin_m < 0:
        raise ValueError(f"drop_height_m={drop_height_m} and margin_m={margin_m} must be >= 0")
    half_bin = bin_box_W.half_size_m
    for name in item_names:
        item_by_name(name)
    order = sorted(
        range(len(item_names)),
        key=lambda i: -float(np.prod(item_half_extents_m(item_names[i])[:2])),
    )
    # (center, half extents, flat top) of each placed item's box in the bin frame.
    placed: list[tuple[np.ndarray, np.ndarray, bool]] = []
    poses: dict[int, RigidTransform] = {}
    max_height = 2 * half_bin[2] - drop_height_m - margin_m
    for i in order:
        name = item_names[i]
        pose = _place_item(
            rng, name, half_bin, placed, max_height, drop_height_m, margin_m, max_tries
        )
        if pose is None:
            raise ValueError(
                f"item {name!r} (dims {2 * item_half_extents_m(name)} m) does not fit in "
                f"{bin_box_W.name} (size {bin_box_W.size_m} m) next to the {len(placed)} items "
                "already placed"
            )
        poses[i] = bin_box_W.X_ShelfBin @ pose
    return [poses[i] for i in range(len(item_names))]


def _place_item(
    rng: np.random.Generator,
    name: str,
    half_bin: np.ndarray,
    placed: list[tuple[np.ndarray, np.ndarray, bool]],
    max_height: float,
    drop_height_m: float,
    margin_m: float,
    max_tries: int,
) -> RigidTransform | None:
    """Samples ``X_BinItem`` of one item clear of ``placed`` and appends its box to ``placed``.

    Returns:
        The pose, or None when no try fitted.
    """
    half_item = item_half_extents_m(name)
    choices = _resting_orientations(name, max_height)
    weights = np.array([w for _, w in choices])
    for attempt in range(2 * max_tries):
        R_tilt = choices[rng.choice(len(choices), p=weights / weights.sum())][0]
        # Long items only fit near-aligned with the bin's depth or width axis.
        yaw = (
            rng.uniform(-np.pi, np.pi)
            if attempt < max_tries // 2
            else rng.choice([0.0, np.pi / 2]) + rng.uniform(-0.1, 0.1)
        )
        R_BinItem = RotationMatrix.MakeZRotation(yaw) @ R_tilt
        half_aabb = np.abs(R_BinItem.matrix()) @ half_item
        room = half_bin[:2] - half_aabb[:2] - margin_m
        if np.any(room < 0) or 2 * half_aabb[2] > max_height:
            continue
        xy = rng.uniform(-room, room)
        bottom = -half_bin[2] + drop_height_m
        overlapping = [
            (c, h, flat)
            for c, h, flat in placed
            if np.all(np.abs(xy - c[:2]) < h[:2] + half_aabb[:2] + margin_m)
        ]
        if overlapping:
            if attempt < max_tries or not _rests_on(xy, overlapping):
                continue
            bottom = max(c[2] + h[2] for c, h, _ in overlapping) + drop_height_m
        center = np.array([xy[0], xy[1], bottom + half_aabb[2]])
        if center[2] + half_aabb[2] > half_bin[2] - margin_m:
            continue
        placed.append((center, half_aabb, item_by_name(name).shape in _BOXY_SHAPES))
        return RigidTransform(R_BinItem, center)
    return None


def _rests_on(xy: np.ndarray, overlapping: list[tuple[np.ndarray, np.ndarray, bool]]) -> bool:
    """Whether an item centered at ``xy`` and stacked on ``overlapping`` would rest there.

    The overlap test has a margin, so the highest overlapped item may not even be under the new
    one; and a lying bottle or a ball gives no footing. Stacked on either, the item falls the
    stack's height and, near the front, over the lip and out of the shelf. It rests when its
    center lies over the footprint of the highest overlapped item and that item's top is flat.
    """
    c, h, flat = max(overlapping, key=lambda box: box[0][2] + box[1][2])
    return flat and bool(np.all(np.abs(xy - c[:2]) <= h[:2]))


def add_bin_contents(
    plant: MultibodyPlant,
    bin_name: str,
    X_WShelf: RigidTransform,
    item_names: Sequence[str],
    rng: np.random.Generator | None = None,
) -> list[ModelInstanceIndex]:
    """Adds items to ``plant`` with default poses dropped into ``bin_name``.

    Args:
        plant: A MultibodyPlant that is not finalized.
        bin_name: ``bin_A`` .. ``bin_L``.
        X_WShelf: The shelf's pose in world.
        item_names: Catalog item names (repeats get suffixed instance names).
        rng: Random source for :func:`sample_drop_poses`; defaults to seed 0.

    Returns:
        The items' model instances, in the order of ``item_names``.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    poses = sample_drop_poses(rng, bin_inner_box_W(bin_name, X_WShelf), item_names)
    instances = []
    for name, X_WItem in zip(item_names, poses, strict=True):
        instance = add_item(plant, name)
        plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName(ITEM_BODY_NAME, instance), X_WItem)
        instances.append(instance)
    return instances
