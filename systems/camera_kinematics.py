"""The camera's pose and velocity from a plant's state: the one camera-kinematics system.

Every camera source gives perception ``X_WC`` and ``V_WC``; when they are not measured they are
computed from the robot's state with :class:`CameraKinematics`: the simulated pick from the
station plant's full state, the LCM driver and the log replay from the humanoid's joint state
received over LCM (with a plant of the same humanoid, ``lcm_robot_state``).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, ModelInstanceIndex
from pydrake.systems.framework import BasicVector, Context, LeafSystem


class CameraKinematics(LeafSystem):
    """``X_WC`` and ``V_WC`` of a camera frame from a plant state ``[q; v]``.

    Ports: input ``state``: the whole plant's ``[q; v]`` (e.g. a station's ``plant_state``), or,
    with ``model_instance``, that instance's ``[q; v]`` (e.g. a station's ``humanoid_state`` or
    an :class:`~shelfpick.systems.lcm_robot_state.LcmRobotStateReceiver`'s; the other instances
    keep the plant's default state). Outputs ``X_WC`` (RigidTransform: the camera body's pose
    times the sensor's fixed pose in it, the product the station hands its ``RgbdSensor``, so
    the two agree bit for bit) and ``V_WC`` (6-vector ``[w_WC (rad/s); v_WC (m/s)]``, Drake's
    SpatialVelocity order, of ``camera_frame``, measured and expressed in world).

    A velocity that is not finite (a receiver that has no velocity message yet, or could not
    read one) makes ``V_WC`` NaN, so the velocity gate reads the camera as moving; ``X_WC``
    still follows the positions.

    Args:
        plant: A finalized plant (a scratch context of it is kept for the kinematics).
        camera_frame: The camera frame in ``plant`` (the humanoid's ``head_camera_optical``).
        model_instance: When given, ``state`` is this instance's ``[q; v]`` only.
        X_CameraSensor: The sensor's extra offset in ``camera_frame`` (a ``CameraConfig``'s
            ``X_PB``; identity by default). It moves ``X_WC`` only: ``V_WC`` is the frame's.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        camera_frame: Frame,
        model_instance: ModelInstanceIndex | None = None,
        X_CameraSensor: RigidTransform | None = None,
    ):
        super().__init__()
        self._plant = plant
        self._frame = camera_frame
        self._instance = model_instance
        offset = X_CameraSensor if X_CameraSensor is not None else RigidTransform()
        self._X_BodySensor = camera_frame.GetFixedPoseInBodyFrame() @ offset
        self._plant_context = plant.CreateDefaultContext()
        if model_instance is None:
            self._num_q, num_v = plant.num_positions(), plant.num_velocities()
        else:
            self._num_q = plant.num_positions(model_instance)
            num_v = plant.num_velocities(model_instance)
        self._input = self.DeclareVectorInputPort("state", self._num_q + num_v)
        self.DeclareAbstractOutputPort(
            "X_WC", lambda: AbstractValue.Make(RigidTransform()), self._calc_X_WC
        )
        self.DeclareVectorOutputPort("V_WC", 6, self._calc_V_WC)

    def _set(self, context: Context) -> bool:
        """Sets the scratch context from the input; returns whether the velocities are known."""
        x = np.asarray(self._input.Eval(context))
        velocities = x[self._num_q:]
        known = bool(np.all(np.isfinite(velocities)))
        if not known:
            x = np.concatenate([x[: self._num_q], np.nan_to_num(velocities, nan=0.0)])
        if self._instance is None:
            self._plant.SetPositionsAndVelocities(self._plant_context, x)
        else:
            self._plant.SetPositionsAndVelocities(self._plant_context, self._instance, x)
        return known

    def _calc_X_WC(self, context: Context, output) -> None:
        self._set(context)
        X_WB = self._plant.EvalBodyPoseInWorld(self._plant_context, self._frame.body())
        output.set_value(X_WB @ self._X_BodySensor)

    def _calc_V_WC(self, context: Context, output: BasicVector) -> None:
        known = self._set(context)
        V_WC = self._frame.CalcSpatialVelocityInWorld(self._plant_context).get_coeffs()
        output.SetFromVector(V_WC if known else np.full(6, np.nan))


__all__ = ["CameraKinematics"]
