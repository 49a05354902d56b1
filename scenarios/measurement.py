"""Ground-truth measurement of a pick run, outside the controller (reads the plant's true state).

What the paper measures, per view and at the end:

* box IU: the target's voxels against the voxels whose centers lie in the target's true oriented
  bounding box (:func:`shelfpick.perception.metrics3d.box_iou`);
* volume IU: against the target's voxelized true solid (the union of its drawn primitives; a
  revolved mesh such as the pencil cup counts as the solid it encloses);
* centroid error: the voxel centroid's distance to the target's true center (its body origin,
  the center of its bounding box);

and the paper's baseline, "the usual method": ONE view. Like for like, that view's frame goes
through the same map (a fresh map on the same grid, the same integration and carving) and the
same target segment as the multi-view map, and both are measured with the solid completion and
shell-only. The single view reported is the one where the segmenter saw the most target pixels
(chosen without ground truth); the view that ground truth says was best is reported beside it,
labelled so.

Pick success (:func:`pick_outcome`): the target rests inside the tote at the end and every other
item is still inside the shelf's bins.

Only measurement code may call these functions: the pipeline never reads ground truth.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform

from shelfpick.models.catalog import item_by_name
from shelfpick.models.items import item_box_corners_W, item_half_extents_m, item_primitives
from shelfpick.models.scene_config import OrderedPlace
from shelfpick.models.shelf import BIN_NAMES, bin_inner_box_W
from shelfpick.perception import metrics3d, model_fit
from shelfpick.perception.checkerboard_localization import pose_error
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.perception.map_integrator import integrate_frame
from shelfpick.perception.target_fit import fit_target_to_map
from shelfpick.perception.target_segment import TargetSegmentConfig, target_segment
from shelfpick.perception.voxel_grid import VoxelGrid
from shelfpick.systems.picking_controller import PickMode

REST_SPEED_M_PER_S = 0.05
# TruthVoxels reuses a voxelized truth while the item moved less than this (far below a voxel).
REUSE_MOTION_M = 1e-4
REUSE_MOTION_DEG = 0.01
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


NAN_MEASURES = SegmentMeasures(float("nan"), float("nan"), float("nan"))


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


def target_truth(station, plant_context, instance_name: str) -> TargetTruth:
    """Reads an item's (the target's) true pose from the plant."""
    item_name = station.item_names[instance_name]
    X_WItem = station.plant.EvalBodyPoseInWorld(plant_context, station.item_body(instance_name))
    return TargetTruth(
        X_WItem=X_WItem,
        box_size_m=2 * item_half_extents_m(item_name),
        p_WCenter=X_WItem.translation().copy(),
        item_name=item_name,
    )


def measure_segment(grid, mask: np.ndarray, centroid_W, truth: TargetTruth,
                    truth_voxels: TruthVoxels | None = None) -> SegmentMeasures:
    """Box IU, volume IU and centroid error of a voxel segment against the truth (voxelized on
    the grid by ``truth_voxels`` when given, which reuses it while the item has not moved)."""
    if not np.any(mask):
        return SegmentMeasures(float("nan"), float("nan"), float("nan"))
    truth_voxels = truth_voxels if truth_voxels is not None else TruthVoxels()
    true_box, true_solid = truth_voxels.get(grid, truth)
    box = metrics3d.voxel_counts(grid, mask, true_box).iou
    volume = metrics3d.volume_iou(grid, mask, true_solid)
    centroid = None if centroid_W is None else np.asarray(centroid_W, dtype=float)
    if centroid is not None and not np.all(np.isfinite(centroid)):
        centroid = None
    error = metrics3d.centroid_error_m(centroid, truth.p_WCenter)
    return SegmentMeasures(box, volume, error)


class TruthVoxels:
    """The truth's oriented box and solid voxelized on a grid, reused while the item has moved
    less than ``REUSE_MOTION_M`` and ``REUSE_MOTION_DEG`` (the target rests in its bin through the
    look-around, and voxelizing its solid costs more than the segment's other measures)."""

    def __init__(self):
        self._entries: dict[tuple, tuple[RigidTransform, np.ndarray, np.ndarray]] = {}

    def get(self, grid, truth: TargetTruth) -> tuple[np.ndarray, np.ndarray]:
        """(box, solid): the (nx, ny, nz) bool voxels inside the true box and the true solid."""
        grid = getattr(grid, "grid", grid)
        key = (truth.item_name, grid.shape, grid.voxel_size_m, grid.X_WBox.tobytes())
        entry = self._entries.get(key)
        if entry is not None:
            moved_m, moved_deg = pose_error(truth.X_WItem, entry[0])
            if moved_m < REUSE_MOTION_M and moved_deg < REUSE_MOTION_DEG:
                return entry[1], entry[2]
        box = metrics3d.voxels_in_oriented_box(grid, truth.X_WItem, truth.box_size_m)
        solid = metrics3d.voxelize_solid(grid, truth.inside_solid)
        if len(self._entries) >= 8:
            self._entries.clear()
        self._entries[key] = (RigidTransform(truth.X_WItem), box, solid)
        return box, solid


def single_view_map(
    grid: VoxelGrid,
    map_config: LabelMapConfig,
    target_label: int,
    depth: np.ndarray,
    probabilities: np.ndarray,
    intrinsics,
    X_WC,
) -> LabelOccupancyMap:
    """The usual method's map: one frame fused into a fresh map on ``grid`` with the same
    settings as the multi-view map.

    Args:
        grid: The multi-view map's grid (its box and voxel size).
        map_config: The multi-view map's settings.
        target_label: The target's label (the channel of a target-only map).
        depth: (H, W) depth image (m).
        probabilities: (H, W, N) the segmenter's output for the same frame.
        intrinsics: The camera's ``CameraIntrinsics``.
        X_WC: The camera pose.
    """
    label_map = LabelOccupancyMap(grid.X_WBox, grid.size_m, map_config, target_label=target_label)
    integrate_frame(label_map, np.asarray(depth, dtype=np.float32), probabilities, intrinsics,
                    X_WC)
    return label_map


def target_pixel_count(probabilities: np.ndarray, target_label: int) -> int:
    """How many pixels the segmenter labels as the target (its argmax): how much of the target
    a view shows, as far as perception can tell."""
    return int(np.count_nonzero(np.argmax(np.asarray(probabilities), axis=2) == target_label))


def measure_model_fit(label_map: LabelOccupancyMap, truth: TargetTruth) -> dict:
    """The target's catalog model fitted to the map (``perception.model_fit``: its pose and
    uncertainty) and, from the truth, its position and orientation error; the fit is reported
    beside the map-only segment, the reach does not use it yet.

    Returns:
        A JSON-able dict; ``reason`` says why a fit was refused (or failed on bad input).
    """
    item = item_by_name(truth.item_name)
    try:
        target_fit = fit_target_to_map(label_map, item)
        fit = target_fit.fit
        position_error_m, orientation_error_deg = model_fit.pose_error(
            fit, truth.X_WItem, item.shape, item.dims_m
        )
    except ValueError as error:
        return {"ok": False, "reason": f"ValueError: {error}"}
    return {
        "ok": fit.ok,
        "reason": fit.reason,
        "shape": fit.shape,
        "size_m": fit.size_m.tolist(),
        "X_WModel": None if fit.X_WModel is None else fit.X_WModel.tolist(),
        "score": fit.score,
        "position_std_m": np.asarray(fit.position_std_m).tolist(),
        "yaw_std_deg": fit.yaw_std_deg,
        "num_target_voxels": fit.num_target_voxels,
        "explained_fraction": fit.explained_fraction,
        "set_aside_voxels": target_fit.set_aside_voxels,
        "num_blobs": target_fit.num_blobs,
        "position_error_m": position_error_m,
        "orientation_error_deg": orientation_error_deg,
    }


def measure_map_segment(label_map: LabelOccupancyMap, target_label: int, solid_completion: bool,
                        truth: TargetTruth,
                        truth_voxels: TruthVoxels | None = None) -> SegmentMeasures:
    """The measures of the target segment of ``label_map`` (completed or shell-only)."""
    segment = target_segment(
        label_map, target_label, TargetSegmentConfig(solid_completion=solid_completion)
    )
    if segment.empty:
        return NAN_MEASURES
    return measure_segment(label_map.grid, segment.mask, segment.centroid_W, truth, truth_voxels)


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


# An item's center inside a bin's free box grown by this counts as in the bin (one lying on the
# bin's lip is still in it).
IN_BIN_MARGIN_M = 0.03
# An item counts as in the tote when its center is over the tote's inner footprint, no lower
# than this below its floor, and its lowest box corner no higher than this above the rim: it may
# lean on the rim, or rest on the items already in a filling tote.
TOTE_FLOOR_ALLOWANCE_M = 0.02
TOTE_RIM_ALLOWANCE_M = 0.05


def inside_tote(item: str, X_WItem: RigidTransform, place: OrderedPlace) -> bool:
    """Whether catalog item ``item`` posed at ``X_WItem`` lies in the tote (see
    ``TOTE_RIM_ALLOWANCE_M``)."""
    p_W = X_WItem.translation()
    p_bottom = np.asarray(place.p_WToteBottom_m, dtype=float)
    inner_half_xy = np.asarray(place.size_m[:2], dtype=float) / 2 - place.wall_thickness_m
    corners_W = item_box_corners_W(item, X_WItem)
    return bool(
        np.all(np.abs(p_W[:2] - p_bottom[:2]) <= inner_half_xy)
        and p_W[2] >= p_bottom[2] - TOTE_FLOOR_ALLOWANCE_M
        and corners_W[:, 2].min() <= p_bottom[2] + place.size_m[2] + TOTE_RIM_ALLOWANCE_M
    )


def pick_outcome(
    station, plant_context, target: str, place: OrderedPlace, p_WTarget_before=None,
    ignored_items: frozenset[str] = frozenset(),
) -> PickOutcome:
    """Judges the pick from the plant (measurement only).

    Args:
        station: The station.
        plant_context: Its plant's context.
        target: The target's instance name.
        place: The ordered place (the tote).
        p_WTarget_before: The target's position a moment (e.g. 0.5 s) earlier; when given, a
            target that moved less than ``REST_DISPLACEMENT_M`` since counts as at rest even if
            it spins in place (a point-contact artifact of round items standing on a floor).
    """
    plant = station.plant
    body = station.item_body(target)
    X_WTarget = plant.EvalBodyPoseInWorld(plant_context, body)
    p_WTarget = X_WTarget.translation()
    speed = float(
        np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(plant_context, body).translational())
    )
    in_tote = inside_tote(station.item_names[target], X_WTarget, place)
    bins = [bin_inner_box_W(b, station.X_WShelf) for b in BIN_NAMES]
    left = []
    for name in station.items:
        if name == target or name in ignored_items:
            continue
        p = plant.EvalBodyPoseInWorld(plant_context, station.item_body(name)).translation()
        if not any(bool(box.contains(p[None, :], margin_m=-IN_BIN_MARGIN_M)[0]) for box in bins):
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


