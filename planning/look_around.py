"""The look-around: the viewpoints from which the humanoid looks into the target bin.

Wada et al. 2016 look into a bin from 12 viewpoints: standing at a fixed offset from the shelf,
the robot lowers its legs by 150, 100, 50 and 0 mm and, at each height, pitches its head to 3
angles 15 deg apart, the head yawed toward the bin. Here each height's middle pitch aims the
camera's optical axis at the center of the bin's free inside (from the *estimated* shelf pose, so
the plan never reads the true one), and the other pitches are offsets about it.

A viewpoint is three joint targets, ``squat`` (m, 0 = standing tall, negative = lowered),
``head_pan`` and ``head_tilt`` (rad, + tilt looks down); the rest of the posture (standing point,
arms) is the caller's.
"""

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from shelfpick.models.humanoid import (
    BASE_JOINTS,
    CAMERA_FRAME,
    HEAD_JOINTS,
    SQUAT_JOINT,
    SQUAT_RANGE_M,
)
from shelfpick.models.shelf import BIN_NAMES, bin_inner_box_W, checkerboard_corners_Shelf
from shelfpick.planning.active_look_config import MAX_PITCH_OFFSET_DEG, ActiveLookConfig

LOOK_AROUND_MODES = ("fixed", "active")

_AIM_ITERATIONS = 12
_AIM_TOLERANCE_RAD = 1e-9


def _check_views(
    prefix: str, standing_heights_lowered_m: list[float], head_pitch_offsets_deg: list[float]
) -> None:
    """Raises ValueError naming the first bad height or pitch offset (shared by both configs)."""
    lowest_m = -SQUAT_RANGE_M[0]
    if not standing_heights_lowered_m:
        raise ValueError(
            f"{prefix}.standing_heights_lowered_m must not be empty, got "
            f"{standing_heights_lowered_m!r}"
        )
    for index, value in enumerate(standing_heights_lowered_m):
        if not (math.isfinite(value) and 0.0 <= value <= lowest_m + 1e-12):
            raise ValueError(
                f"{prefix}.standing_heights_lowered_m[{index}] must be in [0, {lowest_m:g}] m, "
                f"got {value!r}"
            )
    if not head_pitch_offsets_deg:
        raise ValueError(
            f"{prefix}.head_pitch_offsets_deg must not be empty, got {head_pitch_offsets_deg!r}"
        )
    for index, value in enumerate(head_pitch_offsets_deg):
        if not (math.isfinite(value) and abs(value) <= MAX_PITCH_OFFSET_DEG):
            raise ValueError(
                f"{prefix}.head_pitch_offsets_deg[{index}] must be finite and within "
                f"+-{MAX_PITCH_OFFSET_DEG:g} deg, got {value!r}"
            )


