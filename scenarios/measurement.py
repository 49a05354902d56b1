"""Ground-truth measurement of a pick run, outside the controller (reads the plant's true state).

What the paper measures, per view and at the end:

* box IU: the target's voxels against the voxels whose centers lie in the target's true oriented
  bounding box (:func:`shelfpick.perception.metrics3d.box_iou`);
* volume IU: against the target's voxelized true solid (the union of its drawn primitives; a
  revolved mesh such as the pencil cup counts as the solid it encloses);
* centroid error: the voxel centroid's distance to the target's true center (its body origin,
  the center of its bounding box);

and the paper's baseline, "the usual method": the target's pixels of ONE view (the segmenter's
argmax) registered to 3D by that view's depth, voxelized on the same grid, measured the same way;
the best single view is reported.

Pick success (:func:`pick_outcome`): the target rests inside the tote at the end and every other
item is still inside the shelf's bins.

Only measurement code may call these functions: the pipeline never reads ground truth.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform

from shelfpick.models.items import item_half_extents_m, item_primitives
from shelfpick.models.shelf import BIN_NAMES, bin_inner_box_W
from shelfpick.perception import metrics3d
from shelfpick.perception.camera_model import depth_image_to_points_W, points_in_box_mask

REST_SPEED_M_PER_S = 0.05
REST_DISPLACEMENT_M = 0.005


@dataclasses.dataclass
class TargetTruth:
    """The target's true geometry at one instant.

    Attributes:
        X_WItem: The item body's pose.
        box_size_m: Its oriented bounding box's edges (body axes; the box is centered on the body).
        p_WCenter: The true center.
        item_name: The catalog name.
    """

    X_WItem: RigidTransform
    box_size_m: np.ndarray
    p_WCenter: np.ndarray
    item_name: str

    def inside_solid(self, points_W: np.ndarray) -> np.ndarray:
        """(N,) bool: which world points lie inside the item's solid."""
        return points_inside_item(self.item_name, self.X_WItem, points_W)


@dataclasses.dataclass
class SegmentMeasures:
    """The paper's measures of one voxel segment (NaN when the segment is empty)."""

    box_iou: float
    volume_iou: float
    centroid_error_m: float

    def as_dict(self) -> dict[str, float | None]:
        return {
            key: (None if value is None or not math.isfinite(value) else float(value))
            for key, value in dataclasses.asdict(self).items()
        }


def points_inside_item(item_name: str, X_WItem: RigidTransform, points_W: np.ndarray) -> np.ndarray:
    """(N,) bool: points inside the union of the item's drawn primitives.

    Raises:
        ValueError: when ``points_W`` is not (N, 3).
    """
    points_W = np.asarray(points_W, dtype=float)
    if points_W.ndim != 2 or points_W.shape[1] != 3:
        raise ValueError(f"points_W must be (N, 3), got shape {points_W.shape}")
    points_B = X_WItem.inverse().multiply(points_W.T).T
    inside = np.zeros(len(points_W), dtype=bool)
    for primitive in item_primitives(item_name):
        if not primitive.visual:
            continue
        points_G = primitive.X_BG.inverse().multiply(points_B.T).T
        if primitive.kind == "box":
            half = np.asarray(primitive.params) / 2
            inside |= np.all(np.abs(points_G) <= half, axis=1)
        elif primitive.kind == "cylinder":
            radius, length = primitive.params
            inside |= (np.hypot(points_G[:, 0], points_G[:, 1]) <= radius) & (
                np.abs(points_G[:, 2]) <= length / 2
            )
        elif primitive.kind == "sphere":
            inside |= np.linalg.norm(points_G, axis=1) <= primitive.params[0]
        elif primitive.kind == "mesh" and primitive.mesh is not None:
            # The solid a revolved profile encloses: its outer radius over its z range.
            profile = np.asarray(primitive.mesh[1], dtype=float) * primitive.params[0]
            radius = profile[:, 0].max()
            z_low, z_high = profile[:, 1].min(), profile[:, 1].max()
            if z_high - z_low < 0.01:  # a decoration band, not a solid
                continue
            inside |= (np.hypot(points_G[:, 0], points_G[:, 1]) <= radius) & (
                (points_G[:, 2] >= z_low) & (points_G[:, 2] <= z_high)
            )
    return inside


def target_truth(station, plant_context, instance_name: str | None = None) -> TargetTruth:
    """Reads the target's (or another item's) true pose from the plant."""
    instance_name = instance_name or station.target_instance_name
    item_name = station.item_names[instance_name]
    X_WItem = station.plant.EvalBodyPoseInWorld(plant_context, station.item_body(instance_name))
    return TargetTruth(
        X_WItem=X_WItem,
        box_size_m=2 * item_half_extents_m(item_name),
        p_WCenter=X_WItem.translation().copy(),
        item_name=item_name,
    )


def points_to_mask(grid, points_W: np.ndarray) -> np.ndarray:
    """(nx, ny, nz) bool: the voxels of ``grid`` holding at least one of the points."""
    mask = np.zeros(grid.num_voxels, dtype=bool)
    points_W = np.asarray(points_W, dtype=np.float32).reshape(-1, 3)
    if len(points_W):
        flat, _ = grid.points_to_voxels(points_W)
        mask[flat] = True
    return mask.reshape(grid.shape)


