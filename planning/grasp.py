"""Grasp and place decisions from the map's target voxels: arm, approach, closing axis, finger gap.

Everything here reads perception outputs (the target's occupied voxel centers ``target_points_W``
and their centroid ``centroid_W``), the *estimated* shelf pose and the robot's own base pose; never
the true item poses.

The hand enters a bin horizontally through its opening, along the shelf's -x (tool +z), and closes
its fingers along a horizontal axis across the bin (tool +y along the shelf's +y), so the tool's +x
is vertical. That is the only posture that fits a 0.2 m tall bin with an item lying on its floor:
a finger cannot get under a lying item, and a top-down hand does not fit under the bin's ceiling.
A vertical closing axis (tool +y along world z) is available through ``GraspConfig.closing_axis``
for items that stand clear of the floor (e.g. on top of another item).

Where the tool goes (the pads are ``FINGER_LENGTH_M`` long along the approach, centered on the
tool frame, and the palm face is half a finger behind the tool):

* depth: the centroid's, but no more than ``max_pad_overhang_m`` past the item's nearest face, so
  the palm never rides over a long item;
* height: the centroid's, but high enough that the palm clears the bin floor;
* lift: high enough that the item's bottom clears the bin's front lip on the way out.
"""

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.models.humanoid import (
    FINGER_LENGTH_M,
    FINGER_PAD_WIDTH_M,
    GRIPPER_OPEN_M,
    PALM_FACE_M,
    PALM_SIZE_M,
    TOOL_OFFSET_M,
)
from shelfpick.models.shelf import FASCIA_DROP_M, ROWS, bin_inner_box_W

# Hand geometry (models/humanoid.py) about the tool frame: the palm box spans PALM_NEAR_M to
# PALM_FAR_M behind the tool (0.04 to 0.08 m); a pad is a finger long, centered on the tool.
PALM_HALF_HEIGHT_M = PALM_SIZE_M[0] / 2
PALM_NEAR_M = TOOL_OFFSET_M - PALM_FACE_M
PALM_FAR_M = PALM_NEAR_M + PALM_SIZE_M[2]
PAD_HALF_HEIGHT_M = FINGER_PAD_WIDTH_M / 2
WRIST_TO_TOOL_M = TOOL_OFFSET_M
FOREARM_RADIUS_M = 0.04


def hand_drop_below_tool_m(pitch_rad: float) -> float:
    """Returns how far the hand's lowest point lies below the tool origin when the approach axis
    is pitched down by ``pitch_rad`` (fingertips go down, the palm goes up)."""
    s, c = np.sin(pitch_rad), np.cos(pitch_rad)
    fingertip = FINGER_LENGTH_M / 2 * s + PAD_HALF_HEIGHT_M * c
    palm = PALM_HALF_HEIGHT_M * c - PALM_NEAR_M * s
    return float(max(fingertip, palm))


def palm_drop_below_tool_m(pitch_rad: float) -> float:
    """Returns how far the palm's lowest point lies below the tool origin (negative: above) for an
    approach axis pitched down by ``pitch_rad``."""
    return float(PALM_HALF_HEIGHT_M * np.cos(pitch_rad) - PALM_NEAR_M * np.sin(pitch_rad))


def tool_rotation_W(
    approach_W: np.ndarray, closing_W: np.ndarray, up_W: np.ndarray, pitch_rad: float
) -> RotationMatrix:
    """Returns R_WTool: +z along the approach pitched down by ``pitch_rad`` about the closing
    axis, +y along the closing axis, +x = y cross z."""
    approach_W = np.asarray(approach_W, dtype=float)
    z_W = np.cos(pitch_rad) * approach_W - np.sin(pitch_rad) * np.asarray(up_W, dtype=float)
    y_W = np.asarray(closing_W, dtype=float)
    # For a vertical closing axis the pitch turns about it and would tilt y; keep y exact.
    z_W = z_W - np.dot(z_W, y_W) * y_W
    z_W /= np.linalg.norm(z_W)
    x_W = np.cross(y_W, z_W)
    return RotationMatrix(np.column_stack([x_W, y_W, z_W]))