@dataclasses.dataclass
class LookAroundConfig:
    """Where the look-around looks from (the paper's 12 views by default), and how it waits.

    ``mode: fixed`` visits the views of ``standing_heights_lowered_m`` x
    ``head_pitch_offsets_deg`` in order; ``mode: active`` chooses each next view by its expected
    information about the target (:mod:`shelfpick.planning.next_best_view`, ``active``) and stops
    when the target is known or at the view budget.

    This is the scenario's ``look_around`` block as is (loadable with
    ``pydrake.common.yaml.yaml_load_typed``, so this module keeps real annotations).

    Attributes:
        standing_heights_lowered_m: How far the legs are lowered at each standing height (m,
            >= 0, at most 0.20), in the order visited.
        head_pitch_offsets_deg: Head pitch offsets (deg, + looks down) about the pitch that aims
            the camera at the bin's center, in the order visited at each height.
        head_yaw_toward_bin: Pan the head so the bin's center is on the image's vertical center
            line; when False the pan stays at 0.
        settle_before_view_s: Time at a viewpoint, once the posture is reached, before the view is
            captured (the map fuses only frames from a still camera).
        mode: ``fixed`` or ``active``.
        active: The active mode's candidate views and stopping rule.
    """

    standing_heights_lowered_m: list[float] = dataclasses.field(
        default_factory=lambda: [0.15, 0.10, 0.05, 0.0]
    )
    head_pitch_offsets_deg: list[float] = dataclasses.field(
        default_factory=lambda: [-15.0, 0.0, 15.0]
    )
    head_yaw_toward_bin: bool = True
    settle_before_view_s: float = 1.0
    mode: str = "fixed"
    active: ActiveLookConfig = dataclasses.field(default_factory=ActiveLookConfig)

    def validate(self, prefix: str = "LookAroundConfig") -> None:
        """Raises ValueError naming the first bad field and its value.

        Args:
            prefix: How the message names this config (e.g. ``"look_around"`` in a scenario).
        """
        _check_views(prefix, self.standing_heights_lowered_m, self.head_pitch_offsets_deg)
        settle = self.settle_before_view_s
        if not (math.isfinite(settle) and settle >= 0):
            raise ValueError(
                f"{prefix}.settle_before_view_s must be finite and >= 0, got {settle!r}"
            )
        if self.mode not in LOOK_AROUND_MODES:
            raise ValueError(
                f"{prefix}.mode must be one of {', '.join(LOOK_AROUND_MODES)}, got {self.mode!r}"
            )
        self.active.validate(f"{prefix}.active")


@dataclasses.dataclass(frozen=True)
class Viewpoint:
    """One look-around view: joint targets and where they came from.

    Attributes:
        squat_m: The ``squat`` joint target (m; ``-lowered_m``).
        head_pan_rad: The ``head_pan`` target (+ looks left).
        head_tilt_rad: The ``head_tilt`` target (+ looks down).
        lowered_m: How far the legs are lowered.
        pitch_offset_deg: This view's pitch offset about the aiming pitch.
        clamped: True when a target hit a joint limit (the view then misses its aim).
        base_xy_m: Where the base stands for this view (``base_x``, ``base_y`` targets), or None
            to stay where it is.
        base_shift_m: How far that is shifted sideways from the standing point (along the
            shelf's width).
    """

    squat_m: float
    head_pan_rad: float
    head_tilt_rad: float
    lowered_m: float
    pitch_offset_deg: float
    clamped: bool = False
    base_xy_m: tuple[float, float] | None = None
    base_shift_m: float = 0.0

    def joint_values(self) -> dict[str, float]:
        """Joint name -> target, for ``positions_from_joint_values``."""
        values = {
            SQUAT_JOINT: self.squat_m,
            HEAD_JOINTS[0]: self.head_pan_rad,
            HEAD_JOINTS[1]: self.head_tilt_rad,
        }
        if self.base_xy_m is not None:
            values[BASE_JOINTS[0]], values[BASE_JOINTS[1]] = self.base_xy_m
        return values


def bin_aim_point_W(X_WShelf: RigidTransform, bin_name: str) -> np.ndarray:
    """The point the look-around aims at: the center of the bin's free inside, in world."""
    if bin_name not in BIN_NAMES:
        raise ValueError(f"bin_name {bin_name!r} is not one of {', '.join(BIN_NAMES)}")
    return bin_inner_box_W(bin_name, X_WShelf).X_ShelfBin.translation().copy()


def look_around_viewpoints(
    plant: MultibodyPlant,
    humanoid: ModelInstanceIndex,
    q_standing: np.ndarray,
    X_WShelf: RigidTransform,
    bin_name: str,
    config: LookAroundConfig | None = None,
) -> list[Viewpoint]:
    """Returns the look-around viewpoints into ``bin_name``, heights outer, pitches inner.

    Args:
        plant: A finalized plant holding the humanoid (used on a scratch context).
        humanoid: The humanoid's model instance.
        q_standing: The humanoid's positions at its standing point (base joints, arms); the
            squat and head joints are overwritten per view.
        X_WShelf: The shelf pose estimate (e.g. the ShelfLocalizer's), never the true pose.
        bin_name: ``bin_A`` .. ``bin_L``.
        config: The viewpoints' settings (the paper's 12 by default).

    Raises:
        ValueError: on a bad bin name, config or ``q_standing`` size.
    """
    config = config if config is not None else LookAroundConfig()
    config.validate()
    return _viewpoints_at(plant, humanoid, q_standing, bin_aim_point_W(X_WShelf, bin_name), config)


