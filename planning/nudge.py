"""Nudge: drag the target away from the side wall it lies against, fingertips on its top.

An item flush against a bin's side wall leaves no room for a finger beside it, and a bin's low
ceiling often leaves none for a top pinch either: every grasp is refused or fails its IK. A
person pulls such an item away from the wall first. The nudge does that with the closed
fingertips: the hand enters through the opening pitched down, the fingertips press on the item's
top (a few millimeters into it, so the arm's stiffness presses) and move sideways toward the
bin's middle, dragging the item by friction, then lift off and back out; the robot then looks
around again and plans the pick on the new map.

The hand is turned so that its closing axis lies in the vertical plane of the approach: the
palm's long side stands up, and across the bin the hand is only the palm's thickness wide, so
the fingertips can press on an item a few centimeters from the wall.

Plain geometry in the bin's frame (x toward the opening, y across, z up); the reach IK
(:func:`shelfpick.planning.reach_plan.plan_reach`) decides whether the postures exist.
"""

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.models.humanoid import FINGER_LENGTH_M, FINGER_PAD_THICKNESS_M, PALM_SIZE_M
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.grasp import GraspConfig, GraspDecision, bin_lip_height_W
from shelfpick.planning.grasp_layout import TargetBox
from shelfpick.planning.pick_plan import check_plan_path
from shelfpick.planning.reach import (
    REACH_INFEASIBLE,
    PlanningModel,
    ReachConfig,
    ReachPlan,
    ReachPlanError,
    solve_tool_pose,
)
from shelfpick.planning.reach_plan import plan_reach

NOT_BY_A_WALL = "the item is not by a side wall"


