"""Grasp candidates on the target's fitted model: pinches from the front and from above, scored.

The target is a box in the bin frame (:class:`TargetBox`: the fitted model's pose and size, see
:mod:`shelfpick.perception.model_fit`). Candidates close the fingers across one of the box's
horizontal axes, or across the bin's own axes:

* **front pinch**: the hand enters horizontally through the bin's opening, pitched down as the
  lip needs (:func:`shelfpick.planning.grasp.tool_height_and_pitch`), yawed so that the closing
  axis lies along the box axis (at most ``max_front_yaw_deg`` off the bin's width axis);
* **top pinch** (:mod:`shelfpick.planning.top_pinch`): the hand enters above the item, fingers
  pointing down, upright or tilted about the closing axis, descends onto it, and closes across
  the bin's depth or width or the box's axes (an item flush against a side wall has no room for
  a finger beside it, but it has room in front and behind).

Each candidate places its fingers with the margins the walls leave (the finger beside a wall gets
a smaller margin, the tool shifts toward the bin's middle), is refused with a reason when the
item does not fit the opening or a finger cannot pass between the item and a wall, and loses
score for every voxel of another item inside its fingers' swept boxes. The reach IK
(:mod:`shelfpick.planning.reach`) then decides which of the best candidates is feasible.

Frames: ``*_Bin`` is the bin's inner box frame (x toward the opening, y across, z up).
"""

import dataclasses

import numpy as np
from pydrake.math import RigidTransform

from shelfpick.models.humanoid import (
    FINGER_LENGTH_M,
    FINGER_PAD_THICKNESS_M,
    PALM_SIZE_M,
)
from shelfpick.models.shelf import bin_inner_box_W, bin_opening_y_range_Bin
from shelfpick.planning.finger_room import HandPoint, pad_contact_m, place_fingers
from shelfpick.planning.grasp import (
    PALM_NEAR_M,
    WRIST_TO_TOOL_M,
    GraspConfig,
    GraspDecision,
    ItemExtent,
    bin_lip_height_W,
    ceiling_room_m,
    choose_arm,
    front_max_lift_m,
    lift_height_m,
    tool_depth_x_Bin,
    tool_height_and_pitch,
    tool_rotation_W,
)
from shelfpick.planning.grasp_layout import (
    WRIST_RADIUS_M,
    BinFrame,
    GraspCandidatesConfig,
    TargetBox,
    between_pads_voxels,
    clear_way_in,
    entry_points,
    extent_along,
    finger_margins,
    held_box_Tool,
)
from shelfpick.planning.top_pinch import top_candidate

FRONT = "front"
TOP = "top"


@dataclasses.dataclass
class GraspCandidate:
    """One way to grasp the target.

    Attributes:
        name: Human-readable (``"front pinch across the item's y, yaw 12 deg, right arm"``).
        kind: ``"front"`` or ``"top"``.
        arm: ``"left"`` or ``"right"``.
        score: Higher is better; refused candidates keep the score they would have had.
        decision: The grasp (None when refused before one could be laid out).
        refused: Why the candidate is refused before IK ("" when it is not).
        blocked_voxels: Other items' voxels in the open hand's way at the grasp (its fingers and
            palm there and on the way down to it; the way in is ``decision.way_voxels``).
        outcome: What happened when it was tried (filled by the planner and the controller).
        from_model: Laid out on the fitted model (False: the segment's fallback grasp).
    """

    name: str
    kind: str
    arm: str
    score: float
    decision: GraspDecision | None
    refused: str = ""
    blocked_voxels: int = 0
    outcome: str = ""
    from_model: bool = True

    def record(self) -> dict:
        """A JSON-able summary for ``result.json``."""
        record = {
            "name": self.name,
            "kind": self.kind,
            "arm": self.arm,
            "score": round(float(self.score), 4),
            "refused": self.refused,
            "blocked_voxels": int(self.blocked_voxels),
            "outcome": self.outcome,
        }
        if self.decision is not None:
            record["p_WToolGrasp"] = np.round(self.decision.X_WToolGrasp.translation(), 4).tolist()
            record["finger_open_m"] = round(float(self.decision.finger_open_m), 4)
            record["item_width_m"] = round(float(self.decision.item_width_m), 4)
            record["lift_m"] = round(float(self.decision.lift_m), 4)
            record["way_voxels"] = int(self.decision.way_voxels)
        return record