def checked_q_standing(
    plant: MultibodyPlant, humanoid: ModelInstanceIndex, q_standing: np.ndarray
) -> np.ndarray:
    """``q_standing`` as a float array of the humanoid's positions; ValueError naming its shape
    otherwise."""
    q_standing = np.asarray(q_standing, dtype=float)
    if q_standing.shape != (plant.num_positions(humanoid),):
        raise ValueError(
            f"q_standing must have shape ({plant.num_positions(humanoid)},), got "
            f"{q_standing.shape}"
        )
    return q_standing


def _viewpoints_at(
    plant: MultibodyPlant,
    humanoid: ModelInstanceIndex,
    q_standing: np.ndarray,
    p_WAim: np.ndarray,
    config: LookAroundConfig,
) -> list[Viewpoint]:
    q_standing = checked_q_standing(plant, humanoid, q_standing)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, humanoid, q_standing)
    squat = plant.GetJointByName(SQUAT_JOINT, humanoid)
    pan = plant.GetJointByName(HEAD_JOINTS[0], humanoid)
    tilt = plant.GetJointByName(HEAD_JOINTS[1], humanoid)
    camera_frame = plant.GetFrameByName(CAMERA_FRAME, humanoid)

    viewpoints = []
    for lowered_m in config.standing_heights_lowered_m:
        squat.set_translation(context, -float(lowered_m))
        pan.set_angle(context, 0.0)
        tilt.set_angle(context, 0.0)
        clamped = aim_head(context, camera_frame, pan, tilt, p_WAim, config.head_yaw_toward_bin)
        aim_tilt = tilt.get_angle(context)
        for offset_deg in config.head_pitch_offsets_deg:
            tilt_rad, tilt_clamped = clamp_to_limits(tilt, aim_tilt + np.deg2rad(offset_deg))
            viewpoints.append(
                Viewpoint(
                    squat_m=-float(lowered_m),
                    head_pan_rad=float(pan.get_angle(context)),
                    head_tilt_rad=tilt_rad,
                    lowered_m=float(lowered_m),
                    pitch_offset_deg=float(offset_deg),
                    clamped=clamped or tilt_clamped,
                )
            )
    return viewpoints


