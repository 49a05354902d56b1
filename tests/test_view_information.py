"""The next-best view's information gain (planning/view_information.py) on scripted maps."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from shelfpick.planning.view_information import (
    MapGrid,
    ViewInformationConfig,
    subsampled_rays_C,
    view_gain,
    voxel_information,
)

SIZE_M = np.array([0.40, 0.26, 0.20])  # depth (x, open side at +x), width, height
VOXEL_M = 0.01
NUM_VOXELS = 40 * 26 * 20
FREE = -2.0  # the map's lower clamp (p = 0.12)


def _grid(occupancy=None, target=None, observed=None) -> MapGrid:
    return MapGrid(
        X_WBox=np.eye(4),
        size_m=SIZE_M,
        voxel_size_m=VOXEL_M,
        occupancy_log_odds=np.zeros(NUM_VOXELS) if occupancy is None else occupancy,
        target_log_odds=np.full(NUM_VOXELS, FREE) if target is None else target,
        observed=np.zeros(NUM_VOXELS, bool) if observed is None else observed,
    )


def _camera_in_front(x_m: float = 0.8, yaw_deg: float = 0.0) -> RigidTransform:
    """A camera in front of the box's open side looking into it along -x."""
    # Camera x (image right) along world +y, y (image down) along -z, z (optical axis) along -x;
    # the yaw turns it about world z (negative: toward +y).
    R_looking = RotationMatrix(np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]))
    return RigidTransform(RotationMatrix.MakeZRotation(np.deg2rad(yaw_deg)) @ R_looking,
                          [x_m, 0.0, 0.0])


def _rays(stride_px: int = 8, focal_px: float = 280.0) -> np.ndarray:
    return subsampled_rays_C(320, 240, focal_px, focal_px, 159.5, 119.5, stride_px)


def test_the_test_camera_looks_into_the_box():
    X_WC = _camera_in_front()
    np.testing.assert_allclose(X_WC.rotation().matrix()[:, 2], [-1.0, 0.0, 0.0], atol=1e-12)


def test_a_view_of_known_free_space_scores_zero():
    grid = _grid(
        occupancy=np.full(NUM_VOXELS, FREE), observed=np.ones(NUM_VOXELS, bool)
    )
    info = voxel_information(grid, ViewInformationConfig())
    assert info.total == 0.0
    assert view_gain(info, _camera_in_front(), _rays()) == 0.0


def test_a_view_into_an_unknown_region_scores_more_than_one_into_known_space():
    config = ViewInformationConfig()
    unknown = view_gain(voxel_information(_grid(), config), _camera_in_front(), _rays())
    # The half of the box on the camera's side known free, the far half unknown.
    observed = np.zeros((40, 26, 20), bool)
    observed[20:] = True
    occupancy = np.where(observed, FREE, 0.0).reshape(-1)
    half = view_gain(
        voxel_information(_grid(occupancy, observed=observed.reshape(-1)), config),
        _camera_in_front(), _rays(),
    )
    assert unknown > 0.0
    assert 0.0 < half <= unknown


def test_an_occupied_wall_hides_what_lies_behind_it():
    config = ViewInformationConfig()
    observed = np.zeros((40, 26, 20), bool)
    occupancy = np.zeros((40, 26, 20))
    observed[30:] = True
    occupancy[30:] = FREE
    occupancy[30] = 3.0  # a known item face across the whole bin, 10 cm behind the front
    hidden = _grid(occupancy.reshape(-1).copy(), observed=observed.reshape(-1))
    occupancy[30] = FREE
    open_ = _grid(occupancy.reshape(-1), observed=observed.reshape(-1))
    gain_hidden = view_gain(voxel_information(hidden, config), _camera_in_front(), _rays())
    gain_open = view_gain(voxel_information(open_, config), _camera_in_front(), _rays())
    assert gain_hidden < 0.1 * gain_open


def test_rays_entering_through_a_wall_count_nothing():
    # The camera beside the box looking along +y: every ray would enter through the side wall.
    R = RotationMatrix(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]))
    X_WC = RigidTransform(R, [0.0, -0.8, 0.0])
    np.testing.assert_allclose(X_WC.rotation().matrix()[:, 2], [0.0, 1.0, 0.0], atol=1e-12)
    assert view_gain(voxel_information(_grid(), ViewInformationConfig()), X_WC, _rays()) == 0.0


def test_the_prior_weighs_voxels_near_the_believed_target():
    config = ViewInformationConfig(prior_floor=0.1, prior_sigma_m=0.03)
    # Near the open side, where rays into an unknown bin get to.
    info = voxel_information(_grid(), config, p_WTarget=np.array([0.15, 0.1, 0.0]))
    centers = _grid().centers_W()
    near = np.argmin(np.linalg.norm(centers - [0.15, 0.1, 0.0], axis=1))
    far = np.argmin(np.linalg.norm(centers - [0.15, -0.1, 0.0], axis=1))
    assert info.information[near] > 0.9
    assert info.information[far] == pytest.approx(0.1, abs=1e-3)
    # A narrow camera aimed at the target's side of the bin gains more than one aimed at the
    # other side.
    toward = view_gain(info, _camera_in_front(yaw_deg=-12.0), _rays(focal_px=800.0))
    away = view_gain(info, _camera_in_front(yaw_deg=12.0), _rays(focal_px=800.0))
    assert toward > 1.2 * away


def test_bad_settings_and_shapes_name_the_value():
    with pytest.raises(ValueError, match="unknown_occlusion"):
        ViewInformationConfig(unknown_occlusion=1.0).validate()
    with pytest.raises(ValueError, match="ray_stride_px"):
        ViewInformationConfig(ray_stride_px=0).validate()
    with pytest.raises(ValueError, match="observed must have shape"):
        _grid(observed=np.zeros(5, bool))
    with pytest.raises(ValueError, match="p_WTarget"):
        voxel_information(_grid(), ViewInformationConfig(), p_WTarget=np.array([np.nan, 0, 0]))