def _front_hand_points(pitch_rad: float) -> list[HandPoint]:
    """The palm's corners and the wrist behind a front pinch's tool, pitched ``pitch_rad``."""
    horizontal = float(np.cos(pitch_rad))
    palm_back_m = PALM_NEAR_M + PALM_SIZE_M[2] / 2
    return [
        HandPoint(lateral, (palm_back_m + depth) * horizontal)
        for lateral in (PALM_SIZE_M[1] / 2, -PALM_SIZE_M[1] / 2)
        for depth in (PALM_SIZE_M[2] / 2, -PALM_SIZE_M[2] / 2)
    ] + [HandPoint(0.0, WRIST_TO_TOOL_M * horizontal, WRIST_RADIUS_M)]


def horizontal_axes_Bin(box: TargetBox, X_WBin: RigidTransform) -> list[np.ndarray]:
    """The box's axes that lie (nearly) horizontal in the bin, as unit (x, y, 0) vectors with
    y >= 0, plus the bin's own y and x axes."""
    R_BinItem = (X_WBin.rotation().inverse() @ box.X_WItem.rotation()).matrix()
    axes = [np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])]
    for k in range(3):
        axis = R_BinItem[:, k].copy()
        axis[2] = 0.0
        length = np.linalg.norm(axis)
        if length < 0.7:  # tilted more than ~45 deg: not a horizontal axis
            continue
        axis /= length
        if axis[1] < 0 or (abs(axis[1]) < 1e-9 and axis[0] < 0):
            axis = -axis
        if all(abs(float(axis @ other)) < 0.999 for other in axes):
            axes.append(axis)
    return axes


