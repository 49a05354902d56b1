"""Grasp candidates on the target's fitted model: pinches from the front and from above, scored.

The target is a box in the bin frame (:class:`TargetBox`: the fitted model's pose and size, see
:mod:`shelfpick.perception.model_fit`). Candidates close the fingers across one of the box's
horizontal axes, or across the bin's own axes:

* **front pinch**: the hand enters horizontally through the bin's opening, pitched down as the
  lip needs (:func:`shelfpick.planning.grasp.tool_height_and_pitch`), yawed so that the closing
  axis lies along the box axis (at most ``max_front_yaw_deg`` off the bin's width axis);
* **top pinch**: the hand enters above the item, fingers pointing down, descends onto it, and
  closes across the bin's depth or width (an item flush against a side wall has no room for a
  finger beside it, but it has room in front and behind).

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
    FINGER_PAD_WIDTH_M,
    PALM_SIZE_M,
)
from shelfpick.models.shelf import bin_inner_box_W, bin_opening_y_range_Bin
from shelfpick.planning.finger_room import (
    FingerMargins,
    HandPoint,
    max_inner_distance_m,
    pad_contact_m,
    place_fingers,
)
from shelfpick.planning.grasp import (
    FOREARM_RADIUS_M,
    PALM_NEAR_M,
    WRIST_TO_TOOL_M,
    GraspConfig,
    GraspDecision,
    ItemExtent,
    bin_lip_height_W,
    choose_arm,
    lift_height_m,
    tool_depth_x_Bin,
    tool_height_and_pitch,
    tool_rotation_W,
)

FRONT = "front"
TOP = "top"
WRIST_RADIUS_M = 0.035  # the wrist yaw link's sphere (models/humanoid.py)
FRONT_TRIM_CLEARANCE_M = 0.02  # the front trim is 1 cm deep; the hand passes it by another


@dataclasses.dataclass(frozen=True)
class TargetBox:
    """The target as an oriented box (the fitted model's, or its bounding box's).

    Attributes:
        X_WItem: The box's pose (its center and axes) in world.
        size_m: (3,) its extents along its own x, y, z.
        source: Where it came from (``"model_fit"``), for the record.
        yaw_symmetric: The item looks the same turned about the vertical (a sphere, a standing
            cylinder): its horizontal axes are arbitrary, so no closing axis is misaligned.
    """

    X_WItem: RigidTransform
    size_m: np.ndarray
    source: str = "model_fit"
    yaw_symmetric: bool = False

    def corners_W(self) -> np.ndarray:
        """(8, 3) the box's corners in world."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return self.X_WItem.multiply((signs * np.asarray(self.size_m) / 2).T).T


@dataclasses.dataclass
class GraspCandidatesConfig:
    """Tunable numbers of the candidates (meters, degrees).

    Attributes:
        max_front_yaw_deg: A front pinch's closing axis at most this far from the bin's width.
        min_finger_margin_m: The least room between an item's face and the finger beside it.
        wall_clearance_m: Room kept between a finger (or the hand) and a bin wall.
        top_pinch_score: A top pinch's base score (a front pinch's is 1): it holds the item at
            its top, and needs room above it.
        yaw_penalty_per_deg: Score lost per degree of a front pinch's yaw.
        misalignment_penalty_per_deg: Score lost per degree between the closing axis and the
            nearest of the item's horizontal axes (across a turned box the pads touch corners).
        width_penalty_per_m: Score lost per meter of the item's width across the fingers (a
            narrower grip leaves more room and holds nearer the item's middle).
        other_arm_penalty: Score lost by the arm on the item's far side.
        low_pitch_penalty: Score lost by a front pinch pitched only as the forearm needs (see
            ``_front_candidate``): tried after the usual pitch.
        blocked_voxel_penalty: Score lost per voxel of another item inside the fingers.
        max_blocked_voxels: More voxels than this inside the fingers refuse the candidate.
        top_fingertip_floor_clearance_m: A top pinch's fingertips stay this far above the floor.
        ceiling_clearance_m: Room kept between the forearm and the bin's ceiling.
        min_pad_contact_m: Where a pad meets the item's side must be at least this wide in
            every direction (a strip, as under a top pinch's fingertips on a flat item or on an
            edge the fingers barely reach, lets the item turn out of the grip).
    """

    max_front_yaw_deg: float = 50.0
    min_finger_margin_m: float = 0.004
    wall_clearance_m: float = 0.004
    top_pinch_score: float = 0.6
    yaw_penalty_per_deg: float = 0.003
    misalignment_penalty_per_deg: float = 0.01
    width_penalty_per_m: float = 1.0
    other_arm_penalty: float = 0.15
    low_pitch_penalty: float = 0.05
    blocked_voxel_penalty: float = 0.05
    max_blocked_voxels: int = 3
    top_fingertip_floor_clearance_m: float = 0.008
    ceiling_clearance_m: float = 0.0
    min_pad_contact_m: float = 0.01

    def validate(self, prefix: str = "GraspCandidatesConfig") -> None:
        """Raises ValueError naming the first bad field and its value."""
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{prefix}.{field.name} must be >= 0, got {value!r}")
        if self.max_front_yaw_deg > 60.0:
            raise ValueError(
                f"{prefix}.max_front_yaw_deg must be <= 60, got {self.max_front_yaw_deg!r}"
            )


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
        blocked_voxels: Other items' voxels inside the fingers' swept boxes.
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
        return record


