"""Look-around viewpoints: 12 views, the middle pitch aims at the bin center, offsets 15 deg."""

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

from shelfpick.models import humanoid as humanoid_model
from shelfpick.models.shelf import add_shelf, bin_inner_box_W, checkerboard_corners_Shelf
from shelfpick.planning.look_around import (
    LocalizationViewsConfig,
    LookAroundConfig,
    localization_viewpoints,
    look_around_viewpoints,
)

X_WSHELF = RigidTransform(RollPitchYaw(0.0, 0.0, np.deg2rad(-3.0)), [-0.02, 0.04, 0.0])


@pytest.fixture(scope="module")
def robot():
    plant = MultibodyPlant(0.0)
    add_shelf(plant, X_WSHELF)
    humanoid = humanoid_model.add_humanoid(plant)
    plant.Finalize()
    q_standing = humanoid_model.nominal_positions(plant, humanoid, (1.15, 0.0, np.pi))
    return plant, humanoid, q_standing


def _camera_pose(plant, humanoid, q_standing, viewpoint):
    context = plant.CreateDefaultContext()
    q = humanoid_model.positions_from_joint_values(
        plant, humanoid, viewpoint.joint_values(), q_standing
    )
    plant.SetPositions(context, humanoid, q)
    return plant.GetFrameByName(humanoid_model.CAMERA_FRAME, humanoid).CalcPoseInWorld(context)


def test_paper_views_twelve_in_order_aimed_at_the_bin(robot):
    plant, humanoid, q_standing = robot
    views = look_around_viewpoints(plant, humanoid, q_standing, X_WSHELF, "bin_G")
    assert len(views) == 12
    assert [v.lowered_m for v in views] == [0.15] * 3 + [0.10] * 3 + [0.05] * 3 + [0.0] * 3
    assert [v.pitch_offset_deg for v in views] == [-15.0, 0.0, 15.0] * 4
    assert all(v.squat_m == -v.lowered_m for v in views)
    assert not any(v.clamped for v in views)
    p_WBin = bin_inner_box_W("bin_G", X_WSHELF).X_ShelfBin.translation()
    for index in range(0, 12, 3):
        low, middle, high = views[index : index + 3]
        # Same height, same pan; tilts exactly 15 deg apart.
        assert low.head_pan_rad == middle.head_pan_rad == high.head_pan_rad
        assert np.rad2deg(middle.head_tilt_rad - low.head_tilt_rad) == pytest.approx(15.0)
        assert np.rad2deg(high.head_tilt_rad - middle.head_tilt_rad) == pytest.approx(15.0)
        # The middle view's optical axis (+z) passes through the bin's center.
        X_WC = _camera_pose(plant, humanoid, q_standing, middle)
        p_CBin = X_WC.inverse() @ p_WBin
        assert np.hypot(p_CBin[0], p_CBin[1]) < 1e-6 * p_CBin[2]
        assert p_CBin[2] > 0.5
    # bin_G is on the robot's left (world -y while it faces -x): the head pans left (+).
    assert views[0].head_pan_rad > 0.2
    # Lower standing height: the camera is lower, so it looks down less at the same bin.
    assert views[1].head_tilt_rad < views[10].head_tilt_rad


def test_middle_bin_is_straight_ahead_and_yaw_can_be_off(robot):
    plant, humanoid, q_standing = robot
    views = look_around_viewpoints(
        plant, humanoid, q_standing, X_WSHELF, "bin_K",
        LookAroundConfig(standing_heights_lowered_m=[0.0], head_pitch_offsets_deg=[0.0],
                         head_yaw_toward_bin=False),
    )
    assert len(views) == 1 and views[0].head_pan_rad == 0.0
    aimed = look_around_viewpoints(plant, humanoid, q_standing, X_WSHELF, "bin_K")
    # Shelf center is 4 cm to the robot's right of its base (world +y is its right): |pan| small.
    assert abs(aimed[0].head_pan_rad) < np.deg2rad(5.0)


def test_localization_views_center_the_checkerboard(robot):
    plant, humanoid, q_standing = robot
    views = localization_viewpoints(plant, humanoid, q_standing, X_WSHELF)
    assert len(views) == 12
    p_WBoard = X_WSHELF @ checkerboard_corners_Shelf().mean(axis=0)
    # Centered left-right; a negative (upward) pitch offset puts the board below the image
    # center by about the offset (the camera also moves a little as the head tilts).
    for viewpoint in views:
        X_WC = _camera_pose(plant, humanoid, q_standing, viewpoint)
        p_C = X_WC.inverse() @ p_WBoard
        assert abs(p_C[0]) < 1e-6
        elevation_deg = np.rad2deg(np.arctan2(p_C[1], p_C[2]))
        assert elevation_deg == pytest.approx(-viewpoint.pitch_offset_deg, abs=1.5)


def test_bad_config_and_bin_raise(robot):
    plant, humanoid, q_standing = robot
    with pytest.raises(ValueError, match="bin_M"):
        look_around_viewpoints(plant, humanoid, q_standing, X_WSHELF, "bin_M")
    with pytest.raises(
        ValueError, match=r"standing_heights_lowered_m\[0\] must be in \[0, 0.2\] m, got 0.3"
    ):
        look_around_viewpoints(
            plant, humanoid, q_standing, X_WSHELF, "bin_H",
            LookAroundConfig(standing_heights_lowered_m=[0.3]),
        )
    with pytest.raises(ValueError, match="q_standing"):
        look_around_viewpoints(plant, humanoid, q_standing[:3], X_WSHELF, "bin_H")


def test_the_scenario_block_loads_typed_with_the_settle_time():
    config = yaml_load_typed(
        schema=LookAroundConfig,
        data="""
standing_heights_lowered_m: [0.1, 0.0]
head_pitch_offsets_deg: [-10.0, 10.0]
head_yaw_toward_bin: false
settle_before_view_s: 0.5
""",
    )
    assert config == LookAroundConfig([0.1, 0.0], [-10.0, 10.0], False, 0.5)
    assert yaml_load_typed(schema=LookAroundConfig, data="{}") == LookAroundConfig()
    with pytest.raises(RuntimeError, match="settle_s"):
        yaml_load_typed(schema=LookAroundConfig, data="settle_s: 1.0")


def test_validate_names_the_field_the_index_and_the_value():
    def message(config, prefix):
        with pytest.raises(ValueError) as info:
            config.validate(prefix)
        return str(info.value)

    assert message(LookAroundConfig(standing_heights_lowered_m=[0.1, 0.3]), "look_around") == (
        "look_around.standing_heights_lowered_m[1] must be in [0, 0.2] m, got 0.3"
    )
    assert message(LookAroundConfig(head_pitch_offsets_deg=[0.0, -61.0]), "look_around") == (
        "look_around.head_pitch_offsets_deg[1] must be finite and within +-60 deg, got -61.0"
    )
    assert "look_around.standing_heights_lowered_m must not be empty, got []" in message(
        LookAroundConfig(standing_heights_lowered_m=[]), "look_around"
    )
    assert "LookAroundConfig.settle_before_view_s must be finite and >= 0, got nan" in message(
        LookAroundConfig(settle_before_view_s=float("nan")), "LookAroundConfig"
    )
    assert message(LocalizationViewsConfig(standing_heights_lowered_m=[-0.01]), "views") == (
        "views.standing_heights_lowered_m[0] must be in [0, 0.2] m, got -0.01"
    )
    LookAroundConfig().validate()
    LocalizationViewsConfig().validate()