def _front_candidate(
    box: TargetBox, frame: BinFrame, closing_Bin: np.ndarray,
    obstacles_Bin: np.ndarray, grasp_config: GraspConfig, config: GraspCandidatesConfig,
    pregrasp_standoff_m: float, low_pitch: bool = False,
) -> tuple[GraspDecision | None, str, int, float]:
    """A front pinch closing along ``closing_Bin``: (decision, refusal, blocked voxels, yaw).

    ``low_pitch``: pitch the hand only as much as the forearm needs where it passes over the lip
    (far behind the wrist for a deep grasp), not as the wrist over the lip needs: a flatter hand
    under a low ceiling, which may then no longer pass over the item's top.
    """
    up = np.array([0.0, 0.0, 1.0])
    approach_Bin = np.cross(up, closing_Bin)
    yaw_deg = float(np.degrees(np.arccos(np.clip(closing_Bin[1], -1.0, 1.0))))
    corners = frame.X_WBin.inverse().multiply(box.corners_W().T).T
    center = frame.X_WBin.inverse() @ box.X_WItem.translation()
    width = extent_along(corners, closing_Bin)
    half = frame.half_m
    # Depth along the approach: x measured from the item's center toward the opening (-approach),
    # so a yawed pinch covers the item's faces, not its nearest corner.
    toward_opening = -approach_Bin
    item = ItemExtent(
        centroid_Bin=np.array([0.0, 0.0, center[2]]), width_m=width,
        bottom_z_Bin=float(corners[:, 2].min()), height_m=float(np.ptp(corners[:, 2])),
        front_x_Bin=float(((corners - center) @ toward_opening).max()),
    )
    tool_z, pitch = tool_height_and_pitch(center[2], -half[2], frame.lip_z_Bin, grasp_config)
    depth = tool_depth_x_Bin(item, tool_z, pitch, grasp_config)
    if low_pitch:
        tool_x_Bin = center[0] + depth * toward_opening[0]
        lever = max(WRIST_TO_TOOL_M, half[0] - tool_x_Bin)
        tool_z, pitch = tool_height_and_pitch(
            center[2], -half[2], frame.lip_z_Bin, grasp_config, lever_m=lever
        )
        depth = tool_depth_x_Bin(item, tool_z, pitch, grasp_config)
    p_line = center + depth * toward_opening
    p_line[2] = tool_z
    walls = frame.walls_2d(config.wall_clearance_m)
    placement = place_fingers(p_line[:2], closing_Bin[:2], approach_Bin[:2], FINGER_LENGTH_M / 2,
                              width, walls, finger_margins(grasp_config, config),
                              _front_hand_points(pitch), frame.front_trim(config.wall_clearance_m))
    if isinstance(placement, str):
        return None, placement, 0, yaw_deg
    opening, shift = placement
    p_grasp = p_line + shift * closing_Bin
    lift = lift_height_m(item, tool_z, pitch, frame.lip_z_Bin, half[2], grasp_config)
    hand_half_y = (max(PALM_SIZE_M[1] / 2, opening + FINGER_PAD_THICKNESS_M) * abs(closing_Bin[1])
                   + FINGER_LENGTH_M / 2 * abs(approach_Bin[1]))

    def entry_for(p_above):
        # In straight through the opening (where it is wide enough for the open hand); only the
        # last finger length goes along the yawed axis.
        p_stage = p_above - FINGER_LENGTH_M * approach_Bin
        return entry_points(frame, p_stage, hand_half_y, FINGER_LENGTH_M / 2, config,
                            pregrasp_standoff_m)

    R_WBin = frame.X_WBin.rotation()
    R_WTool = tool_rotation_W(R_WBin @ approach_Bin, R_WBin @ closing_Bin, R_WBin @ up, pitch)
    max_lift = min(ceiling_room_m(item, tool_z, pitch, half[2]),
                   front_max_lift_m(p_grasp, approach_Bin, pitch, half))
    R_BinTool = (R_WBin.inverse() @ R_WTool).matrix()
    lift, p_above, entry, blocked, way = clear_way_in(
        obstacles_Bin, p_grasp, lift, max(lift, max_lift), R_BinTool, opening, entry_for,
        config.max_blocked_voxels, held_box_Tool(box, frame.X_WBin, p_grasp, R_BinTool),
    )
    if isinstance(entry, str):
        return None, entry, 0, yaw_deg
    p_pregrasp, p_entry = entry
    decision = GraspDecision(
        arm="", X_WToolGrasp=RigidTransform(R_WTool, frame.X_WBin @ p_grasp),
        p_WToolAbove=frame.X_WBin @ p_above, p_WToolPregrasp=frame.X_WBin @ p_pregrasp,
        finger_open_m=opening, finger_closed_m=max(0.0, width / 2 - grasp_config.squeeze_m),
        item_width_m=width, item_height_m=item.height_m, lift_m=lift, pitch_rad=pitch,
        tool_above_item_bottom_m=float(tool_z - item.bottom_z_Bin),
        p_WToolEntry=None if p_entry is None else frame.X_WBin @ p_entry, way_voxels=way,
    )
    return decision, "", blocked, yaw_deg


def _misalignment_deg(axis_Bin: np.ndarray, item_axes_Bin: list[np.ndarray]) -> float:
    """Degrees between ``axis_Bin`` and the nearest horizontal item axis (0 when the box has
    none lying horizontal, or is yaw-symmetric)."""
    if not item_axes_Bin:
        return 0.0
    cosines = [abs(float(axis_Bin @ other)) for other in item_axes_Bin]
    return float(np.degrees(np.arccos(np.clip(max(cosines), -1.0, 1.0))))


def _axis_name(axis_Bin: np.ndarray) -> str:
    if abs(axis_Bin[1]) > 0.9999:
        return "the bin's width"
    if abs(axis_Bin[0]) > 0.9999:
        return "the bin's depth"
    return f"the item's axis at {np.degrees(np.arctan2(axis_Bin[0], axis_Bin[1])):+.0f} deg"


