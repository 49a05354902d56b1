"""IK seeds of the reach: the arm raised forward, and the base stepped behind the target."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from shelfpick.models.humanoid import BASE_JOINTS

if TYPE_CHECKING:  # reach imports these seeds; the model type is only an annotation here
    from shelfpick.planning.reach import PlanningModel

_SHOULDER_HALF_WIDTH_M = 0.20

# Arm raised forward, elbow bent, palm facing inward: an IK seed in front of the chest.
_FORWARD_ARM_SEED = {
    "shoulder_pitch": -1.3,
    "shoulder_roll": 0.0,
    "shoulder_yaw": 0.0,
    "elbow_pitch": -0.5,
    "wrist_yaw": 0.0,
    "wrist_pitch": 0.2,
    "wrist_roll": 0.0,
}


def forward_arm_seed(model: PlanningModel, q_current: np.ndarray, arm: str) -> np.ndarray:
    """Returns ``q_current`` with ``arm`` raised forward in front of the chest (an IK seed)."""
    q = np.array(q_current, dtype=float)
    sign = 1.0 if arm == "left" else -1.0
    for suffix, value in _FORWARD_ARM_SEED.items():
        if suffix in ("shoulder_roll", "shoulder_yaw", "wrist_yaw", "wrist_roll"):
            value = sign * value
        q[model.joint_index(f"{arm}_{suffix}")] = value
    return q


def aligned_arm_seed(
    model: PlanningModel,
    q_current: np.ndarray,
    arm: str,
    p_WTarget: np.ndarray,
    reach_m: float = 0.5,
    max_step_m: float | None = None,
) -> np.ndarray:
    """Returns an IK seed with the base stepped so that ``arm``'s shoulder stands ``reach_m``
    straight behind the target (along the robot's heading) and the arm raised forward.

    Reaching straight ahead keeps the upper arm clear of a bin's side walls, which a diagonal
    reach from where the robot stands would hit; the solver does not find that step by itself.
    """
    q = forward_arm_seed(model, q_current, arm)
    x_index, y_index, yaw_index = (model.joint_index(name) for name in BASE_JOINTS)
    yaw = q[yaw_index]
    forward_W = np.array([np.cos(yaw), np.sin(yaw)])
    left_W = np.array([-np.sin(yaw), np.cos(yaw)])
    side = 1.0 if arm == "left" else -1.0
    p_xy = np.asarray(p_WTarget, dtype=float)[:2] - reach_m * forward_W
    p_xy -= side * _SHOULDER_HALF_WIDTH_M * left_W
    if max_step_m is not None:
        step = p_xy - q[[x_index, y_index]]
        length = np.linalg.norm(step)
        if length > max_step_m:
            p_xy = q[[x_index, y_index]] + step * (max_step_m / length)
    q[x_index], q[y_index] = p_xy
    return q