def head_angles_toward(
    plant: MultibodyPlant, humanoid: ModelInstanceIndex, q: np.ndarray, p_WAim: np.ndarray
) -> tuple[float, float]:
    """Returns the ``(head_pan, head_tilt)`` that aim the head camera at ``p_WAim`` from the
    humanoid's posture ``q`` (its other joints as they are), clamped to the joints' limits."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, humanoid, np.asarray(q, dtype=float))
    pan = plant.GetJointByName(HEAD_JOINTS[0], humanoid)
    tilt = plant.GetJointByName(HEAD_JOINTS[1], humanoid)
    aim_head(context, plant.GetFrameByName(CAMERA_FRAME, humanoid), pan, tilt,
         np.asarray(p_WAim, dtype=float), use_pan=True)
    return float(pan.get_angle(context)), float(tilt.get_angle(context))


def aim_head(context, camera_frame, pan, tilt, p_WAim: np.ndarray, use_pan: bool) -> bool:
    """Pans/tilts so the optical axis passes through ``p_WAim``; returns whether it clamped.

    The pan and tilt axes sit a few centimeters from the camera, so each fixed-point step on the
    camera's bearing to the point removes nearly all of the remaining angle.
    """
    clamped = False
    for _ in range(_AIM_ITERATIONS):
        X_WC = camera_frame.CalcPoseInWorld(context)
        p_CAim = X_WC.inverse() @ p_WAim
        # Camera +z forward, +x right, +y down: + pan turns the gaze toward image -x, + tilt
        # toward image +y.
        pan_step = -np.arctan2(p_CAim[0], p_CAim[2]) if use_pan else 0.0
        tilt_step = np.arctan2(p_CAim[1], p_CAim[2])
        pan_rad, pan_clamped = clamp_to_limits(pan, pan.get_angle(context) + pan_step)
        tilt_rad, tilt_clamped = clamp_to_limits(tilt, tilt.get_angle(context) + tilt_step)
        pan.set_angle(context, pan_rad)
        tilt.set_angle(context, tilt_rad)
        clamped = pan_clamped or tilt_clamped
        if abs(pan_step) < _AIM_TOLERANCE_RAD and abs(tilt_step) < _AIM_TOLERANCE_RAD:
            break
    return clamped


def clamp_to_limits(joint, value: float) -> tuple[float, bool]:
    """Returns ``value`` clamped to the one-dof ``joint``'s position limits, and whether it was."""
    lower = joint.position_lower_limits()[0]
    upper = joint.position_upper_limits()[0]
    clamped_value = float(np.clip(value, lower, upper))
    return clamped_value, clamped_value != float(value)


@dataclasses.dataclass
class LocalizationViewsConfig:
    """Views that put the shelf's checkerboard in the middle of the image (to localize first).

    Attributes:
        standing_heights_lowered_m: Leg lowering at each height (m, in [0, 0.20]).
        head_pitch_offsets_deg: Pitch offsets (deg, + looks down) about the pitch that centers
            the board. The board sits low on the shelf's base, so the head looks steeply down and
            the robot's own chest then hides the bottom of the image; negative offsets (looking
            less steeply, the board lower in the image) pull the chest out of the frame. The
            defaults were checked by rendering: all 12 views from the default standing point see
            the whole board.
    """

    standing_heights_lowered_m: list[float] = dataclasses.field(
        default_factory=lambda: [0.20, 0.15, 0.10, 0.05]
    )
    head_pitch_offsets_deg: list[float] = dataclasses.field(
        default_factory=lambda: [-12.0, -9.0, -6.0]
    )

    def validate(self, prefix: str = "LocalizationViewsConfig") -> None:
        """Raises ValueError naming the first bad field and its value.

        Args:
            prefix: How the message names this config.
        """
        _check_views(prefix, self.standing_heights_lowered_m, self.head_pitch_offsets_deg)


def checkerboard_aim_point_W(X_WShelf: RigidTransform) -> np.ndarray:
    """The center of the checkerboard's inner-corner grid, in world."""
    return X_WShelf @ checkerboard_corners_Shelf().mean(axis=0)


def localization_viewpoints(
    plant: MultibodyPlant,
    humanoid: ModelInstanceIndex,
    q_standing: np.ndarray,
    X_WShelf_prior: RigidTransform,
    config: LocalizationViewsConfig | None = None,
) -> list[Viewpoint]:
    """Returns views aimed at the checkerboard, heights outer, pitches inner.

    Args:
        plant: A finalized plant holding the humanoid.
        humanoid: The humanoid's model instance.
        q_standing: The humanoid's positions at its standing point.
        X_WShelf_prior: Where the shelf is believed to be before localizing (a nominal layout);
            the board only needs to land inside the image, so centimeters of error are fine.
        config: Heights and pitch offsets.
    """
    config = config if config is not None else LocalizationViewsConfig()
    config.validate()
    look = LookAroundConfig(
        standing_heights_lowered_m=list(config.standing_heights_lowered_m),
        head_pitch_offsets_deg=list(config.head_pitch_offsets_deg),
        head_yaw_toward_bin=True,
    )
    return _viewpoints_at(
        plant, humanoid, q_standing, checkerboard_aim_point_W(X_WShelf_prior), look
    )