def _top_layouts(
    box: TargetBox, frame: BinFrame, axis: np.ndarray, obstacles_Bin: np.ndarray,
    grasp_config: GraspConfig, config: GraspCandidatesConfig, pregrasp_standoff_m: float,
    score: float,
) -> list[tuple]:
    """The top pinches across ``axis``, upright and at each tilt, as layouts."""
    layouts = []
    for tilt_deg in [0.0, *config.top_tilts_deg]:
        decision, refused, blocked = top_candidate(
            box, frame, axis, obstacles_Bin, grasp_config, config, pregrasp_standoff_m,
            tilt_rad=np.deg2rad(tilt_deg),
        )
        name = f"top pinch across {_axis_name(axis)}" + f", tilted {tilt_deg:.0f} deg" * bool(
            tilt_deg
        )
        layouts.append((name, TOP, score - config.tilted_top_penalty * tilt_deg, decision,
                        refused, blocked))
    return layouts


def grasp_candidates(
    box: TargetBox,
    X_WShelf: RigidTransform,
    bin_name: str,
    X_WBase: RigidTransform,
    obstacle_points_W: np.ndarray | None = None,
    grasp_config: GraspConfig | None = None,
    config: GraspCandidatesConfig | None = None,
    pregrasp_standoff_m: float = 0.08,
) -> list[GraspCandidate]:
    """Enumerates the grasps of ``box``, best first (refused ones last, with their reason).

    Args:
        box: The target (its fitted model).
        X_WShelf: The estimated shelf pose.
        bin_name: The target's bin.
        X_WBase: The robot's base pose (which arm is on the item's side).
        obstacle_points_W: (K, 3) centers of other items' occupied voxels (the map's).
        grasp_config: The grasp numbers shared with :func:`shelfpick.planning.grasp.decide_grasp`.
        config: The candidates' numbers.
        pregrasp_standoff_m: How far in front of the bin the pre-grasp tool is.
    """
    grasp_config = grasp_config or GraspConfig()
    config = config or GraspCandidatesConfig()
    config.validate()
    bin_box = bin_inner_box_W(bin_name, X_WShelf)
    X_WBin = bin_box.X_ShelfBin
    frame = BinFrame(
        X_WBin=X_WBin, half_m=bin_box.half_size_m,
        lip_z_Bin=bin_lip_height_W(bin_name, X_WShelf) - float(X_WBin.translation()[2]),
        opening_y_Bin=bin_opening_y_range_Bin(bin_name),
    )
    obstacles = np.zeros((0, 3)) if obstacle_points_W is None else np.asarray(obstacle_points_W)
    obstacles_Bin = X_WBin.inverse().multiply(obstacles.reshape(-1, 3).T).T
    near_arm = choose_arm(box.X_WItem.translation(), X_WBase)
    far_arm = "left" if near_arm == "right" else "right"
    layouts = []
    axes = horizontal_axes_Bin(box, X_WBin)
    item_axes = axes[2:] if len(axes) > 2 and not box.yaw_symmetric else []
    for axis in axes:
        yaw = float(np.degrees(np.arccos(np.clip(axis[1], -1.0, 1.0))))
        misalignment = _misalignment_deg(axis, item_axes)
        if yaw <= config.max_front_yaw_deg:
            score = (1.0 - config.yaw_penalty_per_deg * yaw
                     - config.misalignment_penalty_per_deg * misalignment)
            decision, refused, blocked, _ = _front_candidate(
                box, frame, axis, obstacles_Bin, grasp_config, config, pregrasp_standoff_m
            )
            layouts.append((f"front pinch across {_axis_name(axis)}", FRONT, score, decision,
                            refused, blocked))
            low = _front_candidate(
                box, frame, axis, obstacles_Bin, grasp_config, config, pregrasp_standoff_m,
                low_pitch=True,
            )
            if (decision is not None and low[0] is not None
                    and decision.pitch_rad - low[0].pitch_rad > np.deg2rad(3.0)):
                layouts.append((f"front pinch across {_axis_name(axis)}, low pitch", FRONT,
                                score - config.low_pitch_penalty, *low[:3]))
        score = config.top_pinch_score - config.misalignment_penalty_per_deg * misalignment
        layouts += _top_layouts(box, frame, axis, obstacles_Bin, grasp_config, config,
                                pregrasp_standoff_m, score)
    candidates = []
    for name, kind, score, decision, refused, blocked in layouts:
        score -= config.blocked_voxel_penalty * blocked
        if decision is not None:
            score -= config.width_penalty_per_m * decision.item_width_m
            excess = decision.way_voxels - config.max_blocked_voxels
            if excess > 0:
                score -= config.blocked_way_penalty + config.way_voxel_penalty * excess
        if not refused and blocked > config.max_blocked_voxels:
            refused = f"{blocked} voxels of another item in the open hand's way at the grasp"
        if not refused and decision is not None:
            refused = _too_little_contact(box, decision, config)
        if not refused and decision is not None:
            refused = other_item_between_pads(obstacles, box, decision, config)
        for arm, arm_penalty in ((near_arm, 0.0), (far_arm, config.other_arm_penalty)):
            arm_decision = None if decision is None else dataclasses.replace(decision, arm=arm)
            candidates.append(GraspCandidate(
                name=f"{name}, {arm} arm", kind=kind, arm=arm, score=score - arm_penalty,
                decision=arm_decision, refused=refused, blocked_voxels=blocked,
            ))
    candidates.sort(key=lambda c: (bool(c.refused), -c.score))
    return candidates