@dataclasses.dataclass
class GraspConfig:
    """Tunable numbers of the grasp decision (meters).

    Attributes:
        closing_axis: ``"horizontal"`` (fingers close across the bin) or ``"vertical"``.
        finger_gap_margin_m: Extra opening on each side of the item while approaching.
        min_finger_gap_m: Smallest opening used while approaching.
        squeeze_m: How far past the item's estimated faces each finger is commanded, so the PD
            squeezes (force ~ kp * squeeze_m per finger, 70 N with the hand's 2 kN/m; a lighter
            squeeze let more items slip out of the pads on the lift and the carry).
        max_pad_overhang_m: The tool goes at most this far past the item's nearest face.
        palm_floor_clearance_m: Gap kept between the palm and the bin floor.
        palm_item_clearance_m: Gap the palm needs over an item's top to grasp at its centroid.
        lip_clearance_m: Gap kept between the item's (and fingers') bottom and the bin's front
            lip while lifting and carrying it out.
        place_drop_height_m: Height of the item's bottom above the tote's rim when released.
        wrist_lip_clearance_m: Gap kept between the forearm at the wrist and the bin's lip.
        max_pitch_deg: The steepest downward pitch of the approach axis.
    """

    closing_axis: str = "horizontal"
    finger_gap_margin_m: float = 0.02
    min_finger_gap_m: float = 0.06
    squeeze_m: float = 0.035
    max_pad_overhang_m: float = 0.03
    palm_floor_clearance_m: float = 0.006
    palm_item_clearance_m: float = 0.003
    lip_clearance_m: float = 0.012
    place_drop_height_m: float = 0.03
    wrist_lip_clearance_m: float = 0.012
    max_pitch_deg: float = 40.0

    def validate(self, prefix: str = "GraspConfig") -> None:
        """Raises ValueError naming the first bad field and its value.

        Args:
            prefix: How the message names this config (e.g. ``"controller.grasp"``).
        """
        if self.closing_axis not in ("horizontal", "vertical"):
            raise ValueError(
                f"{prefix}.closing_axis must be 'horizontal' or 'vertical', got "
                f"{self.closing_axis!r}"
            )
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name != "closing_axis" and not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{prefix}.{field.name} must be >= 0, got {value!r}")


@dataclasses.dataclass
class GraspDecision:
    """Where and how to grasp, all in world.

    Attributes:
        arm: ``"left"`` or ``"right"``.
        X_WToolGrasp: The tool frame's pose at the grasp (+z approach, +y closing).
        p_WToolAbove: The tool's position lifted above the grasp (inside the bin).
        p_WToolPregrasp: The tool's position outside the bin, lifted, on the approach line.
        finger_open_m: Per-finger opening while approaching (joint value).
        finger_closed_m: Per-finger command while holding (past the item's faces).
        item_width_m: The item's estimated extent along the closing axis.
        item_height_m: The item's estimated vertical extent.
        lift_m: How far the tool rises from the grasp.
        pitch_rad: How far the approach axis is pitched down from horizontal.
        tool_above_item_bottom_m: Height of the tool above the item's lowest point.
        p_WToolEntry: Where the tool is once through the bin's opening, when the way in bends
            there (the open hand enters where the opening is wide enough, then moves to
            ``p_WToolAbove``); None: straight from the pre-grasp.
        way_voxels: Other items' voxels the open hand meets on its way in from the pre-grasp
            to ``p_WToolAbove``, and the held item on its way out (the map's evidence; 0 when
            the way is clear).
    """

    arm: str
    X_WToolGrasp: RigidTransform
    p_WToolAbove: np.ndarray
    p_WToolPregrasp: np.ndarray
    finger_open_m: float
    finger_closed_m: float
    item_width_m: float
    item_height_m: float
    lift_m: float
    pitch_rad: float
    tool_above_item_bottom_m: float
    p_WToolEntry: np.ndarray | None = None
    way_voxels: int = 0


class GraspDecisionError(ValueError):
    """No grasp fits the item (e.g. wider than the open gripper); the message says why."""


def choose_arm(centroid_W: np.ndarray, X_WBase: RigidTransform) -> str:
    """Returns the arm on the centroid's side of the robot: ``"left"`` when it is at +y of the
    robot's base frame (the robot faces its +x), else ``"right"``."""
    p_BaseCentroid = X_WBase.inverse() @ np.asarray(centroid_W, dtype=float).reshape(3)
    return "left" if p_BaseCentroid[1] >= 0.0 else "right"


TOP_LAYER_MIN_FRACTION = 0.005
LAYER_TOLERANCE_M = 0.001


