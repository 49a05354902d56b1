"""The active look-around's planning: candidate views, the next-best view, the stopping rule."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

from shelfpick.models import humanoid as humanoid_model
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.active_look_config import ActiveLookConfig
from shelfpick.planning.look_around import LookAroundConfig
from shelfpick.planning.next_best_view import (
    CONVERGED,
    NO_INFORMATION,
    VIEW_BUDGET,
    ViewChoice,
    candidate_views,
    choose_next_view,
    stop_reason,
)
from shelfpick.planning.trajectories import velocity_limits_of
from shelfpick.planning.view_information import MapGrid, subsampled_rays_C, voxel_information

X_WSHELF = RigidTransform(RollPitchYaw(0.0, 0.0, np.deg2rad(-3.0)), [-0.02, 0.04, 0.0])
BIN = "bin_H"
VOXEL_M = 0.01


@pytest.fixture(scope="module")
def robot():
    plant = MultibodyPlant(0.0)
    humanoid = humanoid_model.add_humanoid(plant)
    plant.Finalize()
    q_standing = humanoid_model.nominal_positions(plant, humanoid, (1.15, 0.0, np.pi))
    return plant, humanoid, q_standing


def _bin_grid(observed_free_fraction: float = 0.0) -> MapGrid:
    """A map over bin_H: never observed, or its front part (toward the opening) known free."""
    box = bin_inner_box_W(BIN, X_WSHELF)
    shape = tuple(int(n) for n in np.ceil(np.asarray(box.size_m) / VOXEL_M - 1e-6))
    observed = np.zeros(shape, bool)
    front_layers = int(round(observed_free_fraction * shape[0]))
    if front_layers:
        observed[shape[0] - front_layers:] = True
    occupancy = np.where(observed, -2.0, 0.0)
    return MapGrid(
        X_WBox=box.X_ShelfBin.GetAsMatrix4(), size_m=np.asarray(box.size_m),
        voxel_size_m=VOXEL_M, occupancy_log_odds=occupancy.reshape(-1),
        target_log_odds=np.full(observed.size, -2.0), observed=observed.reshape(-1),
    )


def _rays():
    return subsampled_rays_C(320, 240, 280.0, 280.0, 159.5, 119.5, 16)


def test_candidates_span_shifts_heights_and_pitches_and_aim_at_the_point(robot):
    plant, humanoid, q_standing = robot
    config = ActiveLookConfig()
    p_WAim = bin_inner_box_W(BIN, X_WSHELF).X_ShelfBin.translation()
    candidates = candidate_views(plant, humanoid, q_standing, X_WSHELF, p_WAim, config)
    assert len(candidates) == (
        len(config.base_shifts_m) * len(config.squat_m) * len(config.head_pitch_offsets_deg)
    )
    sideways_W = X_WSHELF.rotation().matrix()[:, 1]
    base_xy = np.array([q_standing[0], q_standing[1]])
    for candidate in candidates:
        view = candidate.viewpoint
        shift = np.asarray(view.base_xy_m) - base_xy
        np.testing.assert_allclose(shift, view.base_shift_m * sideways_W[:2], atol=1e-12)
        if view.pitch_offset_deg == 0.0 and not view.clamped:
            p_CAim = candidate.X_WC.inverse() @ p_WAim
            assert np.hypot(p_CAim[0], p_CAim[1]) < 1e-6 * p_CAim[2]
        # The posture sets the viewpoint's joints.
        q = humanoid_model.positions_from_joint_values(
            plant, humanoid, view.joint_values(), q_standing
        )
        np.testing.assert_allclose(q, candidate.q, atol=1e-12)


def test_the_next_view_is_the_most_informative_one_not_yet_taken(robot):
    plant, humanoid, q_standing = robot
    config = ActiveLookConfig(motion_cost_per_s=0.0)
    p_WAim = bin_inner_box_W(BIN, X_WSHELF).X_ShelfBin.translation()
    candidates = candidate_views(plant, humanoid, q_standing, X_WSHELF, p_WAim, config)
    info = voxel_information(_bin_grid(), config.information)
    limits = velocity_limits_of(plant, humanoid)
    choice = choose_next_view(info, candidates, q_standing, limits, 0.4, _rays(), config)
    assert choice is not None and choice.gain > 0
    assert choice.num_candidates == len(candidates)
    assert choice.score == pytest.approx(1.0)
    assert choice.remaining_fraction == pytest.approx(1.0)  # the map knows nothing yet
    # That view taken, it is not offered again.
    again = choose_next_view(info, candidates, q_standing, limits, 0.4, _rays(), config,
                             taken_X_WC=(candidates[choice.index].X_WC,))
    assert again.index != choice.index
    assert again.num_candidates < len(candidates)


def test_a_known_map_offers_less_to_gain(robot):
    plant, humanoid, q_standing = robot
    config = ActiveLookConfig()
    p_WAim = bin_inner_box_W(BIN, X_WSHELF).X_ShelfBin.translation()
    candidates = candidate_views(plant, humanoid, q_standing, X_WSHELF, p_WAim, config)
    limits = velocity_limits_of(plant, humanoid)
    unknown = choose_next_view(voxel_information(_bin_grid(), config.information), candidates,
                               q_standing, limits, 0.4, _rays(), config)
    half = choose_next_view(voxel_information(_bin_grid(0.5), config.information), candidates,
                            q_standing, limits, 0.4, _rays(), config)
    known = choose_next_view(voxel_information(_bin_grid(1.0), config.information), candidates,
                             q_standing, limits, 0.4, _rays(), config)
    assert unknown.gain > half.gain > 0.0
    assert known.gain == 0.0
    assert stop_reason(1, [None], known, config) == NO_INFORMATION


def test_the_motion_cost_prefers_a_near_view_of_equal_gain(robot):
    plant, humanoid, q_standing = robot
    p_WAim = bin_inner_box_W(BIN, X_WSHELF).X_ShelfBin.translation()
    config = ActiveLookConfig(base_shifts_m=[0.0], squat_m=[-0.15, 0.10])
    candidates = candidate_views(plant, humanoid, q_standing, X_WSHELF, p_WAim, config)
    limits = velocity_limits_of(plant, humanoid)
    info = voxel_information(_bin_grid(), config.information)
    q_low = candidates[0].q  # standing at the lowest height already
    # Once the target is seen, motion costs; while searching for it, it does not.
    seen = choose_next_view(info, candidates, q_low, limits, 0.4, _rays(),
                            dataclasses.replace(config, motion_cost_per_s=10.0), p_WAim,
                            taken_X_WC=(candidates[0].X_WC,))
    assert candidates[seen.index].viewpoint.squat_m == -0.15
    assert seen.move_s < 1.0
    searching = choose_next_view(info, candidates, q_low, limits, 0.4, _rays(),
                                 dataclasses.replace(config, motion_cost_per_s=10.0,
                                                     search_motion_cost_per_s=0.0),
                                 taken_X_WC=(candidates[0].X_WC,))
    assert searching.score == pytest.approx(1.0)  # the best gain, whatever the motion


def _choice(gain: float) -> ViewChoice:
    return ViewChoice(index=0, gain=gain, score=1.0, move_s=0.5, remaining_fraction=0.5,
                      num_candidates=10)


def test_the_look_around_stops_when_the_target_settles_and_little_is_left():
    config = ActiveLookConfig(max_views=5, min_views=3, converged_shift_m=0.005,
                              min_gain_fraction=0.5)
    still = [np.array([0.3, 0.0, 1.1])] * 3
    moving = [np.array([0.3, 0.0, 1.1]), np.array([0.3, 0.0, 1.1]), np.array([0.32, 0.0, 1.1])]
    assert stop_reason(3, still, _choice(40.0), config, reference_gain=100.0) == CONVERGED
    assert stop_reason(3, moving, _choice(40.0), config, reference_gain=100.0) == ""
    assert stop_reason(3, still, _choice(60.0), config, reference_gain=100.0) == ""
    assert stop_reason(2, still[:2], _choice(40.0), config, reference_gain=100.0) == ""
    assert stop_reason(3, [None, None, None], _choice(40.0), config) == ""  # never seen
    assert stop_reason(5, still + still[:2], _choice(90.0), config, 100.0) == VIEW_BUDGET
    assert stop_reason(3, still, None, config, 100.0) == NO_INFORMATION


def test_the_scenario_block_loads_and_bad_values_are_named():
    loaded = yaml_load_typed(
        schema=LookAroundConfig,
        data="mode: active\nactive:\n  max_views: 4\n  information:\n    ray_stride_px: 8\n",
    )
    assert loaded.mode == "active" and loaded.active.max_views == 4
    assert loaded.active.information.ray_stride_px == 8
    loaded.validate("look_around")
    with pytest.raises(ValueError, match="look_around.mode must be one of fixed, active"):
        LookAroundConfig(mode="greedy").validate("look_around")
    with pytest.raises(ValueError, match=r"look_around.active.squat_m\[0\]"):
        LookAroundConfig(active=ActiveLookConfig(squat_m=[0.5])).validate("look_around")
    with pytest.raises(ValueError, match="min_views"):
        ActiveLookConfig(min_views=7, max_views=6).validate()
    with pytest.raises(ValueError, match="look_around.active.information.unknown_occlusion"):
        LookAroundConfig(
            active=ActiveLookConfig(information=dataclasses.replace(
                ActiveLookConfig().information, unknown_occlusion=-0.1))
        ).validate("look_around")
