"""A life-sized, position-controlled humanoid in the spirit of HRP-2 (1.54 m, 58 kg).

``models/humanoid/humanoid.sdf`` is generated from the tables here (:data:`LINKS`,
:data:`JOINTS`, :data:`FRAMES`) by ``models/generate_models.py``.

Kinematic tree (all link frames are parallel to the ``base`` frame at q = 0, except the palms)::

    world -base_x (prismatic x)-> base_x_link -base_y (prismatic y)-> base_y_link
      -base_yaw (revolute z)-> base (feet + shins, on the floor: z = 0 is the floor)
      -squat (prismatic z, [-0.20, 0] m, 0 = standing tall)-> pelvis (hips + thighs)
      -waist_yaw (z)-> waist_link -waist_pitch (y, + leans forward)-> chest
         -head_pan (z, + looks left)-> neck -head_tilt (y, + looks DOWN)-> head
              frame head_camera_optical (Drake camera convention: +z along the gaze,
              +x right in the image, +y down), 1.43 m above the floor when standing
         -{left,right}_shoulder_pitch (y) -> _shoulder_roll (x) -> _shoulder_yaw (z)
              -> _elbow_pitch (y) -> _wrist_yaw (z) -> _wrist_pitch (y) -> _wrist_roll (x)
              -> {left,right}_palm -{side}_finger_1 (prismatic +y) / _finger_2 (prismatic -y)

The robot faces +x of its ``base``. At q = 0 the arms hang straight down; the shoulder and the
wrist are spherical (three intersecting axes), shoulders 1.25 m high and 0.40 m apart, upper arm
and forearm 0.25 m each, so a tool frame reaches about 0.60 m from its shoulder. Arm joint signs:
negative shoulder/elbow pitch raises the arm/forearm forward; positive shoulder roll moves the
left arm outward (+y) and the right arm inward.

Each hand is a parallel gripper: a palm and two actuated prismatic fingers; a finger's joint value
is its pad's distance from the hand's center plane, 0 (closed, pads touching) .. 0.125 m (open,
0.25 m gap: the knit gloves, the joke book and the plush toys lie 0.20-0.25 m wide along some of
their axes in the bins); at rest the fingers stand 0.10 m out (0.20 m apart). The palm is 0.14 m
wide, so open fingers stand beyond it. The tool frame ``{side}_hand_tool`` sits midway between
the two pads' centers, +z pointing out of the palm along the fingers (the approach direction),
+y along finger_1's opening direction (the closing direction is along y).

Every joint has a PD-controlled actuator (``<drake:controller_gains>``). On a discrete
MultibodyPlant (SAP-family contact approximation, e.g. the default ``lagged``), the model
instance's ``desired_state`` input port takes ``[q_d, v_d]`` for the actuated joints **in actuator
order** (which :func:`actuated_joint_names` returns; it is also the order of :data:`JOINTS`):
size 2 x 26. Left unconnected, the PD controllers are off. The gains hold every joint within
2 mm / 0.5 deg of its target against gravity without any feed-forward. Robot-robot collisions are
filtered entirely.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from shelfpick.models.items import Primitive
from shelfpick.models.parsing import make_parser, package_uri

HUMANOID_URL = package_uri("humanoid/humanoid.sdf")
HUMANOID_MODEL_NAME = "humanoid"

BASE_JOINTS = ("base_x", "base_y", "base_yaw")
SQUAT_JOINT = "squat"
WAIST_JOINTS = ("waist_yaw", "waist_pitch")
HEAD_JOINTS = ("head_pan", "head_tilt")
_ARM_SUFFIXES = (
    "shoulder_pitch",
    "shoulder_roll",
    "shoulder_yaw",
    "elbow_pitch",
    "wrist_yaw",
    "wrist_pitch",
    "wrist_roll",
)
LEFT_ARM_JOINTS: tuple[str, ...] = tuple(f"left_{s}" for s in _ARM_SUFFIXES)
RIGHT_ARM_JOINTS: tuple[str, ...] = tuple(f"right_{s}" for s in _ARM_SUFFIXES)
LEFT_FINGER_JOINTS: tuple[str, str] = ("left_finger_1", "left_finger_2")
RIGHT_FINGER_JOINTS: tuple[str, str] = ("right_finger_1", "right_finger_2")

BASE_BODY = "base"
HEAD_BODY = "head"
LEFT_PALM_BODY = "left_palm"
RIGHT_PALM_BODY = "right_palm"
CAMERA_FRAME = "head_camera_optical"
LEFT_TOOL_FRAME = "left_hand_tool"
RIGHT_TOOL_FRAME = "right_hand_tool"

GRIPPER_OPEN_M = 0.125  # per finger: 0.25 m between the pads (the stroke)
GRIPPER_REST_M = 0.10  # per finger while no grasp commands it (looking around, the idle arm)
GRIPPER_CLOSED_M = 0.0  # pads touching; on an item of width w the PD squeezes with kp w / 2
# The pelvis joint squats down 0.20 m and lifts the torso up 0.15 m (a torso lift, as mobile
# manipulators have): with shoulders at 1.25 m standing, rows D-F (floors at 1.33 m) need the lift.
SQUAT_RANGE_M = (-0.20, 0.15)
FINGER_PAD_MU = 1.2
ROBOT_MU = 0.6

# Geometry numbers (zero configuration, base frame: z up from the floor, x forward).
PELVIS_HEIGHT_M = 0.80
SHOULDER_HEIGHT_M = 1.25
SHOULDER_HALF_WIDTH_M = 0.20
UPPER_ARM_M = 0.25
FOREARM_M = 0.25
PALM_FACE_M = 0.06  # wrist center to the palm face, along the approach axis
FINGER_LENGTH_M = 0.08
FINGER_PAD_THICKNESS_M = 0.012
FINGER_PAD_WIDTH_M = 0.025  # along the palm's x
PALM_SIZE_M = (0.04, 0.14, 0.04)  # the palm box (x, y, z), its far face at PALM_FACE_M
TOOL_OFFSET_M = PALM_FACE_M + FINGER_LENGTH_M / 2  # wrist center to the tool frame

_SILVER = (0.78, 0.79, 0.82)
_BLUE = (0.18, 0.32, 0.66)
_DARK = (0.16, 0.16, 0.18)
_PAD = (0.85, 0.45, 0.12)


def _prim(kind, params, p=(0, 0, 0), rgb=_SILVER, collision=False, rpy=(0, 0, 0)) -> Primitive:
    X = RigidTransform(RollPitchYaw(*rpy), np.asarray(p, dtype=float))
    return Primitive(kind, tuple(float(v) for v in params), X, rgb, True, collision)


@dataclasses.dataclass(frozen=True)
class LinkSpec:
    """One link: name, mass and geometry (in the link frame; the inertia comes from it)."""

    name: str
    mass_kg: float
    geometry: tuple[Primitive, ...]
    mu: float = ROBOT_MU


@dataclasses.dataclass(frozen=True)
class JointSpec:
    """One actuated joint and the pose of its child link in its parent link at q = 0.

    ``axis`` is expressed in the child link (= joint) frame. Effort limits are N or N m,
    velocity limits m/s or rad/s, gains N/m (N m/rad) and N s/m (N m s/rad).
    """

    name: str
    kind: str  # "prismatic" or "revolute"
    parent: str
    child: str
    xyz: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    velocity: float
    effort: float
    kp: float
    kd: float
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class FrameSpec:
    """A frame fixed in a link."""

    name: str
    link: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]


def _arm_links(side: str) -> list[LinkSpec]:
    return [
        LinkSpec(f"{side}_shoulder_pitch_link", 0.8, (_prim("sphere", (0.06,), rgb=_BLUE),)),
        LinkSpec(f"{side}_shoulder_roll_link", 0.8, (_prim("sphere", (0.05,), rgb=_DARK),)),
        LinkSpec(
            f"{side}_upper_arm",
            1.8,
            (_prim("capsule", (0.045, 0.19), (0, 0, -0.125), collision=True),),
        ),
        LinkSpec(
            f"{side}_forearm",
            1.2,
            (
                _prim("sphere", (0.048,), rgb=_DARK),
                _prim("capsule", (0.04, 0.19), (0, 0, -0.125), collision=True),
            ),
        ),
        LinkSpec(f"{side}_wrist_yaw_link", 0.3, (_prim("sphere", (0.035,), rgb=_DARK),)),
        LinkSpec(f"{side}_wrist_pitch_link", 0.3, (_prim("sphere", (0.03,), rgb=_DARK),)),
        # Palm frame: +z out of the palm along the fingers, +y toward finger_1. The palm is
        # narrower than the open fingers' span so the hand fits the side bins' front opening.
        LinkSpec(
            f"{side}_palm",
            0.5,
            (
                _prim("cylinder", (0.03, 0.02), (0, 0, 0.01), _DARK),
                _prim("box", PALM_SIZE_M, (0, 0, PALM_FACE_M - PALM_SIZE_M[2] / 2), _BLUE, True),
            ),
        ),
        LinkSpec(
            f"{side}_finger_1_link",
            0.1,
            (
                _prim(
                    "box",
                    (FINGER_PAD_WIDTH_M, FINGER_PAD_THICKNESS_M, FINGER_LENGTH_M),
                    (0, FINGER_PAD_THICKNESS_M / 2, FINGER_LENGTH_M / 2),
                    _PAD,
                    True,
                ),
            ),
            FINGER_PAD_MU,
        ),
        LinkSpec(
            f"{side}_finger_2_link",
            0.1,
            (
                _prim(
                    "box",
                    (FINGER_PAD_WIDTH_M, FINGER_PAD_THICKNESS_M, FINGER_LENGTH_M),
                    (0, -FINGER_PAD_THICKNESS_M / 2, FINGER_LENGTH_M / 2),
                    _PAD,
                    True,
                ),
            ),
            FINGER_PAD_MU,
        ),
    ]


def _arm_joints(side: str) -> list[JointSpec]:
    sign = 1.0 if side == "left" else -1.0
    roll_out, roll_in = 1.7, 0.35
    roll_limits = (-roll_in, roll_out) if side == "left" else (-roll_out, roll_in)
    chest_to_shoulder_z = SHOULDER_HEIGHT_M - (PELVIS_HEIGHT_M + 0.12 + 0.04)
    j = f"{side}_"
    return [
        JointSpec(f"{j}shoulder_pitch", "revolute", "chest", f"{j}shoulder_pitch_link",
                  (0, sign * SHOULDER_HALF_WIDTH_M, chest_to_shoulder_z), (0, 1, 0),
                  -3.1, 1.0, 2.5, 300.0, 1.0e4, 150.0),
        JointSpec(f"{j}shoulder_roll", "revolute", f"{j}shoulder_pitch_link",
                  f"{j}shoulder_roll_link", (0, 0, 0), (1, 0, 0),
                  *roll_limits, 2.5, 300.0, 1.0e4, 150.0),
        JointSpec(f"{j}shoulder_yaw", "revolute", f"{j}shoulder_roll_link", f"{j}upper_arm",
                  (0, 0, 0), (0, 0, 1), -1.7, 1.7, 3.0, 150.0, 5.0e3, 50.0),
        JointSpec(f"{j}elbow_pitch", "revolute", f"{j}upper_arm", f"{j}forearm",
                  (0, 0, -UPPER_ARM_M), (0, 1, 0), -2.5, 0.0, 3.0, 150.0, 5.0e3, 50.0),
        JointSpec(f"{j}wrist_yaw", "revolute", f"{j}forearm", f"{j}wrist_yaw_link",
                  (0, 0, -FOREARM_M), (0, 0, 1), -2.9, 2.9, 4.0, 60.0, 1.0e3, 8.0),
        JointSpec(f"{j}wrist_pitch", "revolute", f"{j}wrist_yaw_link", f"{j}wrist_pitch_link",
                  (0, 0, 0), (0, 1, 0), -1.7, 1.7, 4.0, 60.0, 1.0e3, 8.0),
        # The palm is turned over (roll pi) so its +z points out of the hand.
        JointSpec(f"{j}wrist_roll", "revolute", f"{j}wrist_pitch_link", f"{j}palm",
                  (0, 0, 0), (1, 0, 0), -1.7, 1.7, 4.0, 60.0, 1.0e3, 8.0, rpy=(np.pi, 0, 0)),
        JointSpec(f"{j}finger_1", "prismatic", f"{j}palm", f"{j}finger_1_link",
                  (0, 0, PALM_FACE_M), (0, 1, 0), 0.0, GRIPPER_OPEN_M, 0.2, 150.0, 2.0e3, 30.0),
        JointSpec(f"{j}finger_2", "prismatic", f"{j}palm", f"{j}finger_2_link",
                  (0, 0, PALM_FACE_M), (0, -1, 0), 0.0, GRIPPER_OPEN_M, 0.2, 150.0, 2.0e3, 30.0),
    ]  # fmt: skip


def _leg_pair(kind_z: float, length: float, radius: float, rgb) -> tuple[Primitive, ...]:
    return tuple(_prim("capsule", (radius, length), (0, y, kind_z), rgb) for y in (-0.09, 0.09))


LINKS: tuple[LinkSpec, ...] = (
    LinkSpec("base_x_link", 0.1, (_prim("sphere", (0.01,)),)),
    LinkSpec("base_y_link", 0.1, (_prim("sphere", (0.01,)),)),
    LinkSpec(
        BASE_BODY,
        12.0,
        (
            _prim("box", (0.24, 0.12, 0.05), (0.03, 0.10, 0.025), _DARK),
            _prim("box", (0.24, 0.12, 0.05), (0.03, -0.10, 0.025), _DARK),
            *_leg_pair(0.27, 0.30, 0.055, _SILVER),
        ),
    ),
    LinkSpec(
        "pelvis",
        14.0,
        (
            _prim("box", (0.20, 0.28, 0.14), (0, 0, 0.05), _BLUE),
            *_leg_pair(-0.19, 0.26, 0.065, _SILVER),
        ),
    ),
    LinkSpec("waist_link", 1.0, (_prim("cylinder", (0.09, 0.06), (0, 0, 0.01), _DARK),)),
    LinkSpec(
        "chest",
        15.0,
        (
            _prim("box", (0.22, 0.30, 0.38), (0, 0, 0.19), _SILVER, True),
            _prim("box", (0.02, 0.20, 0.16), (0.115, 0, 0.22), _BLUE),
        ),
    ),
    LinkSpec("neck", 0.5, (_prim("cylinder", (0.04, 0.06), (0, 0, 0.03), _DARK),)),
    LinkSpec(
        HEAD_BODY,
        3.5,
        (
            _prim("box", (0.17, 0.16, 0.16), (0, 0, 0.06), _SILVER, True),
            _prim("box", (0.01, 0.13, 0.045), (0.082, 0, 0.03), _DARK),
        ),
    ),
    *_arm_links("left"),
    *_arm_links("right"),
)

JOINTS: tuple[JointSpec, ...] = (
    JointSpec("base_x", "prismatic", "world", "base_x_link", (0, 0, 0), (1, 0, 0),
              -10.0, 10.0, 1.0, 5.0e3, 2.0e5, 7.0e3),
    JointSpec("base_y", "prismatic", "base_x_link", "base_y_link", (0, 0, 0), (0, 1, 0),
              -10.0, 10.0, 1.0, 5.0e3, 2.0e5, 7.0e3),
    JointSpec("base_yaw", "revolute", "base_y_link", BASE_BODY, (0, 0, 0), (0, 0, 1),
              -2 * np.pi, 2 * np.pi, 1.0, 2.0e3, 2.0e4, 6.0e2),
    JointSpec(SQUAT_JOINT, "prismatic", BASE_BODY, "pelvis", (0, 0, PELVIS_HEIGHT_M), (0, 0, 1),
              *SQUAT_RANGE_M, 0.2, 2.0e4, 1.0e6, 1.4e4),
    JointSpec("waist_yaw", "revolute", "pelvis", "waist_link", (0, 0, 0.12), (0, 0, 1),
              -1.0, 1.0, 1.0, 1.0e3, 2.0e4, 4.0e2),
    JointSpec("waist_pitch", "revolute", "waist_link", "chest", (0, 0, 0.04), (0, 1, 0),
              -0.1, 0.8, 1.0, 2.0e3, 5.0e4, 8.0e2),
    JointSpec("head_pan", "revolute", "chest", "neck", (0, 0, 0.38), (0, 0, 1),
              -1.0, 1.0, 2.0, 100.0, 1.0e3, 15.0),
    JointSpec("head_tilt", "revolute", "neck", HEAD_BODY, (0, 0, 0.06), (0, 1, 0),
              -0.5, 1.0, 2.0, 100.0, 1.0e3, 15.0),
    *_arm_joints("left"),
    *_arm_joints("right"),
)  # fmt: skip

FRAMES: tuple[FrameSpec, ...] = (
    FrameSpec(CAMERA_FRAME, HEAD_BODY, (0.09, 0.0, 0.03), (-np.pi / 2, 0.0, -np.pi / 2)),
    FrameSpec(LEFT_TOOL_FRAME, LEFT_PALM_BODY, (0.0, 0.0, TOOL_OFFSET_M), (0.0, 0.0, 0.0)),
    FrameSpec(RIGHT_TOOL_FRAME, RIGHT_PALM_BODY, (0.0, 0.0, TOOL_OFFSET_M), (0.0, 0.0, 0.0)),
)

# Standing, arms down at the sides slightly out from the thighs, head straight, grippers open.
NOMINAL_JOINT_VALUES: dict[str, float] = {
    "left_shoulder_roll": 0.12,
    "right_shoulder_roll": -0.12,
    "left_elbow_pitch": -0.15,
    "right_elbow_pitch": -0.15,
    **{name: GRIPPER_REST_M for name in LEFT_FINGER_JOINTS + RIGHT_FINGER_JOINTS},
}


def add_humanoid(plant: MultibodyPlant) -> ModelInstanceIndex:
    """Parses the humanoid into ``plant`` (its base joints attach it to the world)."""
    (instance,) = make_parser(plant).AddModels(url=HUMANOID_URL)
    return instance


def actuated_joint_names(plant: MultibodyPlant, instance: ModelInstanceIndex) -> list[str]:
    """Returns the joint names in actuator order: the order of the ``desired_state`` port."""
    return [
        plant.get_joint_actuator(index).joint().name()
        for index in plant.GetJointActuatorIndices(instance)
    ]


def positions_from_joint_values(
    plant: MultibodyPlant,
    instance: ModelInstanceIndex,
    joint_values: Mapping[str, float],
    q_instance: np.ndarray | None = None,
) -> np.ndarray:
    """Returns the instance's position vector with the named joints set.

    Args:
        plant: A finalized plant holding the humanoid.
        instance: The humanoid's model instance.
        joint_values: Joint name -> position (m or rad).
        q_instance: Starting positions (defaults to the plant's default positions).

    Raises:
        ValueError: naming an unknown joint or a value outside the joint's limits.
    """
    q_full = plant.GetDefaultPositions()
    if q_instance is not None:
        plant.SetPositionsInArray(instance, np.asarray(q_instance, dtype=float), q_full)
    for name, value in joint_values.items():
        if not plant.HasJointNamed(name, instance):
            raise ValueError(f"joint {name!r} is not a joint of the humanoid")
        joint = plant.GetJointByName(name, instance)
        lower, upper = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        if not lower - 1e-9 <= value <= upper + 1e-9:
            raise ValueError(f"{name} = {value!r} is outside its limits [{lower}, {upper}]")
        q_full[joint.position_start()] = value
    return plant.GetPositionsFromArray(instance, q_full)


def nominal_positions(
    plant: MultibodyPlant,
    instance: ModelInstanceIndex,
    base_xy_yaw: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Returns q for the instance: standing at ``(x, y, yaw)``, arms down at the sides (out of
    the camera's view), head straight, grippers open. Needs a finalized plant."""
    values = dict(NOMINAL_JOINT_VALUES)
    values.update(zip(BASE_JOINTS, (float(v) for v in base_xy_yaw), strict=True))
    return positions_from_joint_values(plant, instance, values)


def actuated_position_indices(plant: MultibodyPlant, instance: ModelInstanceIndex) -> np.ndarray:
    """Returns, per actuator of ``instance`` in actuator order, the index of its joint's position
    in the instance's q (so ``q_instance[indices]`` is the ``desired_state`` port's ``q_d``)."""
    full_index = plant.GetPositionsFromArray(
        instance, np.arange(plant.num_positions(), dtype=float)
    )
    instance_index = {int(f): k for k, f in enumerate(full_index)}
    return np.array(
        [
            instance_index[plant.get_joint_actuator(index).joint().position_start()]
            for index in plant.GetJointActuatorIndices(instance)
        ],
        dtype=int,
    )


def desired_state_from_positions(
    plant: MultibodyPlant, instance: ModelInstanceIndex, q_instance: np.ndarray
) -> np.ndarray:
    """Returns the ``desired_state`` port vector ``[q_d, v_d = 0]`` (actuator order) for q."""
    q_desired = np.asarray(q_instance, dtype=float)[actuated_position_indices(plant, instance)]
    return np.concatenate([q_desired, np.zeros(len(q_desired))])


def joint_pose_in_parent(joint: JointSpec) -> RigidTransform:
    """Returns X_ParentChild of a joint's child link at q = 0."""
    return RigidTransform(RotationMatrix(RollPitchYaw(*joint.rpy)), np.asarray(joint.xyz, float))
