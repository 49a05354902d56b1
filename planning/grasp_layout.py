"""What the grasp candidates share: the target as a box, the candidates' numbers, the bin's
frame and where the open hand passes (:mod:`shelfpick.planning.grasp_candidates`,
:mod:`shelfpick.planning.top_pinch`).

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
from shelfpick.planning.finger_room import FingerMargins, FrontTrim
from shelfpick.planning.grasp import GraspConfig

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
        blocked_voxel_penalty: Score lost per voxel of another item in the open hand's way at
            the grasp (its fingers and palm, there and on the way down to it:
            :func:`blocked_voxels`).
        max_blocked_voxels: More such voxels than this refuse the candidate (a few are the
            FCN's stray labels on the target's own border; a neighbour's side between the
            fingers is dozens).
        blocked_way_penalty: Score lost by a candidate whose hand on its way in, or the item it
            carries out, meets more than ``max_blocked_voxels`` even as high as the hand may
            enter (it pushes a neighbour in front; still tried when nothing better is left).
        way_voxel_penalty: Score lost, besides ``blocked_way_penalty``, per voxel the way in
            meets beyond ``max_blocked_voxels``: a hand that would shove a whole neighbour
            along loses to one that grazes a few of its voxels.
        top_fingertip_floor_clearance_m: A top pinch's fingertips stay this far above the floor.
        ceiling_clearance_m: Room kept between the forearm and the bin's ceiling.
        min_pad_contact_m: Where a pad meets the item's side must be at least this wide in
            every direction (a strip, as under a top pinch's fingertips on a flat item or on an
            edge the fingers barely reach, lets the item turn out of the grip).
        top_tilts_deg: Each top pinch is also laid out with the hand turned this far about the
            closing axis (each angle, 0 to 60), the wrist toward the opening: the wrist then
            stands lower, so the pinch fits under a lower ceiling (empty: upright only).
        tilted_top_penalty: Score lost by a tilted top pinch per degree of its tilt.
        max_between_pads_voxels: More of another item's voxels than this between the open pads
            at the grasp, off the target (:func:`between_pads_voxels`), refuse the candidate:
            the pads would close on that item too (an item lying on the target is hundreds).
        between_pads_margin_m: ...counted outside the target's box grown by this much.
        fallback_max_miss_m: With a fitted model, the segment's fallback grasp is refused when
            its tool lies farther than this outside the model's box.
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
    max_blocked_voxels: int = 10
    blocked_way_penalty: float = 0.5
    way_voxel_penalty: float = 0.002
    top_fingertip_floor_clearance_m: float = 0.008
    ceiling_clearance_m: float = 0.0
    min_pad_contact_m: float = 0.005
    top_tilts_deg: list[float] = dataclasses.field(default_factory=lambda: [30.0, 45.0])
    tilted_top_penalty: float = 0.0005
    max_between_pads_voxels: int = 20
    between_pads_margin_m: float = 0.01
    fallback_max_miss_m: float = 0.02

    def validate(self, prefix: str = "GraspCandidatesConfig") -> None:
        """Raises ValueError naming the first bad field and its value."""
        for field in dataclasses.fields(self):
            if field.name == "top_tilts_deg":
                continue
            value = getattr(self, field.name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{prefix}.{field.name} must be >= 0, got {value!r}")
        if self.max_front_yaw_deg > 60.0:
            raise ValueError(
                f"{prefix}.max_front_yaw_deg must be <= 60, got {self.max_front_yaw_deg!r}"
            )
        for tilt in self.top_tilts_deg:
            if not (np.isfinite(tilt) and 0 < tilt <= 60.0):
                raise ValueError(
                    f"{prefix}.top_tilts_deg must hold angles in (0, 60], got {tilt!r}"
                )


@dataclasses.dataclass(frozen=True)
class BinFrame:
    """The target bin's inner box (``X_WBin``, its half sizes), its lip's height and its
    opening's extent across, in the bin frame."""

    X_WBin: RigidTransform
    half_m: np.ndarray
    lip_z_Bin: float
    opening_y_Bin: tuple[float, float]

    def front_trim(self, clearance_m: float) -> FrontTrim:
        """The opening's sides as half-planes, for what reaches past the bins' front plane."""
        low, high = self.opening_y_Bin
        return FrontTrim(float(self.half_m[0] - clearance_m), [
            (np.array([0.0, 1.0]), high - clearance_m),
            (np.array([0.0, -1.0]), -low - clearance_m),
        ])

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


def finger_margins(grasp_config: GraspConfig, config: GraspCandidatesConfig) -> FingerMargins:
    """The fingers' margins from the grasp and the candidates' numbers."""
    return FingerMargins(grasp_config.finger_gap_margin_m, config.min_finger_margin_m,
                         config.wall_clearance_m)


def extent_along(corners: np.ndarray, direction: np.ndarray) -> float:
    """The extent of ``corners`` (N, 3) along the unit ``direction``."""
    values = corners @ direction
    return float(values.max() - values.min())