def _too_little_contact(box: TargetBox, decision: GraspDecision,
                        config: GraspCandidatesConfig) -> str:
    """Why the pads would hold too little of the item's side ("" when enough): a flat item
    under a top pinch's fingertips, the edge of an item the fingers barely reach."""
    corners_Tool = decision.X_WToolGrasp.inverse().multiply(box.corners_W().T).T
    width_m, area_m2 = pad_contact_m(corners_Tool)
    if width_m < config.min_pad_contact_m:
        return (
            f"the pads would touch the item on a strip {width_m * 1000:.0f} mm wide "
            f"({area_m2 * 1e4:.1f} cm^2; at least {config.min_pad_contact_m * 1000:.0f} mm)"
        )
    return ""


def other_item_between_pads(obstacles_W: np.ndarray, box: TargetBox, decision: GraspDecision,
                             config: GraspCandidatesConfig) -> str:
    """Why the pads of ``decision`` would close on another item besides ``box`` ("" when they
    would not): more than ``config.max_between_pads_voxels`` of ``obstacles_W`` between them
    (:func:`~shelfpick.planning.grasp_layout.between_pads_voxels`)."""
    count = between_pads_voxels(obstacles_W, decision.X_WToolGrasp, decision.finger_open_m, box,
                                config.between_pads_margin_m)
    if count > config.max_between_pads_voxels:
        return (f"{count} voxels of another item between the pads, off the target: the fingers "
                f"would close on it too")
    return ""


def box_from_points(points_W: np.ndarray, X_WBin: RigidTransform) -> TargetBox:
    """The bounding box of voxel centers in the bin's axes (the segment's box, when no fitted
    model is available)."""
    points_Bin = X_WBin.inverse().multiply(np.asarray(points_W, dtype=float).T).T
    lower, upper = points_Bin.min(axis=0), points_Bin.max(axis=0)
    X_BinBox = RigidTransform((lower + upper) / 2)
    return TargetBox(X_WItem=X_WBin @ X_BinBox, size_m=upper - lower, source="segment")


__all__ = [
    "FRONT",
    "GraspCandidate",
    "GraspCandidatesConfig",
    "TOP",
    "TargetBox",
    "box_from_points",
    "grasp_candidates",
    "horizontal_axes_Bin",
    "other_item_between_pads",
]