@dataclasses.dataclass
class NudgeConfig:
    """When the target is dragged away from a wall, and how.

    Attributes:
        max_moves: Nudges per pick (0: never).
        wall_gap_m: An item nearer a side wall than this is nudged, until this far from it
            (a finger beside it needs its thickness and margins on both sides).
        min_shift_m: A nudge moves the item at least this far (less is within the map's error).
        min_gap_after_m: ...and at least until its gap to the wall is this wide (a finger's
            room); a shorter way clear of other items is not taken.
        max_shift_m: ...and at most this far.
        pitches_deg: How far the hand is pitched down from horizontal while it presses, tried in
            order (steeper keeps the palm higher above the item; flatter needs less room under
            the ceiling).
        press_depth_m: How far below the item's top the fingertips are commanded.
        hover_m: How high above the press the fingertips come in and lift off.
        top_margin_m: The fingertips press at least this far inside the edges of the item's top.
        wall_clearance_m: Room kept between the hand and a wall.
        obstacle_clearance_m: Other items' voxels this near where the item goes count as in its
            way.
        max_obstacle_voxels: A nudge whose way (the item's, or the hand's in) holds more of
            another item's voxels is not tried (the item's: unless ``push_neighbours``).
        push_neighbours: When every way away from the wall holds other items, drag anyway and
            push them along (the bin's walls keep them in it).
        drag_waypoints: The drag's postures (it is as slow as this many short moves).
        max_item_mass_kg: A heavier item is not nudged: the fingertips press on it only as hard
            as the arm's stiffness over the press depth, and its friction on the floor holds
            it.
    """

    max_moves: int = 1
    wall_gap_m: float = 0.035
    min_shift_m: float = 0.015
    min_gap_after_m: float = 0.024
    max_shift_m: float = 0.08
    pitches_deg: list[float] = dataclasses.field(default_factory=lambda: [50.0, 30.0, 20.0])
    press_depth_m: float = 0.006
    hover_m: float = 0.015
    top_margin_m: float = 0.01
    wall_clearance_m: float = 0.012
    obstacle_clearance_m: float = 0.01
    max_obstacle_voxels: int = 3
    push_neighbours: bool = True
    drag_waypoints: int = 5
    max_item_mass_kg: float = 0.5

    def validate(self, prefix: str = "NudgeConfig") -> None:
        """Raises ValueError naming the first bad field and its value."""
        for name in ("max_moves", "max_obstacle_voxels", "drag_waypoints"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ValueError(f"{prefix}.{name} must be an integer >= 0, got {value!r}")
        if self.drag_waypoints < 1:
            raise ValueError(f"{prefix}.drag_waypoints must be >= 1, got {self.drag_waypoints!r}")
        for name in ("wall_gap_m", "min_shift_m", "min_gap_after_m", "max_shift_m",
                     "press_depth_m", "hover_m", "top_margin_m", "wall_clearance_m",
                     "obstacle_clearance_m", "max_item_mass_kg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{prefix}.{name} must be >= 0, got {value!r}")
        if not self.pitches_deg or not all(
            math.isfinite(pitch) and 10.0 <= pitch <= 80.0 for pitch in self.pitches_deg
        ):
            raise ValueError(
                f"{prefix}.pitches_deg must be a non-empty list of angles in [10, 80], got "
                f"{self.pitches_deg!r}"
            )
        if self.max_shift_m < self.min_shift_m:
            raise ValueError(
                f"{prefix}.max_shift_m must be >= min_shift_m ({self.min_shift_m!r}), got "
                f"{self.max_shift_m!r}"
            )


@dataclasses.dataclass(frozen=True)
class NudgePlan:
    """A nudge: the press (as a grasp with the fingers closed) and the drag.

    Attributes:
        press: The hand's way in and its pose pressing on the item (``X_WToolGrasp``); its
            ``p_WToolAbove`` is where the fingertips hover before they come down.
        shift_W: (3,) how far the item is to move (horizontal, toward the bin's middle).
        wall_gap_m: The item's gap to the nearer side wall now (from its fitted model).
        wall_side: ``"+y"`` or ``"-y"``: which side wall of the bin it lies by.
        pushed_voxels: Other items' voxels where it goes (they are pushed along).
    """

    press: GraspDecision
    shift_W: np.ndarray
    wall_gap_m: float
    wall_side: str
    pushed_voxels: int = 0

    def record(self) -> dict:
        """A JSON-ready summary."""
        return {
            "wall_side": self.wall_side,
            "wall_gap_m": round(float(self.wall_gap_m), 4),
            "shift_W_m": np.round(self.shift_W, 4).tolist(),
            "pushed_voxels": int(self.pushed_voxels),
            "p_WToolPress": np.round(self.press.X_WToolGrasp.translation(), 4).tolist(),
        }


def press_rotation_Bin(pitch_rad: float) -> np.ndarray:
    """R_BinTool of the pressing hand: +z along the approach (-x, into the bin) pitched down by
    ``pitch_rad``, +y (the closing axis) up in the same vertical plane, so the palm's long side
    stands up and the hand is narrow across the bin."""
    s, c = math.sin(pitch_rad), math.cos(pitch_rad)
    z = np.array([-c, 0.0, -s])
    y = np.array([-s, 0.0, c])
    return np.column_stack([np.cross(y, z), y, z])


def fingertip_low_point_Tool() -> np.ndarray:
    """The closed fingers' lowest front edge in the tool frame, pitched as the press is: the tips
    (``FINGER_LENGTH_M / 2`` along +z) at the side of -y (the closing axis points up)."""
    return np.array([0.0, -FINGER_PAD_THICKNESS_M, FINGER_LENGTH_M / 2])


def plan_nudge(
    box: TargetBox,
    X_WShelf: RigidTransform,
    bin_name: str,
    obstacle_points_W: np.ndarray | None,
    config: NudgeConfig | None = None,
    grasp_config: GraspConfig | None = None,
    pregrasp_standoff_m: float = 0.08,
    item_mass_kg: float | None = None,
) -> list[NudgePlan] | str:
    """Plans the nudge of the fitted target ``box`` away from the side wall it lies by: one
    press per pitch of ``config.pitches_deg``, for the reach IK to try in order.

    Args:
        box: The target's fitted model.
        X_WShelf: The estimated shelf pose.
        bin_name: The target's bin.
        obstacle_points_W: (K, 3) other items' occupied voxels (the map's), or None.
        config: The nudge's numbers.
        grasp_config: The lip clearance of the way in.
        pregrasp_standoff_m: How far in front of the bin's opening the hand starts.
        item_mass_kg: The item's mass (the item database's), or None when unknown.

    Returns:
        The plans, or why there is none (:data:`NOT_BY_A_WALL` when the item has room).
    """
    config = config or NudgeConfig()
    config.validate()
    grasp_config = grasp_config or GraspConfig()
    bin_box = bin_inner_box_W(bin_name, X_WShelf)
    X_WBin = bin_box.X_ShelfBin
    half = np.asarray(bin_box.half_size_m, dtype=float)
    X_BinItem = X_WBin.inverse() @ box.X_WItem
    corners = X_WBin.inverse().multiply(box.corners_W().T).T
    lower, upper = corners.min(axis=0), corners.max(axis=0)
    gaps = {"-y": float(lower[1] + half[1]), "+y": float(half[1] - upper[1])}
    side = min(gaps, key=gaps.get)
    other = "+y" if side == "-y" else "-y"
    if gaps[side] >= config.wall_gap_m:
        return NOT_BY_A_WALL
    if item_mass_kg is not None and item_mass_kg > config.max_item_mass_kg:
        return (f"the item ({item_mass_kg:.2f} kg) is too heavy to drag by friction on its top "
                f"(at most {config.max_item_mass_kg:.2f} kg)")
    direction = 1.0 if side == "-y" else -1.0
    shift = max(config.wall_gap_m - gaps[side], config.min_shift_m)
    if gaps[other] - shift < config.wall_gap_m:
        shift = 0.5 * (gaps[other] - gaps[side])  # as far as it goes: to the bin's middle
    shift = min(shift, config.max_shift_m)
    least = max(config.min_shift_m, config.min_gap_after_m - gaps[side])
    if shift < least:
        return (f"no room to move it away from the {side} wall: {gaps[side] * 1000:.0f} mm on "
                f"that side, {gaps[other] * 1000:.0f} mm on the other")
    obstacles_Bin = (np.zeros((0, 3)) if obstacle_points_W is None else
                     X_WBin.inverse().multiply(np.asarray(obstacle_points_W).reshape(-1, 3).T).T)
    shift_Bin, in_way = _clear_shift_Bin(obstacles_Bin, lower, upper, half, direction, shift,
                                         least, config)
    if shift_Bin is None:
        if not config.push_neighbours:
            return f"{in_way} voxels of another item where the nudge would move it"
        # The item beside it slides along: the walls keep both in the bin.
        shift_Bin = np.array([0.0, direction * shift, 0.0])
        in_way = _voxels_where_it_goes(obstacles_Bin, lower, upper, shift_Bin, config)
    shift = float(abs(shift_Bin[1]))
    contact = _contact_point_Bin(X_BinItem, box.size_m, upper[2], half, direction, shift,
                                 config)
    if isinstance(contact, str):
        return contact
    lip_z_Bin = float(bin_lip_height_W(bin_name, X_WShelf) - X_WBin.translation()[2])
    plans, refusals = [], []
    for pitch_deg in config.pitches_deg:
        press = _press(X_WBin, half, contact, math.radians(pitch_deg), lip_z_Bin, lower[2],
                       upper[2] - lower[2], obstacles_Bin, config, grasp_config,
                       pregrasp_standoff_m)
        if isinstance(press, str):
            refusals.append(press)
            continue
        plans.append(NudgePlan(press=press, shift_W=X_WBin.rotation() @ shift_Bin,
                               wall_gap_m=gaps[side], wall_side=side, pushed_voxels=in_way))
    return plans or "; ".join(dict.fromkeys(refusals))


def _press(
    X_WBin: RigidTransform, half: np.ndarray, contact: np.ndarray, pitch: float,
    lip_z_Bin: float, bottom_z: float, height_m: float, obstacles_Bin: np.ndarray,
    config: NudgeConfig, grasp_config: GraspConfig, pregrasp_standoff_m: float,
) -> GraspDecision | str:
    """The press at ``contact`` (bin frame) with the hand pitched ``pitch``, its way in over
    the lip at the fingertips' hover height, or why the way in is blocked."""
    R_BinTool = press_rotation_Bin(pitch)
    low_Bin = R_BinTool @ fingertip_low_point_Tool()
    p_press = contact - low_Bin - np.array([0.0, 0.0, config.press_depth_m])
    travel_z = max(p_press[2] + config.press_depth_m + config.hover_m,
                   lip_z_Bin + grasp_config.lip_clearance_m - low_Bin[2])
    p_above = np.array([p_press[0], p_press[1], travel_z])
    p_pregrasp = np.array([half[0] + FINGER_LENGTH_M / 2 + pregrasp_standoff_m, p_press[1],
                           travel_z])
    blocked = _voxels_on_way_in(obstacles_Bin, p_above + low_Bin, half[0], config)
    if blocked > config.max_obstacle_voxels:
        return f"{blocked} voxels of another item in the hand's way in to the item's top"
    R_WTool = RotationMatrix(X_WBin.rotation().matrix() @ R_BinTool)
    return GraspDecision(
        arm="", X_WToolGrasp=RigidTransform(R_WTool, X_WBin @ p_press),
        p_WToolAbove=X_WBin @ p_above, p_WToolPregrasp=X_WBin @ p_pregrasp,
        finger_open_m=0.0, finger_closed_m=0.0, item_width_m=0.0, item_height_m=height_m,
        lift_m=float(travel_z - p_press[2]), pitch_rad=pitch,
        tool_above_item_bottom_m=float(p_press[2] - bottom_z),
    )


def _contact_point_Bin(
    X_BinItem: RigidTransform, size_m, top_z: float, half: np.ndarray, direction: float,
    shift_m: float, config: NudgeConfig,
) -> np.ndarray | str:
    """Where the fingertips press (bin frame): on the item's top face, nearest its center
    across, with the hand (the palm's thickness wide) clear of both side walls before and after
    the drag."""
    if not _is_flat(X_BinItem):
        return "the item's top is not a face (it leans): the fingertips would slide off"
    hand_half_m = PALM_SIZE_M[0] / 2 + config.wall_clearance_m
    low = -half[1] + hand_half_m + max(0.0, -direction * shift_m)
    high = half[1] - hand_half_m - max(0.0, direction * shift_m)
    if low > high:
        return "the bin is too narrow for the hand beside the drag"
    center = X_BinItem.translation()
    contact = np.array([center[0], float(np.clip(center[1], low, high)), top_z])
    p_Item = X_BinItem.inverse() @ contact
    axes = np.abs(X_BinItem.rotation().matrix()[2, :]) <= 0.95  # the item's horizontal axes
    room = np.asarray(size_m, dtype=float) / 2 - config.top_margin_m
    if np.any(np.abs(p_Item[axes]) > room[axes]):
        return "the fingertips cannot press on the item's top with the hand clear of the wall"
    return contact


def _is_flat(X_BinItem: RigidTransform) -> bool:
    """Whether one of the box's axes stands (nearly) vertical: its top is a face."""
    return bool(np.max(np.abs(X_BinItem.rotation().matrix()[2, :])) > 0.95)


def _clear_shift_Bin(
    obstacles_Bin: np.ndarray, lower: np.ndarray, upper: np.ndarray, half: np.ndarray,
    direction: float, shift_m: float, least_m: float, config: NudgeConfig,
) -> tuple[np.ndarray | None, int]:
    """The largest shift away from the wall, from ``shift_m`` down to ``least_m`` in 5 mm steps,
    straight across or (when there is floor in front) also toward the opening by as much, whose
    way holds no more than ``max_obstacle_voxels`` of other items' voxels: (shift, voxels in
    its way), or (None, the fewest voxels in the way of any)."""
    front_room = half[0] - config.wall_clearance_m - upper[0]
    forwards = [0.0] + ([min(shift_m, front_room)] if front_room >= config.min_shift_m else [])
    fewest = None
    for forward in forwards:
        for across in np.arange(shift_m, least_m - 1e-9, -0.005):
            shift_Bin = np.array([forward, direction * across, 0.0])
            count = _voxels_where_it_goes(obstacles_Bin, lower, upper, shift_Bin, config)
            if count <= config.max_obstacle_voxels:
                return shift_Bin, count
            fewest = count if fewest is None else min(fewest, count)
    return None, int(fewest or 0)


def _voxels_where_it_goes(obstacles_Bin: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                          shift_Bin: np.ndarray, config: NudgeConfig) -> int:
    """Other items' voxels inside the item's box swept by ``shift_Bin`` (with the clearance)."""
    clearance = config.obstacle_clearance_m
    lo = np.minimum(lower, lower + shift_Bin) - clearance
    hi = np.maximum(upper, upper + shift_Bin) + clearance
    lo[2], hi[2] = lower[2] + 0.005, upper[2] + clearance
    return _count_inside(obstacles_Bin, lo, hi)


def _voxels_on_way_in(obstacles_Bin: np.ndarray, p_low_above: np.ndarray, front_x: float,
                      config: NudgeConfig) -> int:
    """Other items' voxels in the corridor the fingertips pass through from the opening to above
    the press (the fingers and the palm above them, the palm's thickness wide)."""
    half_width = PALM_SIZE_M[0] / 2 + config.obstacle_clearance_m
    lo = np.array([p_low_above[0], p_low_above[1] - half_width,
                   p_low_above[2] - config.obstacle_clearance_m])
    hi = np.array([front_x, p_low_above[1] + half_width, p_low_above[2] + PALM_SIZE_M[1]])
    return _count_inside(obstacles_Bin, lo, hi)


def _count_inside(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> int:
    """How many of the (K, 3) ``points`` lie in the axis-aligned box ``lo``..``hi``."""
    if not len(points):
        return 0
    return int(np.all((points >= lo) & (points <= hi), axis=1).sum())


@dataclasses.dataclass(frozen=True)
class NudgeReach:
    """The postures of a nudge.

    Attributes:
        plan: The nudge it realizes.
        take: The way in to the press (``q_pregrasp``, ``q_approach`` ending above the press,
            ``q_grasp`` pressing) and back out (``q_retract``).
        q_drag: The drag's postures, the last with the fingertips where the item is to go (the
            base stands still through them).
        q_lift_off: The fingertips lifted off there, at the height they came in at.
    """

    plan: NudgePlan
    take: ReachPlan
    q_drag: list[np.ndarray]
    q_lift_off: np.ndarray


def plan_nudge_reach(
    model: PlanningModel, q_plan: np.ndarray, plans: list[NudgePlan], arms: list[str],
    base_indices, config: NudgeConfig | None = None, reach_config: ReachConfig | None = None,
) -> NudgeReach:
    """The postures of the first of ``plans`` (and ``arms``, in order) the reach IK finds.

    The press is reached as a grasp is (its way in through the opening, the path checked
    against the shelf); the drag and the lift-off move the arm (and the torso where the arm
    alone cannot), never the base, each posture from the one before, so the hand moves the
    short way it is meant to, not into another arm shape.

    Raises:
        ReachPlanError: ``reach_infeasible`` naming what failed for each pitch and arm.
    """
    config = config or NudgeConfig()
    failures = []
    for plan in plans:
        for arm in arms:
            press = dataclasses.replace(plan.press, arm=arm)
            try:
                take = plan_reach(model, q_plan, press, press.p_WToolPregrasp, reach_config)
                check_plan_path(model, take, q_plan, base_indices)
                q_drag, q_lift_off = _drag_postures(model, take, plan, config, reach_config)
            except ReachPlanError as error:
                pitch_deg = math.degrees(press.pitch_rad)
                failures.append(f"{arm} arm pitched {pitch_deg:.0f} deg: {error.detail}")
                continue
            return NudgeReach(plan=plan, take=take, q_drag=q_drag, q_lift_off=q_lift_off)
    raise ReachPlanError(REACH_INFEASIBLE, "; ".join(failures) or "no nudge to plan")


def _drag_postures(
    model: PlanningModel, take: ReachPlan, plan: NudgePlan, config: NudgeConfig,
    reach_config: ReachConfig | None,
) -> tuple[list[np.ndarray], np.ndarray]:
    X_WPress = take.grasp.X_WToolGrasp
    q_previous = take.q_grasp
    q_drag = []
    for k in range(1, config.drag_waypoints + 1):
        p_W = X_WPress.translation() + plan.shift_W * (k / config.drag_waypoints)
        q_previous = _next_posture(model, q_previous, take.arm,
                                   RigidTransform(X_WPress.rotation(), p_W), reach_config,
                                   f"drag posture {k}/{config.drag_waypoints}")
        q_drag.append(q_previous)
    p_lift_W = X_WPress.translation() + plan.shift_W
    p_lift_W[2] = take.grasp.p_WToolAbove[2]
    q_lift_off = _next_posture(model, q_previous, take.arm,
                               RigidTransform(X_WPress.rotation(), p_lift_W), reach_config,
                               "lift-off posture")
    return q_drag, q_lift_off


def _next_posture(model: PlanningModel, q_previous: np.ndarray, arm: str,
                  X_WTool: RigidTransform, reach_config: ReachConfig | None, what: str):
    """The posture a short move of the hand away: the arm alone from ``q_previous``, else with
    the squat and the waist too (an arm stretched across to the wall may need the torso's
    lean); never a step of the base with the hand on the item."""
    try:
        return solve_tool_pose(model, q_previous, arm, X_WTool, reach_config,
                               q_seeds=[q_previous], move_base=False, move_torso=False,
                               allow_flip=False, what=what)
    except ReachPlanError:
        return solve_tool_pose(model, q_previous, arm, X_WTool, reach_config,
                               q_seeds=[q_previous], move_base=False, move_torso=True,
                               allow_flip=False, what=what)


__all__ = [
    "NOT_BY_A_WALL",
    "NudgeConfig",
    "NudgePlan",
    "NudgeReach",
    "plan_nudge_reach",
    "fingertip_low_point_Tool",
    "plan_nudge",
    "press_rotation_Bin",
]
