"""Tests of the joint trajectories: durations from the limits, rest at the ends, limits kept."""

import numpy as np
import pytest

from shelfpick.planning.trajectories import joint_trajectory, segment_durations_s


def sampled_speeds(trajectory, num=400):
    derivative = trajectory.derivative(1)
    times = np.linspace(trajectory.start_time(), trajectory.end_time(), num)
    return np.abs(np.column_stack([derivative.value(t)[:, 0] for t in times]))


def test_rest_to_rest_duration_is_one_and_a_half_times_distance_over_speed():
    # Joint 0 moves 1 rad at half of 2 rad/s: a rest-to-rest cubic peaks at 1.5 x the mean.
    durations = segment_durations_s([[0.0, 0.0], [1.0, 0.1]], [2.0, 2.0], speed_fraction=0.5)
    np.testing.assert_allclose(durations, [1.5])
    # A tiny move still takes the minimum segment time.
    np.testing.assert_allclose(
        segment_durations_s([[0.0], [1e-6]], [1.0], min_segment_s=0.3), [0.3]
    )


def test_single_segment_starts_and_ends_at_rest_and_peaks_at_the_limit_fraction():
    trajectory = joint_trajectory([[0.0, 0.0], [1.0, -0.5]], [2.0, 2.0], start_time_s=3.0)
    assert trajectory.start_time() == pytest.approx(3.0)
    assert trajectory.end_time() == pytest.approx(4.5)
    np.testing.assert_allclose(trajectory.value(3.0)[:, 0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(trajectory.value(4.5)[:, 0], [1.0, -0.5], atol=1e-12)
    velocity = trajectory.derivative(1)
    np.testing.assert_allclose(velocity.value(3.0)[:, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(velocity.value(4.5)[:, 0], 0.0, atol=1e-9)
    # The cubic's peak speed at mid-time is 1.5 x 1 rad / 1.5 s = 1 rad/s = 0.5 x 2 rad/s.
    assert sampled_speeds(trajectory).max() == pytest.approx(1.0, rel=1e-3)


def test_many_waypoints_pass_through_each_posture_within_the_limits_smoothly():
    waypoints = np.array([[0.0, 0.0], [0.5, 1.0], [0.6, -1.0], [0.0, 0.0]])
    limits = np.array([1.0, 3.0])
    trajectory = joint_trajectory(waypoints, limits, speed_fraction=0.5)
    breaks = trajectory.get_segment_times()
    for t, q in zip(breaks, waypoints, strict=True):
        np.testing.assert_allclose(trajectory.value(t)[:, 0], q, atol=1e-9)
    speeds = sampled_speeds(trajectory, 2000)
    assert np.all(speeds <= 0.5 * limits[:, None] * (1 + 1e-6))
    # Continuous velocity and acceleration at the interior breaks.
    for order in (1, 2):
        derivative = trajectory.derivative(order)
        for t in breaks[1:-1]:
            np.testing.assert_allclose(
                derivative.value(t - 1e-7)[:, 0], derivative.value(t + 1e-7)[:, 0], atol=1e-3
            )


def test_bad_input_is_reported_with_the_value():
    with pytest.raises(ValueError, match="num_waypoints >= 2"):
        joint_trajectory([[0.0, 1.0]], [1.0, 1.0])
    with pytest.raises(ValueError, match="velocity_limits must be > 0"):
        joint_trajectory([[0.0], [1.0]], [0.0])
    with pytest.raises(ValueError, match=r"velocity_limits must have shape \(2,\)"):
        joint_trajectory([[0.0, 0.0], [1.0, 1.0]], [1.0])
    with pytest.raises(ValueError, match="speed_fraction"):
        joint_trajectory([[0.0], [1.0]], [1.0], speed_fraction=1.5)
    with pytest.raises(ValueError, match="finite"):
        joint_trajectory([[0.0], [np.nan]], [1.0])