# ---- the measurer of a pick run ------------------------------------------------------------------

# After the controller ends, measurement waits (ground truth) for the released item to come to
# rest: at least MIN, at most MAX seconds; rest is judged over REST_WINDOW_S.
MIN_SETTLE_AFTER_DONE_S = 1.0
MAX_SETTLE_AFTER_DONE_S = 5.0
REST_WINDOW_S = 0.5
# A failed pick is measured this long after the controller gave up.
AFTER_FAILURE_S = 0.5
VIEW_KEYS = ("t", "camera_speed", "fused", "box_iou", "volume_iou", "centroid_error_m")


class PickMeasurer:
    """Measures a pick as it runs, fed the root context after every simulation step.

    At every fused frame of the look-around it scores the target segment (box IU, volume IU,
    centroid error); at the start of every view's capture it also scores the paper's
    single-view baseline from that frame; when the controller plans the reach it keeps the map
    and its measures (``final``); after the controller ends it waits for the target to come to
    rest. Everything it reads of the truth it reads here, never in the pipeline.

    Args:
        systems: The pick diagram's handles (``scenarios.pipeline.PickSystems``).
        target: The target's instance name in the station.
        place: The ordered place.
        clip_box_W: The target bin's true inner box (the baseline's clip box).
        ignored_items: Items the outcome does not count as having left the shelf
            (:func:`pick_outcome`).
    """

    def __init__(self, systems, target: str, place: OrderedPlace, clip_box_W,
                 ignored_items: frozenset[str] = frozenset()):
        self._systems = systems
        self._ignored_items = frozenset(ignored_items)
        self._target = target
        self._place = place
        self._clip_box_W = clip_box_W
        self.views: list[dict] = []
        self.samples: list[dict] = []
        self.final: dict | None = None
        self.final_shell: dict | None = None
        self.final_map = None
        self.final_model_fit: dict | None = None
        self.first_view_images: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.mode_times: dict[str, float] = {}
        self._current = NAN_MEASURES
        self._last_revision = 0.0
        self._revision_at_view_start = 0.0
        self._last_view = -1
        self._was_capturing = False
        self._done_since: float | None = None
        self._target_positions: list[tuple[float, np.ndarray]] = []
        self._truth_voxels = TruthVoxels()

    def observe(self, context) -> bool:
        """Measures the state in ``context`` (the root context); returns True when the run is
        over (the controller ended and the target came to rest, or the failure was recorded)."""
        systems, t = self._systems, context.get_time()
        memory = systems.controller.memory(self._ctx(systems.controller, context))
        mode = memory.mode
        self.mode_times.setdefault(mode.name, t)
        revision = float(self._eval(systems.perception.fusion, "map_revision", context)[0])
        fused_now = revision > self._last_revision
        V_WC = self._eval_port(systems.source.ports.V_WC, context)
        camera_speed = float(np.linalg.norm(V_WC[3:]))
        if fused_now and mode == PickMode.LOOK_AROUND:
            self._current = self._measure_map(context)
        self.samples.append(
            {"t": t, "camera_speed": camera_speed, "fused": fused_now, **self._current.as_dict()}
        )
        self._last_revision = revision
        self._observe_view(context, t, camera_speed, revision)
        # The map the reach plans on: a declutter move looks again before it, and so does a
        # failed grasp whose hand touched the bin (the next plan's map is measured again).
        looking = (PickMode.LOCALIZE_SHELF, PickMode.LOOK_AROUND, PickMode.DECLUTTER)
        if mode == PickMode.LOOK_AROUND and self.final is not None:
            self.final = None
        if self.final is None and mode not in looking:
            self.final = self._measure_map(context).as_dict()
            self.final_map = self._eval(systems.perception.fusion, "map", context)
            self.final_shell = self._measure_shell(context).as_dict()
            if self.final_map is not None:
                self.final_model_fit = measure_model_fit(self.final_map, self._truth(context))
        if mode not in (PickMode.DONE, PickMode.FAILED):
            return False
        self._done_since = t if self._done_since is None else self._done_since
        if mode == PickMode.FAILED:
            # A pick that failed with its hand in the bin backs out first: the world it leaves
            # (a work order's next pick starts there) has the arm clear of the shelf.
            return t >= max(self._done_since + AFTER_FAILURE_S, memory.trajectory.end_time())
        self._target_positions.append((t, self._truth(context).p_WCenter))
        at_rest = self.outcome(context).target_at_rest
        return t >= self._done_since + MAX_SETTLE_AFTER_DONE_S or (
            at_rest and t >= self._done_since + MIN_SETTLE_AFTER_DONE_S
        )

    def outcome(self, context) -> PickOutcome:
        """The pick's outcome from the plant now (rest judged over the last REST_WINDOW_S)."""
        t = context.get_time()
        before = [p for t_p, p in self._target_positions if t_p <= t - REST_WINDOW_S]
        station = self._systems.station
        return pick_outcome(
            station, station.plant_context(context), self._target, self._place,
            before[-1] if before else None, self._ignored_items,
        )

    def best_baseline(self, shell: bool = False) -> dict:
        """The single view where the segmenter saw the most target pixels (no ground truth
        chooses it), completed or shell-only."""
        best = max(self.views, key=lambda view: view["target_pixels"], default=None)
        return _baseline_entry(best, "baseline_shell" if shell else "baseline")

    def ground_truth_best_baseline(self) -> dict:
        """The single view whose completed segment ground truth scores best (box IU): an upper
        bound no method could choose, reported for comparison only."""
        scored = [view for view in self.views if view["baseline"]["box_iou"] is not None]
        best = max(scored, key=lambda view: view["baseline"]["box_iou"], default=None)
        return _baseline_entry(best, "baseline")

    def _observe_view(self, context, t: float, camera_speed: float, revision: float) -> None:
        controller = self._systems.controller
        view = int(self._eval(controller, "view_index", context)[0])
        if view != self._last_view and view >= 0:
            self._revision_at_view_start = revision
            self._last_view = view
        capturing = self._eval(controller, "capturing", context)[0] == 1.0
        if capturing and not self._was_capturing:
            if self.first_view_images is None:
                self.first_view_images = head_camera_images(self._systems.station, context)
            truth = self._truth(context)
            target_pixels, completed, shell = self._single_view_baseline(context, truth)
            self.views.append(
                {
                    "view": view,
                    "t": t,
                    "camera_speed": camera_speed,
                    "fused": revision > self._revision_at_view_start,
                    **self._measure_map(context).as_dict(),
                    "target_pixels": target_pixels,
                    "baseline": completed.as_dict(),
                    "baseline_shell": shell.as_dict(),
                }
            )
        self._was_capturing = capturing

    def _truth(self, context) -> TargetTruth:
        station = self._systems.station
        return target_truth(station, station.plant_context(context), self._target)

    def _measure_map(self, context) -> SegmentMeasures:
        perception = self._systems.perception
        mask = self._eval(perception.target_segment, "target_mask", context)
        label_map = self._eval(perception.fusion, "map", context)
        if mask is None or label_map is None:
            return NAN_MEASURES
        centroid = self._eval(perception.target_segment, "centroid_W", context)
        return measure_segment(label_map.grid, mask, centroid, self._truth(context),
                               self._truth_voxels)

    def _measure_shell(self, context) -> SegmentMeasures:
        """The multi-view map's target segment without the solid completion."""
        label_map = self._eval(self._systems.perception.fusion, "map", context)
        if label_map is None:
            return NAN_MEASURES
        return measure_map_segment(label_map, self._target_label(), False, self._truth(context),
                                   self._truth_voxels)

    def _single_view_baseline(
        self, context, truth: TargetTruth
    ) -> tuple[int, SegmentMeasures, SegmentMeasures]:
        """The usual method on the current frame, like for like: the frame alone through a fresh
        map on the multi-view map's grid (the true bin's grid before the first fused frame), then
        the same target segment; returns the target's pixel count and the segment's measures
        completed and shell-only."""
        systems = self._systems
        # The usual method sees the same (possibly faulty) sensor as the map.
        sensor = systems.sensor_faults
        if sensor is not None:
            depth = self._eval(sensor, "depth_image", context).data
            X_WC = self._eval(sensor, "X_WC", context)
        else:
            depth = self._eval_port(systems.source.ports.depth_image, context).data
            X_WC = self._eval_port(systems.source.ports.X_WC, context)
        perception = systems.perception
        probabilities = self._eval(perception.segmenter, "probabilities", context)
        label_map = self._eval(perception.fusion, "map", context)
        box = self._clip_box_W
        map_config = perception.fusion.map_config
        grid = label_map.grid if label_map is not None else VoxelGrid(
            box.X_ShelfBin.GetAsMatrix4(), box.size_m, map_config.voxel_size_m
        )
        target_label = self._target_label()
        view_map = single_view_map(
            grid, map_config, target_label, np.squeeze(depth), probabilities,
            perception.fusion.intrinsics, X_WC,
        )
        return (
            target_pixel_count(probabilities, target_label),
            measure_map_segment(view_map, target_label, True, truth, self._truth_voxels),
            measure_map_segment(view_map, target_label, False, truth, self._truth_voxels),
        )

    def _target_label(self) -> int:
        return self._systems.perception.target_segment.target_label

    @staticmethod
    def _ctx(system, context):
        return system.GetMyContextFromRoot(context)

    def _eval(self, system, port_name: str, context):
        return read_port(system, port_name, context)

    def _eval_port(self, port, context):
        return port.Eval(self._ctx(port.get_system(), context))


def _baseline_entry(view: dict | None, key: str) -> dict:
    if view is None:
        return {"box_iou": None, "volume_iou": None, "centroid_error_m": None, "view": None,
                "target_pixels": None}
    return {**view[key], "view": view["view"], "target_pixels": view["target_pixels"]}


def true_target_bin_box(scenario):
    """The target bin's true inner box in world (the single-view baseline's clip box before the
    first fused frame): ground truth, so it lives with the measurement."""
    return bin_inner_box_W(scenario.target.bin, scenario.X_WShelf_rigid())


def read_port(system, port_name: str, root_context):
    """Evaluates ``system``'s output port ``port_name`` in the diagram's ``root_context``."""
    return system.GetOutputPort(port_name).Eval(system.GetMyContextFromRoot(root_context))


def head_camera_images(station, context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The head camera's color (RGB), catalog labels and depth now (for ``views.png``)."""
    station_context = station.diagram.GetMyContextFromRoot(context)

    def image(name):
        return np.array(station.diagram.GetOutputPort(name).Eval(station_context).data, copy=True)

    return (
        image("color_image")[:, :, :3],
        image("catalog_label_image")[:, :, 0],
        image("depth_image")[:, :, 0],
    )
