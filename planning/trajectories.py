"""Smooth, limit-respecting joint-space trajectories between postures.

A trajectory through postures ``q_0 .. q_n`` is a cubic spline with continuous first and second
derivatives (``PiecewisePolynomial.CubicWithContinuousSecondDerivatives``) and zero velocity at both
ends. Each segment gets a duration from the joint velocity limits: a rest-to-rest cubic peaks at
1.5 times its mean speed, so a segment moving joint i by ``dq_i`` takes at least
``1.5 |dq_i| / (fraction v_max_i)``. Through several waypoints the spline's velocities can
overshoot that estimate, so the whole trajectory is stretched in time until the sampled
velocities respect the limits.

A gripper's opening command is a :class:`GripperRamp`: linear from one opening to another.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from shelfpick.models.humanoid import GRIPPER_REST_M

_REST_TO_REST_PEAK_FACTOR = 1.5
_CHECK_SAMPLES_PER_SEGMENT = 40
_MAX_STRETCHES = 20


def _check_waypoints(q_waypoints) -> np.ndarray:
    Q = np.asarray(q_waypoints, dtype=float)
    if Q.ndim != 2 or Q.shape[0] < 2:
        raise ValueError(
            f"q_waypoints must be a (num_waypoints >= 2, num_positions) array, got shape {Q.shape}"
        )
    if not np.all(np.isfinite(Q)):
        raise ValueError("q_waypoints must be finite")
    return Q


def segment_durations_s(
    q_waypoints: np.ndarray,
    velocity_limits: np.ndarray,
    speed_fraction: float = 0.5,
    min_segment_s: float = 0.2,
) -> np.ndarray:
    """Returns each segment's duration for a rest-to-rest cubic within the velocity limits.

    Args:
        q_waypoints: (n + 1, m) postures.
        velocity_limits: (m,) positive joint speed limits (m/s or rad/s).
        speed_fraction: Use at most this fraction of each limit, in (0, 1].
        min_segment_s: No segment is shorter.

    Raises:
        ValueError: for bad shapes, non-positive limits or a fraction outside (0, 1].
    """
    Q = _check_waypoints(q_waypoints)
    limits = np.asarray(velocity_limits, dtype=float)
    if limits.shape != (Q.shape[1],):
        raise ValueError(f"velocity_limits must have shape ({Q.shape[1]},), got {limits.shape}")
    if not np.all(limits > 0):
        raise ValueError(f"velocity_limits must be > 0, got {limits.tolist()}")
    if not 0 < speed_fraction <= 1:
        raise ValueError(f"speed_fraction must be in (0, 1], got {speed_fraction!r}")
    if min_segment_s <= 0:
        raise ValueError(f"min_segment_s must be > 0, got {min_segment_s!r}")
    steps = np.abs(np.diff(Q, axis=0))
    durations = _REST_TO_REST_PEAK_FACTOR * np.max(steps / (speed_fraction * limits), axis=1)
    return np.maximum(durations, min_segment_s)


def joint_trajectory(
    q_waypoints: np.ndarray,
    velocity_limits: np.ndarray,
    start_time_s: float = 0.0,
    speed_fraction: float = 0.5,
    min_segment_s: float = 0.2,
) -> PiecewisePolynomial:
    """Returns a smooth trajectory through the postures, at rest at both ends.

    Args:
        q_waypoints: (n + 1, m) postures, visited in order.
        velocity_limits: (m,) joint speed limits.
        start_time_s: The time of the first posture.
        speed_fraction: The fraction of the limits the trajectory may use.
        min_segment_s: Shortest segment.

    Returns:
        A PiecewisePolynomial with m rows; ``value(t)`` is the posture at t.

    Raises:
        ValueError: as :func:`segment_durations_s`.
    """
    Q = _check_waypoints(q_waypoints)
    durations = segment_durations_s(Q, velocity_limits, speed_fraction, min_segment_s)
    limits = np.asarray(velocity_limits, dtype=float)
    zero = np.zeros((Q.shape[1], 1))
    for _ in range(_MAX_STRETCHES):
        times = start_time_s + np.concatenate([[0.0], np.cumsum(durations)])
        trajectory = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            times, Q.T, zero, zero
        )
        peak_ratio = _peak_speed_ratio(trajectory, limits * speed_fraction, len(durations))
        if peak_ratio <= 1.0 + 1e-9:
            return trajectory
        durations = durations * peak_ratio * 1.02
    return trajectory


def hold_trajectory(q: np.ndarray, start_time_s: float = 0.0) -> PiecewisePolynomial:
    """Returns a trajectory that stays at ``q`` forever (a zero-order hold)."""
    q = np.asarray(q, dtype=float).reshape(-1, 1)
    return PiecewisePolynomial(q)


def sample_trajectory(
    trajectory: PiecewisePolynomial, t: float
) -> tuple[np.ndarray, np.ndarray]:
    """Returns the posture and velocity at ``t``: held at the ends outside the trajectory's time
    span (velocity zero there, and for a trajectory of zero duration)."""
    t_clamped = min(max(t, trajectory.start_time()), trajectory.end_time())
    q = trajectory.value(t_clamped)[:, 0].copy()
    if trajectory.start_time() <= t <= trajectory.end_time() and (
        trajectory.end_time() > trajectory.start_time()
    ):
        v = trajectory.EvalDerivative(t_clamped, 1)[:, 0].copy()
    else:
        v = np.zeros_like(q)
    return q, v


@dataclasses.dataclass(frozen=True)
class GripperRamp:
    """A per-finger opening command moving linearly from ``from_m`` to ``to_m``.

    Attributes:
        from_m: The opening at ``start_s``.
        to_m: The opening from ``start_s + duration_s`` on.
        start_s: When the ramp begins.
        duration_s: How long it takes; 0 holds ``to_m``.
    """

    from_m: float = GRIPPER_REST_M
    to_m: float = GRIPPER_REST_M
    start_s: float = 0.0
    duration_s: float = 0.0

    def value(self, t: float) -> float:
        """Returns the command at ``t``."""
        if self.duration_s <= 0:
            return self.to_m
        s = np.clip((t - self.start_s) / self.duration_s, 0.0, 1.0)
        return float((1 - s) * self.from_m + s * self.to_m)

    def toward(self, t: float, target_m: float, duration_s: float) -> GripperRamp:
        """Returns the ramp from this one's value at ``t`` to ``target_m`` over ``duration_s``."""
        return GripperRamp(self.value(t), float(target_m), t, float(duration_s))

    @staticmethod
    def hold(opening_m: float) -> GripperRamp:
        """Returns a command that stays at ``opening_m``."""
        return GripperRamp(opening_m, opening_m, 0.0, 0.0)


def _peak_speed_ratio(trajectory: PiecewisePolynomial, limits: np.ndarray, num_segments) -> float:
    derivative = trajectory.derivative(1)
    times = np.linspace(
        trajectory.start_time(),
        trajectory.end_time(),
        _CHECK_SAMPLES_PER_SEGMENT * num_segments + 1,
    )
    speeds = np.abs(np.column_stack([derivative.value(t)[:, 0] for t in times]))
    return float(np.max(speeds / limits[:, None]))


def velocity_limits_of(plant, instance) -> np.ndarray:
    """Returns the instance's joint velocity upper limits (instance position order)."""
    return np.asarray(plant.GetVelocityUpperLimits(), dtype=float)[
        _instance_velocity_indices(plant, instance)
    ]


def _instance_velocity_indices(plant, instance) -> np.ndarray:
    marker = np.arange(plant.num_velocities(), dtype=float)
    return plant.GetVelocitiesFromArray(instance, marker).astype(int)