def measure_segment(grid, mask: np.ndarray, centroid_W, truth: TargetTruth) -> SegmentMeasures:
    """Box IU, volume IU and centroid error of a voxel segment against the truth."""
    if not np.any(mask):
        return SegmentMeasures(float("nan"), float("nan"), float("nan"))
    box = metrics3d.box_iou(grid, mask, truth.X_WItem, truth.box_size_m)
    volume = metrics3d.volume_iou(grid, mask, truth.inside_solid)
    centroid = None if centroid_W is None else np.asarray(centroid_W, dtype=float)
    if centroid is not None and not np.all(np.isfinite(centroid)):
        centroid = None
    error = metrics3d.centroid_error_m(centroid, truth.p_WCenter)
    return SegmentMeasures(box, volume, error)


def single_view_points_W(
    depth: np.ndarray,
    probabilities: np.ndarray,
    intrinsics,
    X_WC,
    target_label: int,
    clip_box,
) -> np.ndarray:
    """The usual method's points: the target's pixels (argmax) of one view, in 3D, in the bin.

    Args:
        depth: (H, W) depth image (m).
        probabilities: (H, W, N) the segmenter's output for the same frame.
        intrinsics: The camera's ``CameraIntrinsics``.
        X_WC: The camera pose.
        target_label: The target's label.
        clip_box: The bin's box (a ``BinBox`` in world) the points are kept inside.
    """
    depth = np.asarray(depth, dtype=np.float32).reshape(intrinsics.height, intrinsics.width)
    labels = np.argmax(np.asarray(probabilities), axis=2).reshape(-1)
    points_W, pixel_indices = depth_image_to_points_W(depth, intrinsics, X_WC)
    points_W = np.asarray(points_W)[labels[pixel_indices] == target_label]
    if clip_box is not None and len(points_W):
        points_W = points_W[
            points_in_box_mask(points_W, clip_box.X_ShelfBin, np.asarray(clip_box.size_m))
        ]
    return points_W


def measure_single_view(grid, points_W: np.ndarray, truth: TargetTruth) -> SegmentMeasures:
    """The usual method's measures of one view's target points."""
    mask = points_to_mask(grid, points_W)
    centroid = points_W.mean(axis=0) if len(points_W) else None
    return measure_segment(grid, mask, centroid, truth)


@dataclasses.dataclass
class PickOutcome:
    """Whether the pick succeeded, from the plant's true state.

    Attributes:
        success: Target in the tote and at rest, and nothing else left the shelf.
        target_in_tote: The target's center lies inside the tote's inner box.
        target_at_rest: Its speed is below ``REST_SPEED_M_PER_S`` (or it stayed in place).
        items_left_shelf: The other items that are no longer inside any bin.
        p_WTarget: The target's final position.
    """

    success: bool
    target_in_tote: bool
    target_at_rest: bool
    items_left_shelf: list[str]
    p_WTarget: list[float]


def pick_outcome(station, plant_context, p_WTarget_before=None) -> PickOutcome:
    """Judges the pick from the plant (measurement only).

    Args:
        station: The station.
        plant_context: Its plant's context.
        p_WTarget_before: The target's position a moment (e.g. 0.5 s) earlier; when given, a
            target that moved less than ``REST_DISPLACEMENT_M`` since counts as at rest even if
            it spins in place (a point-contact artifact of round items standing on a floor).
    """
    place = station.scenario.ordered_place
    plant = station.plant
    target = station.target_instance_name
    body = station.item_body(target)
    p_WTarget = plant.EvalBodyPoseInWorld(plant_context, body).translation()
    speed = float(
        np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(plant_context, body).translational())
    )
    p_bottom = np.asarray(place.p_WToteBottom_m, dtype=float)
    inner_half_xy = np.asarray(place.size_m[:2], dtype=float) / 2 - place.wall_thickness_m
    in_tote = bool(
        np.all(np.abs(p_WTarget[:2] - p_bottom[:2]) <= inner_half_xy)
        and p_bottom[2] - 0.02 <= p_WTarget[2] <= p_bottom[2] + place.size_m[2] + 0.05
    )
    bins = [bin_inner_box_W(b, station.X_WShelf) for b in BIN_NAMES]
    left = []
    for name in station.items:
        if name == target:
            continue
        p = plant.EvalBodyPoseInWorld(plant_context, station.item_body(name)).translation()
        if not any(bool(box.contains(p[None, :], margin_m=-0.03)[0]) for box in bins):
            left.append(name)
    at_rest = speed < REST_SPEED_M_PER_S
    if p_WTarget_before is not None:
        moved = float(np.linalg.norm(p_WTarget - np.asarray(p_WTarget_before, dtype=float)))
        at_rest = at_rest or moved < REST_DISPLACEMENT_M
    return PickOutcome(
        success=in_tote and at_rest and not left,
        target_in_tote=in_tote,
        target_at_rest=at_rest,
        items_left_shelf=left,
        p_WTarget=p_WTarget.tolist(),
    )