def item_top_z(z: np.ndarray, min_fraction: float = TOP_LAYER_MIN_FRACTION) -> float:
    """The height of the segment's top: the highest voxel layer that holds at least
    ``min_fraction`` of its voxels (within ``LAYER_TOLERANCE_M`` of one another).

    A few stray voxels above the surface must not raise the top: the palm-over-the-item decision
    below flips on one 5 mm layer (Kinect-class depth noise put 11 of the tee shirt's 9,515
    voxels one layer above its top, and the hand then grasped 9 cm short of the centroid, near
    the shirt's front edge, and lost it on the way to the tote). A real top layer holds far more
    (0.5-17 % in the scenarios' maps), and then the result is the plain maximum.
    """
    z = np.sort(np.asarray(z, dtype=float))
    count = max(1, int(np.ceil(min_fraction * z.size)))
    kth_highest = z[-count]
    return float(z[z <= kth_highest + LAYER_TOLERANCE_M].max())


def _check_points(target_points_W: np.ndarray) -> np.ndarray:
    points = np.asarray(target_points_W, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise ValueError(f"target_points_W must be a non-empty (N, 3) array, got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("target_points_W must be finite")
    return points


def bin_lip_height_W(bin_name: str, X_WShelf: RigidTransform) -> float:
    """Returns the world z of the top of the bin's front lip (for an upright shelf)."""
    for names, _, lip_z, _ in ROWS:
        if bin_name in names:
            return float((X_WShelf @ np.array([0.0, 0.0, lip_z]))[2])
    raise ValueError(f"unknown bin {bin_name!r}")


@dataclasses.dataclass(frozen=True)
class ItemExtent:
    """The target's extent from its voxel centers, in the bin frame (x toward the opening, z up).

    Attributes:
        centroid_Bin: The centroid (the reach target).
        width_m: Extent along the closing axis (between voxel centers: the item's faces lie half
            a voxel beyond; the voxels are small).
        bottom_z_Bin: Height of the lowest voxel.
        height_m: From the lowest voxel to the top layer (:func:`item_top_z`).
        front_x_Bin: The voxel nearest the bin's opening.
    """

    centroid_Bin: np.ndarray
    width_m: float
    bottom_z_Bin: float
    height_m: float
    front_x_Bin: float

    @property
    def top_z_Bin(self) -> float:
        """Height of the item's top."""
        return self.bottom_z_Bin + self.height_m


def item_extent_Bin(
    points_W: np.ndarray, centroid_W: np.ndarray, X_WBin: RigidTransform, closing_W: np.ndarray
) -> ItemExtent:
    """Measures the target's voxels (checked (N, 3) centers) in the bin frame ``X_WBin``."""
    points_Bin = X_WBin.inverse().multiply(points_W.T).T
    closing_Bin = X_WBin.rotation().inverse() @ closing_W
    extent_along_closing = points_Bin @ closing_Bin
    bottom_z_Bin = float(points_Bin[:, 2].min())
    return ItemExtent(
        centroid_Bin=X_WBin.inverse() @ centroid_W,
        width_m=float(extent_along_closing.max() - extent_along_closing.min()),
        bottom_z_Bin=bottom_z_Bin,
        height_m=float(item_top_z(points_Bin[:, 2]) - bottom_z_Bin),
        front_x_Bin=float(points_Bin[:, 0].max()),
    )


def finger_openings_m(item_width_m: float, config: GraspConfig) -> tuple[float, float]:
    """Returns the per-finger ``(opening while approaching, command while holding)``.

    Raises:
        GraspDecisionError: when the item does not fit between the open fingers.
    """
    max_gap_m = 2 * GRIPPER_OPEN_M
    gap_m = max(item_width_m + 2 * config.finger_gap_margin_m, config.min_finger_gap_m)
    if item_width_m + 0.01 > max_gap_m:
        raise GraspDecisionError(
            f"the target is {item_width_m:.3f} m wide along the closing axis; the open gripper "
            f"spans {max_gap_m:.3f} m"
        )
    gap_m = min(gap_m, max_gap_m)
    return float(gap_m / 2), float(max(0.0, item_width_m / 2 - config.squeeze_m))


def tool_height_and_pitch(
    centroid_z_Bin: float,
    floor_z_Bin: float,
    lip_z_Bin: float,
    config: GraspConfig,
    lever_m: float = WRIST_TO_TOOL_M,
) -> tuple[float, float]:
    """Returns the tool's height in the bin frame and the approach's downward pitch (rad).

    Height and pitch depend on each other: a low tool needs the hand pitched down so the wrist
    (and the forearm behind it) clears the lip, and a pitched hand reaches lower with its
    fingertips, which raises the lowest tool height. Fixed-point steps settle both.

    ``lever_m`` is how far behind the tool the forearm passes over the lip: the wrist's
    distance for a tool near the opening, more for a deep grasp (which then needs less pitch).
    """
    pitch_rad = 0.0
    for _ in range(50):
        lowest_tool_z_Bin = (
            floor_z_Bin + hand_drop_below_tool_m(pitch_rad) + config.palm_floor_clearance_m
        )
        tool_z_Bin = max(centroid_z_Bin, lowest_tool_z_Bin)
        wrist_rise_needed_m = (
            lip_z_Bin + FOREARM_RADIUS_M + config.wrist_lip_clearance_m - tool_z_Bin
        )
        sin_pitch = np.clip(wrist_rise_needed_m / max(lever_m, WRIST_TO_TOOL_M), 0.0, 1.0)
        pitch_rad = float(min(np.arcsin(sin_pitch), np.deg2rad(config.max_pitch_deg)))
    return tool_z_Bin, pitch_rad


def tool_depth_x_Bin(
    item: ItemExtent, tool_z_Bin: float, pitch_rad: float, config: GraspConfig
) -> float:
    """Returns the tool's depth (bin x, decreasing into the bin).

    The centroid's when the palm passes over the item's top (a flat item under a pitched hand);
    otherwise no more than ``max_pad_overhang_m`` past the item's nearest face, so the palm stays
    in front of the item.
    """
    palm_lowest_z_Bin = tool_z_Bin - palm_drop_below_tool_m(pitch_rad)
    if palm_lowest_z_Bin >= item.top_z_Bin + config.palm_item_clearance_m:
        return float(item.centroid_Bin[0])
    return max(item.centroid_Bin[0], item.front_x_Bin - config.max_pad_overhang_m)


def lift_height_m(
    item: ItemExtent,
    tool_z_Bin: float,
    pitch_rad: float,
    lip_z_Bin: float,
    ceiling_z_Bin: float,
    config: GraspConfig,
) -> float:
    """Returns how far the tool rises from the grasp: both the item's bottom and the hand's
    lowest point clear the lip, and under a low ceiling as far as it allows (the reach IK then
    reports what cannot pass)."""
    hand_bottom_below_tool_m = hand_drop_below_tool_m(pitch_rad)
    lift_for_item = lip_z_Bin + config.lip_clearance_m - item.bottom_z_Bin
    lift_for_hand = lip_z_Bin + config.lip_clearance_m - (tool_z_Bin - hand_bottom_below_tool_m)
    lift_m = float(max(lift_for_item, lift_for_hand, 0.02))
    return float(min(lift_m, ceiling_room_m(item, tool_z_Bin, pitch_rad, ceiling_z_Bin)))


def front_max_lift_m(
    tool_Bin: np.ndarray, approach_Bin: np.ndarray, pitch_rad: float, half_m: np.ndarray,
    clearance_m: float = 0.01,
) -> float:
    """The highest a front pinch's tool may enter the bin at, above its grasp height: where the
    forearm, in line behind the pitched hand, passes under the fascia at the bin's opening."""
    across_to_opening_m = max(0.0, half_m[0] - tool_Bin[0]) / max(abs(approach_Bin[0]), 0.5)
    forearm_top_z = tool_Bin[2] + across_to_opening_m * np.tan(pitch_rad) + FOREARM_RADIUS_M
    return float(half_m[2] - FASCIA_DROP_M - clearance_m - forearm_top_z)


def ceiling_room_m(
    item: ItemExtent, tool_z_Bin: float, pitch_rad: float, ceiling_z_Bin: float
) -> float:
    """How far a front pinch's tool may rise from the grasp before the forearm behind the wrist
    (or the item's top) comes within 3 cm of the bin's ceiling (at least 0)."""
    highest = max(tool_z_Bin + WRIST_TO_TOOL_M * np.sin(pitch_rad) + FOREARM_RADIUS_M,
                  item.top_z_Bin)
    return float(max(ceiling_z_Bin - 0.03 - highest, 0.0))


def _grasp_axes_W(X_WShelf: RigidTransform, closing_axis: str):
    """The approach (into the bin), closing and up directions in world."""
    R_WShelf = X_WShelf.rotation()
    approach_W = R_WShelf @ np.array([-1.0, 0.0, 0.0])
    across_W = R_WShelf @ np.array([0.0, 1.0, 0.0])
    up_W = R_WShelf @ np.array([0.0, 0.0, 1.0])
    closing_W = across_W if closing_axis == "horizontal" else up_W
    return approach_W, closing_W, up_W


def decide_grasp(
    target_points_W: np.ndarray,
    centroid_W: np.ndarray,
    X_WShelf: RigidTransform,
    bin_name: str,
    X_WBase: RigidTransform,
    config: GraspConfig | None = None,
    pregrasp_standoff_m: float = 0.08,
) -> GraspDecision:
    """Decides the grasp of the target from its voxels.

    Args:
        target_points_W: (N, 3) centers of the target's occupied voxels.
        centroid_W: (3,) their centroid (the reach target).
        X_WShelf: The estimated shelf pose.
        bin_name: The target's bin.
        X_WBase: The robot's base pose (its own state).
        config: The tunable numbers.
        pregrasp_standoff_m: How far in front of the bin's front plane the pre-grasp tool is.

    Raises:
        ValueError: for malformed input.
        GraspDecisionError: when the item does not fit between the open fingers.
    """
    config = config or GraspConfig()
    config.validate()
    points_W = _check_points(target_points_W)
    centroid_W = np.asarray(centroid_W, dtype=float).reshape(3)
    if not np.all(np.isfinite(centroid_W)):
        raise ValueError(f"centroid_W must be finite, got {centroid_W}")
    bin_box_W = bin_inner_box_W(bin_name, X_WShelf)
    X_WBin = bin_box_W.X_ShelfBin
    half_bin = bin_box_W.half_size_m
    approach_W, closing_W, up_W = _grasp_axes_W(X_WShelf, config.closing_axis)
    item = item_extent_Bin(points_W, centroid_W, X_WBin, closing_W)
    finger_open_m, finger_closed_m = finger_openings_m(item.width_m, config)

    lip_z_Bin = bin_lip_height_W(bin_name, X_WShelf) - float(X_WBin.translation()[2])
    tool_z_Bin, pitch_rad = tool_height_and_pitch(
        item.centroid_Bin[2], -half_bin[2], lip_z_Bin, config
    )
    tool_x_Bin = tool_depth_x_Bin(item, tool_z_Bin, pitch_rad, config)
    p_BinGrasp = np.array([tool_x_Bin, item.centroid_Bin[1], tool_z_Bin])
    lift_m = lift_height_m(item, tool_z_Bin, pitch_rad, lip_z_Bin, half_bin[2], config)
    p_BinAbove = p_BinGrasp + np.array([0.0, 0.0, lift_m])
    # Outside the bin: the fingertips (half a finger ahead of the tool) stop short of the front.
    pregrasp_x_Bin = half_bin[0] + FINGER_LENGTH_M / 2 + pregrasp_standoff_m
    p_BinPregrasp = np.array([pregrasp_x_Bin, p_BinAbove[1], p_BinAbove[2]])

    R_WTool = tool_rotation_W(approach_W, closing_W, up_W, pitch_rad)
    return GraspDecision(
        arm=choose_arm(centroid_W, X_WBase),
        X_WToolGrasp=RigidTransform(R_WTool, X_WBin @ p_BinGrasp),
        p_WToolAbove=X_WBin @ p_BinAbove,
        p_WToolPregrasp=X_WBin @ p_BinPregrasp,
        finger_open_m=finger_open_m,
        finger_closed_m=finger_closed_m,
        item_width_m=item.width_m,
        item_height_m=item.height_m,
        lift_m=lift_m,
        pitch_rad=pitch_rad,
        tool_above_item_bottom_m=float(tool_z_Bin - item.bottom_z_Bin),
    )


def place_tool_position_W(
    p_WToteBottom: np.ndarray,
    tote_size_m: np.ndarray,
    grasp: GraspDecision,
    config: GraspConfig | None = None,
) -> np.ndarray:
    """Returns where the tool goes to release the item over the tote's center.

    The tool holds the item at the height it grasped it; the item's bottom must clear the rim by
    ``place_drop_height_m``.
    """
    config = config or GraspConfig()
    p_WToteBottom = np.asarray(p_WToteBottom, dtype=float).reshape(3)
    tote_size_m = np.asarray(tote_size_m, dtype=float).reshape(3)
    rim_z = p_WToteBottom[2] + tote_size_m[2]
    tool_z = rim_z + config.place_drop_height_m + grasp.tool_above_item_bottom_m
    return np.array([p_WToteBottom[0], p_WToteBottom[1], tool_z])
