"""Tests of the joint trajectories: durations from the limits, rest at the ends, limits kept."""

import numpy as np
import pytest

from shelfpick.planning.trajectories import (
    GripperRamp,
    joint_trajectory,
    sample_trajectory,
    segment_durations_s,
)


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


def test_sampling_holds_the_ends_at_rest_outside_the_trajectory():
    trajectory = joint_trajectory([[0.0], [1.0]], [2.0], start_time_s=1.0, speed_fraction=0.5)
    q, v = sample_trajectory(trajectory, 0.0)
    assert (q[0], v[0]) == (0.0, 0.0)
    q, v = sample_trajectory(trajectory, 10.0)
    assert (q[0], v[0]) == (pytest.approx(1.0), 0.0)
    middle = (trajectory.start_time() + trajectory.end_time()) / 2
    q, v = sample_trajectory(trajectory, middle)
    assert q[0] == pytest.approx(0.5) and v[0] == pytest.approx(1.0, rel=1e-6)
    # A hold (the same posture twice) is at rest throughout.
    hold = joint_trajectory([[0.3], [0.3]], [1.0])
    np.testing.assert_array_equal(sample_trajectory(hold, 0.1)[1], [0.0])


def test_gripper_ramp_moves_linearly_and_restarts_from_where_it_is():
    assert GripperRamp().value(5.0) == pytest.approx(0.10)  # open until told otherwise
    closing = GripperRamp.hold(0.08).toward(1.0, 0.02, 2.0)
    assert closing.value(0.0) == pytest.approx(0.08)
    assert closing.value(2.0) == pytest.approx(0.05)
    assert closing.value(9.0) == pytest.approx(0.02)
    opening = closing.toward(2.0, 0.08, 0.0)  # no duration: at the target at once
    assert opening.value(2.0) == 0.08 and opening.from_m == pytest.approx(0.05)