@dataclasses.dataclass(frozen=True)
class _BinFrame:
    X_WBin: RigidTransform
    half_m: np.ndarray
    lip_z_Bin: float
    opening_y_Bin: tuple[float, float]

    def entry_y(self, wanted_y: float, hand_half_y: float, clearance_m: float) -> float | str:
        """The tool's y as the open hand passes the opening (nearest ``wanted_y``), or why the
        hand does not fit through it."""
        low = self.opening_y_Bin[0] + hand_half_y + clearance_m
        high = self.opening_y_Bin[1] - hand_half_y - clearance_m
        if low > high:
            width = self.opening_y_Bin[1] - self.opening_y_Bin[0]
            return (
                f"the open hand ({2 * hand_half_y:.3f} m across) does not fit through the bin's "
                f"{width:.3f} m opening"
            )
        return float(np.clip(wanted_y, low, high))

    def walls_2d(self, clearance_m: float) -> list[tuple[np.ndarray, float]]:
        """The bin's side and back walls as half-planes ``n . p_xy <= b`` (no wall in front)."""
        hx, hy = self.half_m[0], self.half_m[1]
        return [
            (np.array([0.0, 1.0]), hy - clearance_m),
            (np.array([0.0, -1.0]), hy - clearance_m),
            (np.array([-1.0, 0.0]), hx - clearance_m),
        ]


def _margins(grasp_config: GraspConfig, config: "GraspCandidatesConfig") -> FingerMargins:
    return FingerMargins(grasp_config.finger_gap_margin_m, config.min_finger_margin_m,
                         config.wall_clearance_m)


def _front_hand_points(pitch_rad: float) -> list[HandPoint]:
    """The palm's corners and the wrist behind a front pinch's tool, pitched ``pitch_rad``."""
    horizontal = float(np.cos(pitch_rad))
    palm_back_m = PALM_NEAR_M + PALM_SIZE_M[2] / 2
    return [
        HandPoint(lateral, (palm_back_m + depth) * horizontal)
        for lateral in (PALM_SIZE_M[1] / 2, -PALM_SIZE_M[1] / 2)
        for depth in (PALM_SIZE_M[2] / 2, -PALM_SIZE_M[2] / 2)
    ] + [HandPoint(0.0, WRIST_TO_TOOL_M * horizontal, WRIST_RADIUS_M)]


# A top pinch's palm, straight above the fingers: its corners across the closing axis.
_TOP_HAND_POINTS = [
    HandPoint(lateral, across)
    for lateral in (PALM_SIZE_M[1] / 2, -PALM_SIZE_M[1] / 2)
    for across in (PALM_SIZE_M[0] / 2, -PALM_SIZE_M[0] / 2)
]


def _extent_along(corners: np.ndarray, direction: np.ndarray) -> float:
    values = corners @ direction
    return float(values.max() - values.min())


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


def _blocked_voxels(
    obstacles_Bin: np.ndarray, p_Tool_Bin: np.ndarray, R_BinTool: np.ndarray,
    opening_m: float, sweep_up_m: float, step_m: float = 0.005,
) -> int:
    """Other items' voxels inside either finger's box at the grasp, or in its way down from
    ``sweep_up_m`` above it (the fingers descend from above the grasp onto it)."""
    if len(obstacles_Bin) == 0:
        return 0
    up_Tool = R_BinTool.T @ np.array([0.0, 0.0, 1.0])
    blocked = np.zeros(len(obstacles_Bin), dtype=bool)
    for rise in np.arange(0.0, sweep_up_m + step_m / 2, step_m):
        local = (obstacles_Bin - p_Tool_Bin) @ R_BinTool - rise * up_Tool  # the pads raised
        along_y = np.abs(local[:, 1])
        blocked |= (
            (along_y >= opening_m) & (along_y <= opening_m + FINGER_PAD_THICKNESS_M)
            & (np.abs(local[:, 0]) <= FINGER_PAD_WIDTH_M / 2)
            & (np.abs(local[:, 2]) <= FINGER_LENGTH_M / 2)
        )
    return int(np.count_nonzero(blocked))