def _path_samples(path_Bin: np.ndarray, step_m: float) -> np.ndarray:
    """(S, 3) points along ``path_Bin``'s polyline, every ``step_m`` at most."""
    samples = [path_Bin[:1]]
    for start, end in zip(path_Bin[:-1], path_Bin[1:], strict=True):
        count = max(1, int(np.ceil(np.linalg.norm(end - start) / step_m)))
        samples.append(start + np.linspace(0.0, 1.0, count + 1)[1:, None] * (end - start))
    return np.concatenate(samples)


def blocked_voxels(
    obstacles_Bin: np.ndarray, path_Bin: np.ndarray, R_BinTool: np.ndarray, opening_m: float,
    step_m: float = 0.005, held_Tool: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> int:
    """Other items' voxels the open hand would meet: inside either finger's box or the palm's,
    at the grasp or anywhere on its way in (or, given ``held_Tool``, inside the held item's box
    on its way out).

    The way is ``path_Bin``'s polyline of the tool's positions (say the grasp, the point above
    it, the entry, the pre-grasp), sampled every ``step_m``; the hand keeps its orientation on
    it. A neighbour in front of the target, one beside it where the palm comes down, or one over
    a finger's place all count.

    Args:
        obstacles_Bin: (N, 3) the other items' voxel centers.
        path_Bin: (K, 3) the tool's positions along the way.
        R_BinTool: The tool's orientation (+z along the fingers, +y closing).
        opening_m: Each finger's distance from the tool's axis.
        step_m: The sampling step along the way.
        held_Tool: The held item's box in the tool frame (:func:`held_box_Tool`): count what
            it meets instead of the open hand, leaving out what lies inside it at the path's
            start (the grasp).
    """
    obstacles_Bin = np.asarray(obstacles_Bin, dtype=float).reshape(-1, 3)
    path_Bin = np.asarray(path_Bin, dtype=float).reshape(-1, 3)
    if len(obstacles_Bin) == 0:
        return 0
    samples = _path_samples(path_Bin, step_m)
    # Only voxels within the hand's (or the item's) reach of the way can be met.
    reach = opening_m + FINGER_PAD_THICKNESS_M + FINGER_LENGTH_M + PALM_SIZE_M[2] + PALM_SIZE_M[1]
    if held_Tool is not None:
        reach = float(np.linalg.norm(held_Tool[0]) + np.linalg.norm(held_Tool[2]))
    near = np.all((obstacles_Bin >= samples.min(axis=0) - reach)
                  & (obstacles_Bin <= samples.max(axis=0) + reach), axis=1)
    points = obstacles_Bin[near]
    # (S, N, 3): each voxel in the tool frame at each sample.
    local = (points[None, :, :] - samples[:, None, :]) @ R_BinTool
    if held_Tool is not None:
        # What lies inside the item where it stands is the item (mislabelled) or rides on it.
        at_grasp = _in_held_box((points - path_Bin[0]) @ R_BinTool, held_Tool)
        inside = _in_held_box(local, held_Tool).any(axis=0) & ~at_grasp
        return int(np.count_nonzero(inside))
    across, along_y, along_z = np.abs(local[..., 0]), np.abs(local[..., 1]), local[..., 2]
    fingers = ((along_y >= opening_m) & (along_y <= opening_m + FINGER_PAD_THICKNESS_M)
               & (across <= FINGER_PAD_WIDTH_M / 2) & (np.abs(along_z) <= FINGER_LENGTH_M / 2))
    palm = ((across <= PALM_SIZE_M[0] / 2) & (along_y <= PALM_SIZE_M[1] / 2)
            & (along_z < -FINGER_LENGTH_M / 2)
            & (along_z >= -FINGER_LENGTH_M / 2 - PALM_SIZE_M[2]))
    return int(np.count_nonzero((fingers | palm).any(axis=0)))


def between_pads_voxels(
    obstacles_W: np.ndarray, X_WTool: RigidTransform, opening_m: float, box: TargetBox,
    margin_m: float,
) -> int:
    """Other items' voxels that the closing pads would take along with the target: between the
    open pads at the grasp (over the pads' width and length), outside the target's box grown by
    ``margin_m`` (its own border voxels that the FCN labels otherwise lie within that margin).

    An item lying on a flat target, or leaning on its side in the fingers' span, is not in the
    open hand's way (:func:`blocked_voxels`), yet the pads close on it first, and the grip holds
    it instead of, or beside, the target.

    Args:
        obstacles_W: (N, 3) the other items' voxel centers.
        X_WTool: The tool's pose at the grasp (+z along the fingers, +y closing).
        opening_m: Each finger's distance from the tool's axis while open.
        box: The target's box (the fitted model's).
        margin_m: How far the box is grown before what lies in it is left out.
    """
    obstacles_W = np.asarray(obstacles_W, dtype=float).reshape(-1, 3)
    if len(obstacles_W) == 0:
        return 0
    local = X_WTool.inverse().multiply(obstacles_W.T).T
    between = ((np.abs(local[:, 0]) <= FINGER_PAD_WIDTH_M / 2)
               & (np.abs(local[:, 1]) < opening_m)
               & (np.abs(local[:, 2]) <= FINGER_LENGTH_M / 2))
    in_item = np.all(
        np.abs(box.X_WItem.inverse().multiply(obstacles_W[between].T).T)
        <= np.asarray(box.size_m, dtype=float) / 2 + margin_m, axis=1,
    )
    return int(np.count_nonzero(~in_item))


def held_box_Tool(
    box: TargetBox, X_WBin: RigidTransform, p_grasp: np.ndarray, R_BinTool: np.ndarray,
    shrink_m: float = 0.005,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The held item's box in the tool frame: (its center, its axes as columns, its half
    sizes), shrunk by ``shrink_m`` on each side (the voxels of a neighbour that touches it are
    no obstacle on the way out: the item leaves them as it rises)."""
    X_BinItem, size_m = X_WBin.inverse() @ box.X_WItem, box.size_m
    R_ToolBin = np.asarray(R_BinTool, dtype=float).T
    p_ToolItem = R_ToolBin @ (X_BinItem.translation() - np.asarray(p_grasp, dtype=float))
    R_ToolItem = R_ToolBin @ X_BinItem.rotation().matrix()
    half_m = np.maximum(np.asarray(size_m, dtype=float) / 2 - shrink_m, 0.0)
    return p_ToolItem, R_ToolItem, half_m


def _in_held_box(local_Tool: np.ndarray, held_Tool) -> np.ndarray:
    p_ToolItem, R_ToolItem, half_m = held_Tool
    return np.all(np.abs((local_Tool - p_ToolItem) @ R_ToolItem) <= half_m, axis=-1)


def clear_way_in(
    obstacles_Bin: np.ndarray, p_grasp: np.ndarray, lift_m: float, max_lift_m: float,
    R_BinTool: np.ndarray, opening_m: float, entry_for, max_blocked: int,
    held_Tool: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None, step_m: float = 0.01,
):
    """The lowest way in and out over the neighbours: the lift (from ``lift_m`` up to
    ``max_lift_m``, in ``step_m`` steps) whose way meets at most ``max_blocked`` other items'
    voxels, else the one that meets the fewest.

    Entering at the lift's height, the open hand passes over whatever stands between the bin's
    opening and the target; too low, it sweeps a neighbour along or comes down on it. Carried out
    the same way at the same height, the item (``held_Tool``, its box in the tool frame) must
    pass over them too. The way is the tool's path between the pre-grasp and the point above the
    grasp; what the hand meets at the grasp and on its way down to it is counted apart (the
    candidate's blocked voxels).

    Args:
        obstacles_Bin: (N, 3) the other items' voxel centers.
        p_grasp: The tool's grasp position.
        lift_m: The lift the grasp needs (over the lip, the item's top).
        max_lift_m: The highest lift the hand may enter at.
        R_BinTool: The tool's orientation.
        opening_m: Each finger's distance from the tool's axis.
        entry_for: ``p_above -> (p_pregrasp, p_entry or None)``, or a refusal string.
        max_blocked: See above.
        held_Tool: The held item's box in the tool frame (:func:`held_box_Tool`), or None.
        step_m: See above.

    Returns:
        (lift, p_above, entry or refusal, voxels met at the grasp and on the way down, voxels
        met on the way in and out).
    """
    up = np.array([0.0, 0.0, 1.0])
    best = None
    for k in range(max(0, int(np.floor((max_lift_m - lift_m) / step_m + 1e-9))) + 1):
        lift = lift_m + k * step_m
        p_above = p_grasp + lift * up
        entry = entry_for(p_above)
        if isinstance(entry, str):
            return best if best is not None else (lift, p_above, entry, 0, 0)
        p_pregrasp, p_entry = entry
        path = np.array([p_above, *([] if p_entry is None else [p_entry]), p_pregrasp])
        way = blocked_voxels(obstacles_Bin, path, R_BinTool, opening_m)
        if held_Tool is not None:
            # Lifted from the grasp, then carried out.
            way += blocked_voxels(obstacles_Bin, np.concatenate([[p_grasp], path]), R_BinTool,
                                  opening_m, held_Tool=held_Tool)
        if best is None or way < best[4]:
            down = blocked_voxels(obstacles_Bin, np.array([p_grasp, p_above]), R_BinTool,
                                  opening_m)
            best = (lift, p_above, entry, down, way)
        if way <= max_blocked or len(obstacles_Bin) == 0:
            break
    return best


def entry_points(
    frame: BinFrame, p_toward_Bin: np.ndarray, hand_half_y: float, hand_half_x: float,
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


__all__ = [
    "BinFrame",
    "FRONT_TRIM_CLEARANCE_M",
    "GraspCandidatesConfig",
    "TargetBox",
    "WRIST_RADIUS_M",
    "blocked_voxels",
    "clear_way_in",
    "entry_points",
    "extent_along",
    "finger_margins",
    "held_box_Tool",
]
