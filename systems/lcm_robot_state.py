"""The humanoid's joint state over LCM: publisher side, receiver side, and the kinematics plant.

Two ``lcmt_drake_signal`` messages carry the state, joint positions and joint velocities by joint
name: doubles, so a replayed pose is the recorded one bit for bit, which the float32 positions of
Drake's ``lcmt_robot_state`` are not. :class:`HumanoidStateToLcm` writes them (the recorder),
:class:`LcmRobotStateReceiver` reads them back into the humanoid's ``[q; v]`` for a plant of the
same humanoid (:func:`make_humanoid_kinematics_plant`), from which
:class:`~shelfpick.systems.camera_kinematics.CameraKinematics` rebuilds ``X_WC`` and ``V_WC``.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from drake import lcmt_drake_signal
from pydrake.common.value import AbstractValue, Value
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Context, DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.lcm import LcmSubscriberSystem

from shelfpick.models import humanoid as humanoid_model

if TYPE_CHECKING:
    from shelfpick.systems.camera_source import CameraSourceConfig


def make_humanoid_kinematics_plant(stance_base_xy_yaw: tuple[float, float, float] = (0, 0, 0)):
    """A plant holding only the humanoid, for rebuilding ``X_WC`` from joint states.

    Its default positions are the nominal posture at the stance (the joints a driver does not
    publish, e.g. the base's, keep these values).

    Returns:
        ``(plant, humanoid)``.
    """
    plant = MultibodyPlant(0.0)
    humanoid = humanoid_model.add_humanoid(plant)
    plant.Finalize()
    plant.SetDefaultPositions(
        humanoid, humanoid_model.nominal_positions(plant, humanoid, stance_base_xy_yaw)
    )
    return plant, humanoid


def joint_state_indices(plant: MultibodyPlant, instance: ModelInstanceIndex):
    """Returns ``[(joint name, index in the instance's q, index in its v)]`` for its 1-dof
    joints, found by probing (robust to how the plant orders positions)."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, instance, np.arange(plant.num_positions(instance), dtype=float))
    plant.SetVelocities(context, instance, np.arange(plant.num_velocities(instance), dtype=float))
    indices = []
    for joint_index in plant.GetJointIndices(instance):
        joint = plant.get_joint(joint_index)
        if joint.num_positions() != 1 or joint.num_velocities() != 1:
            continue
        q_index = int(round(joint.GetOnePosition(context)))
        v_index = int(round(joint.GetOneVelocity(context)))
        indices.append((joint.name(), q_index, v_index))
    return indices


class HumanoidStateToLcm(LeafSystem):
    """The humanoid's ``[q; v]`` as two ``lcmt_drake_signal`` messages (the recorder's side).

    Ports: input ``humanoid_state`` (the instance's ``[q; v]``, e.g. the station's
    ``humanoid_state``); outputs ``robot_state`` (joint positions, ``coord`` = joint names) and
    ``robot_velocity`` (joint velocities), both with ``timestamp`` = the context time in us.
    """

    def __init__(self, plant: MultibodyPlant, instance: ModelInstanceIndex):
        super().__init__()
        self._indices = joint_state_indices(plant, instance)
        size = plant.num_positions(instance) + plant.num_velocities(instance)
        self._num_q = plant.num_positions(instance)
        self._input = self.DeclareVectorInputPort("humanoid_state", size)
        self.DeclareAbstractOutputPort(
            "robot_state", lambda: AbstractValue.Make(lcmt_drake_signal()),
            lambda context, output: output.set_value(self._message(context, velocity=False)),
        )
        self.DeclareAbstractOutputPort(
            "robot_velocity", lambda: AbstractValue.Make(lcmt_drake_signal()),
            lambda context, output: output.set_value(self._message(context, velocity=True)),
        )

    def _message(self, context: Context, velocity: bool) -> lcmt_drake_signal:
        x = self._input.Eval(context)
        message = lcmt_drake_signal()
        # Truncation, as Drake's ImageToLcmImageArrayT stamps its images.
        message.timestamp = int(context.get_time() * 1e6)
        message.dim = len(self._indices)
        message.coord = [name for name, _, _ in self._indices]
        message.val = [
            float(x[self._num_q + v_index] if velocity else x[q_index])
            for _, q_index, v_index in self._indices
        ]
        return message


@dataclasses.dataclass(frozen=True)
class RobotStateStats:
    """What :class:`LcmRobotStateReceiver` made of its messages (last message's report)."""

    unknown_joints: tuple[str, ...] = ()
    last_error: str = ""


class LcmRobotStateReceiver(LeafSystem):
    """Two ``lcmt_drake_signal`` messages (positions, velocities) -> the humanoid's ``[q; v]``.

    Ports: inputs ``robot_state`` and ``robot_velocity``; outputs ``humanoid_state`` (the
    instance's ``[q; v]``: joints absent from the message keep the plant's default positions and
    zero velocity), ``state_time_s`` (1-vector, the position message's timestamp in s, NaN
    before the first), ``robot_state_stats`` (:class:`RobotStateStats`).

    Until the first velocity message arrives ``v`` is NaN, so the velocity gate reads the camera
    as moving and nothing is fused before the robot's state is known.
    """

    def __init__(self, plant: MultibodyPlant, instance: ModelInstanceIndex):
        super().__init__()
        self._by_name = {name: (q, v) for name, q, v in joint_state_indices(plant, instance)}
        self._q_default = plant.GetDefaultPositions(instance)
        self._num_q = plant.num_positions(instance)
        self._num_v = plant.num_velocities(instance)
        self._state_port = self.DeclareAbstractInputPort(
            "robot_state", AbstractValue.Make(lcmt_drake_signal())
        )
        self._velocity_port = self.DeclareAbstractInputPort(
            "robot_velocity", AbstractValue.Make(lcmt_drake_signal())
        )
        self._parsed = self.DeclareCacheEntry(
            "parsed",
            ValueProducer(allocate=lambda: Value[object](None), calc=self._calc_parsed),
            prerequisites_of_calc={self._state_port.ticket(), self._velocity_port.ticket()},
        )
        self.DeclareVectorOutputPort(
            "humanoid_state", self._num_q + self._num_v,
            lambda context, output: output.SetFromVector(self._parsed.Eval(context)[0]),
            prerequisites_of_calc={self._parsed.ticket()},
        )
        self.DeclareVectorOutputPort(
            "state_time_s", 1,
            lambda context, output: output.SetFromVector([self._parsed.Eval(context)[1]]),
            prerequisites_of_calc={self._parsed.ticket()},
        )
        self.DeclareAbstractOutputPort(
            "robot_state_stats", lambda: Value[object](RobotStateStats()),
            lambda context, output: output.set_value(self._parsed.Eval(context)[2]),
            prerequisites_of_calc={self._parsed.ticket()},
        )

    def _apply(self, message: lcmt_drake_signal, target: np.ndarray, use_v: bool, unknown: list):
        names, values = list(message.coord), list(message.val)
        if message.dim != len(names) or len(names) != len(values):
            return f"dim {message.dim} with {len(names)} names and {len(values)} values"
        for name, value in zip(names, values, strict=True):
            if name not in self._by_name:
                unknown.append(name)
                continue
            q_index, v_index = self._by_name[name]
            target[v_index if use_v else q_index] = value
        return ""

    def _calc_parsed(self, context: Context, value) -> None:
        state_message = self._state_port.Eval(context)
        velocity_message = self._velocity_port.Eval(context)
        q = self._q_default.copy()
        v = np.full(self._num_v, np.nan)
        unknown: list[str] = []
        errors = []
        received_state = state_message.dim > 0 or state_message.timestamp != 0
        if received_state:
            errors.append(self._apply(state_message, q, False, unknown))
        if velocity_message.dim > 0 or velocity_message.timestamp != 0:
            v[:] = 0.0
            errors.append(self._apply(velocity_message, v, True, unknown))
        time_s = state_message.timestamp * 1e-6 if received_state else np.nan
        error = "; ".join(e for e in errors if e)
        if error:
            v[:] = np.nan  # a state we cannot read must not let the gate pass
        value.set_value(
            (np.concatenate([q, v]), time_s,
             RobotStateStats(tuple(sorted(set(unknown))), error))
        )



def add_lcm_robot_state(
    builder: DiagramBuilder,
    lcm,
    config: CameraSourceConfig,
    plant: MultibodyPlant,
    instance: ModelInstanceIndex,
) -> LcmRobotStateReceiver:
    """Adds the subscribers of the two joint-state channels and their
    :class:`LcmRobotStateReceiver` (the bus's ``LcmInterfaceSystem`` is the caller's).

    Args:
        builder: The builder.
        lcm: The ``DrakeLcm`` bus.
        config: The source's channels (``state_channel``, ``velocity_channel``).
        plant: The plant the state is for (e.g. :func:`make_humanoid_kinematics_plant`'s).
        instance: The humanoid in it.

    Returns:
        The receiver (named ``lcm_robot_state_receiver``): ``humanoid_state`` is the
        instance's ``[q; v]``.
    """
    receiver = builder.AddNamedSystem(
        "lcm_robot_state_receiver", LcmRobotStateReceiver(plant, instance)
    )
    for name, channel in (("robot_state", config.state_channel),
                          ("robot_velocity", config.velocity_channel)):
        subscriber = builder.AddNamedSystem(
            f"lcm_{name}_subscriber", LcmSubscriberSystem.Make(channel, lcmt_drake_signal, lcm)
        )
        builder.Connect(subscriber.get_output_port(), receiver.GetInputPort(name))
    return receiver


__all__ = [
    "HumanoidStateToLcm",
    "LcmRobotStateReceiver",
    "RobotStateStats",
    "add_lcm_robot_state",
    "joint_state_indices",
    "make_humanoid_kinematics_plant",
]