def _front_candidate(
    box: TargetBox, frame: _BinFrame, closing_Bin: np.ndarray,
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
    width = _extent_along(corners, closing_Bin)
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
                              width, walls, _margins(grasp_config, config),
                              _front_hand_points(pitch))
    if isinstance(placement, str):
        return None, placement, 0, yaw_deg
    opening, shift = placement
    p_grasp = p_line + shift * closing_Bin
    lift = lift_height_m(item, tool_z, pitch, frame.lip_z_Bin, half[2], grasp_config)
    p_above = p_grasp + lift * up
    # In straight through the opening (where it is wide enough for the open hand); only the last
    # finger length goes along the yawed axis.
    p_stage = p_above - FINGER_LENGTH_M * approach_Bin
    hand_half_y = (max(PALM_SIZE_M[1] / 2, opening + FINGER_PAD_THICKNESS_M) * abs(closing_Bin[1])
                   + FINGER_LENGTH_M / 2 * abs(approach_Bin[1]))
    entry = _entry_points(frame, p_stage, hand_half_y, FINGER_LENGTH_M / 2, config,
                          pregrasp_standoff_m)
    if isinstance(entry, str):
        return None, entry, 0, yaw_deg
    p_pregrasp, p_entry = entry
    R_WBin = frame.X_WBin.rotation()
    R_WTool = tool_rotation_W(R_WBin @ approach_Bin, R_WBin @ closing_Bin, R_WBin @ up, pitch)
    blocked = _blocked_voxels(
        obstacles_Bin, p_grasp, (R_WBin.inverse() @ R_WTool).matrix(), opening, lift
    )
    decision = GraspDecision(
        arm="", X_WToolGrasp=RigidTransform(R_WTool, frame.X_WBin @ p_grasp),
        p_WToolAbove=frame.X_WBin @ p_above, p_WToolPregrasp=frame.X_WBin @ p_pregrasp,
        finger_open_m=opening, finger_closed_m=max(0.0, width / 2 - grasp_config.squeeze_m),
        item_width_m=width, item_height_m=item.height_m, lift_m=lift, pitch_rad=pitch,
        tool_above_item_bottom_m=float(tool_z - item.bottom_z_Bin),
        p_WToolEntry=None if p_entry is None else frame.X_WBin @ p_entry,
    )
    return decision, "", blocked, yaw_deg


def _entry_points(
    frame: _BinFrame, p_toward_Bin: np.ndarray, hand_half_y: float, hand_half_x: float,
    config: GraspCandidatesConfig, pregrasp_standoff_m: float,
) -> tuple[np.ndarray, np.ndarray | None] | str:
    """The pre-grasp in front of the bin and, when the hand must enter elsewhere than in line with
    ``p_toward_Bin`` (a flange narrows the opening), the entry point just inside it; or why the
    open hand does not fit through the opening."""
    y = frame.entry_y(float(p_toward_Bin[1]), hand_half_y, config.wall_clearance_m)
    if isinstance(y, str):
        return y
    z = float(p_toward_Bin[2])
    p_pregrasp = np.array([frame.half_m[0] + hand_half_x + pregrasp_standoff_m, y, z])
    if abs(y - p_toward_Bin[1]) < 1e-3:
        return p_pregrasp, None
    # Past the front trim (a centimeter deep) before moving sideways.
    p_entry = np.array([frame.half_m[0] - hand_half_x - FRONT_TRIM_CLEARANCE_M, y, z])
    return p_pregrasp, p_entry


def _top_candidate(
    box: TargetBox, frame: _BinFrame, closing_Bin: np.ndarray, obstacles_Bin: np.ndarray,
    grasp_config: GraspConfig, config: GraspCandidatesConfig, pregrasp_standoff_m: float,
) -> tuple[GraspDecision | None, str, int]:
    """A top pinch closing along ``closing_Bin`` (fingers down): (decision, refusal, blocked)."""
    up = np.array([0.0, 0.0, 1.0])
    corners = frame.X_WBin.inverse().multiply(box.corners_W().T).T
    center = frame.X_WBin.inverse() @ box.X_WItem.translation()
    width = _extent_along(corners, closing_Bin)
    half = frame.half_m
    floor, bottom, top = -half[2], float(corners[:, 2].min()), float(corners[:, 2].max())
    tool_z = max(
        floor + config.top_fingertip_floor_clearance_m + FINGER_LENGTH_M / 2,
        top + grasp_config.palm_item_clearance_m - PALM_NEAR_M,
        bottom + FINGER_LENGTH_M / 2,
    )
    over_lip_z = frame.lip_z_Bin + grasp_config.lip_clearance_m + FINGER_LENGTH_M / 2
    if abs(closing_Bin[1]) > 0.95:
        # Closing across the width, the open fingers straddle the item on the way in.
        travel_z = max(tool_z, over_lip_z)
    else:
        # The fingertips pass over the item's own top; the reach IK keeps the hand off the shelf.
        travel_z = max(top + config.min_finger_margin_m + FINGER_LENGTH_M / 2, over_lip_z)
    lift = max(travel_z - tool_z, frame.lip_z_Bin + grasp_config.lip_clearance_m - bottom, 0.02)
    hand_top = tool_z + lift + WRIST_TO_TOOL_M + FOREARM_RADIUS_M + config.ceiling_clearance_m
    if hand_top > half[2] + 1e-4:
        return None, (
            f"no room above the item: the lifted hand would reach {hand_top - half[2]:.3f} m "
            f"past the bin's ceiling"
        ), 0
    perpendicular = np.cross(up, closing_Bin)
    walls = frame.walls_2d(config.wall_clearance_m)
    # The palm and the wrist above the fingers are wider than a pad across the closing axis
    # (the forearm behind the wrist may come in at an angle; the reach IK checks it).
    hand_half_m = max(PALM_SIZE_M[0] / 2, WRIST_RADIUS_M)
    for sign in (1.0, -1.0):
        reach = max_inner_distance_m(center[:2], sign * perpendicular[:2], closing_Bin[:2], 0.0,
                                     walls)
        if reach + FINGER_PAD_THICKNESS_M < hand_half_m:
            return None, "the hand does not fit between the item's center and a wall", 0
    placement = place_fingers(center[:2], closing_Bin[:2], perpendicular[:2],
                              FINGER_PAD_WIDTH_M / 2, width, walls, _margins(grasp_config, config),
                              _TOP_HAND_POINTS)
    if isinstance(placement, str):
        return None, placement, 0
    opening, shift = placement
    p_grasp = np.array([center[0], center[1], tool_z]) + shift * closing_Bin
    p_above = p_grasp + lift * up
    hand_half_y = ((opening + FINGER_PAD_THICKNESS_M) * abs(closing_Bin[1])
                   + hand_half_m * abs(perpendicular[1]))
    hand_half_x = ((opening + FINGER_PAD_THICKNESS_M) * abs(closing_Bin[0])
                   + hand_half_m * abs(perpendicular[0]))
    entry = _entry_points(frame, p_above, hand_half_y, hand_half_x, config, pregrasp_standoff_m)
    if isinstance(entry, str):
        return None, entry, 0
    p_pregrasp, p_entry = entry
    R_WBin = frame.X_WBin.rotation()
    R_WTool = tool_rotation_W(-(R_WBin @ up), R_WBin @ closing_Bin, R_WBin @ up, 0.0)
    blocked = _blocked_voxels(
        obstacles_Bin, p_grasp, (R_WBin.inverse() @ R_WTool).matrix(), opening, lift
    )
    decision = GraspDecision(
        arm="", X_WToolGrasp=RigidTransform(R_WTool, frame.X_WBin @ p_grasp),
        p_WToolAbove=frame.X_WBin @ p_above, p_WToolPregrasp=frame.X_WBin @ p_pregrasp,
        finger_open_m=opening, finger_closed_m=max(0.0, width / 2 - grasp_config.squeeze_m),
        item_width_m=width, item_height_m=top - bottom, lift_m=lift, pitch_rad=0.0,
        tool_above_item_bottom_m=float(tool_z - bottom),
        p_WToolEntry=None if p_entry is None else frame.X_WBin @ p_entry,
    )
    return decision, "", blocked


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
    frame = _BinFrame(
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
        decision, refused, blocked = _top_candidate(
            box, frame, axis, obstacles_Bin, grasp_config, config, pregrasp_standoff_m
        )
        score = config.top_pinch_score - config.misalignment_penalty_per_deg * misalignment
        layouts.append((f"top pinch across {_axis_name(axis)}", TOP, score, decision, refused,
                        blocked))
    candidates = []
    for name, kind, score, decision, refused, blocked in layouts:
        score -= config.blocked_voxel_penalty * blocked
        if decision is not None:
            score -= config.width_penalty_per_m * decision.item_width_m
        if not refused and blocked > config.max_blocked_voxels:
            refused = f"{blocked} voxels of another item inside the fingers"
        if not refused and decision is not None:
            refused = _too_little_contact(box, decision, config)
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
]
