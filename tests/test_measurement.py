"""Tests of the ground-truth measurement: solids, IU, centroid error, single view, success."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.math import SpatialVelocity

from shelfpick.perception.camera_model import CameraIntrinsics, SceneBox, look_at, render_boxes
from shelfpick.perception.label_map import LabelMapConfig
from shelfpick.perception.voxel_grid import VoxelGrid
from shelfpick.scenarios import measurement
from shelfpick.scenarios.measurement import (
    TargetTruth,
    TruthVoxels,
    measure_map_segment,
    measure_segment,
    points_inside_item,
    single_view_map,
    target_pixel_count,
)
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import load_scenario

SCENARIOS = Path(__file__).parents[1] / "scenarios"


def test_box_item_solid_is_its_box_in_its_pose():
    # crayola_24_ct is a 0.10 x 0.075 x 0.035 box; turned 90 deg about z its long side is along y.
    X = RigidTransform(RollPitchYaw(0, 0, np.pi / 2), [1.0, 2.0, 3.0])
    points = np.array([[1.0, 2.0, 3.0], [1.0, 2.049, 3.0], [1.0, 2.051, 3.0], [1.04, 2.0, 3.0]])
    inside = points_inside_item("crayola_24_ct", X, points)
    np.testing.assert_array_equal(inside, [True, True, False, False])


def test_cup_solid_includes_its_hollow():
    # The pencil cup: a revolved shell r = 0.055 along body x; its solid encloses the inside.
    inside = points_inside_item(
        "rolodex_jumbo_pencil_cup", RigidTransform(), [[0.0, 0.0, 0.0], [0.0, 0.05, 0.0]]
    )
    assert inside.all()
    assert not points_inside_item("rolodex_jumbo_pencil_cup", RigidTransform(), [[0, 0.06, 0]])[0]
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        points_inside_item("crayola_24_ct", RigidTransform(), np.zeros(3))


def grid_and_truth():
    # A 10 cm cube of 1 cm voxels around the origin; the truth: crayola, 10 x 7.5 x 3.5 cm, at
    # the origin -> its box covers the voxel centers with |x| < 5, |y| < 3.75, |z| < 1.75 cm:
    # 10 x 8 x 4 = 320 voxels (centers at +-0.5, +-1.5, ... cm).
    grid = VoxelGrid(RigidTransform().GetAsMatrix4(), [0.1, 0.1, 0.1], 0.01)
    truth = TargetTruth(
        X_WItem=RigidTransform(),
        box_size_m=np.array([0.10, 0.075, 0.035]),
        p_WCenter=np.zeros(3),
        item_name="crayola_24_ct",
    )
    centers = grid.centers_W().reshape(-1, 3)
    in_box = np.all(np.abs(centers) < [0.05, 0.0375, 0.0175], axis=1).reshape(grid.shape)
    return grid, truth, in_box


def test_perfect_segment_scores_one_and_half_a_segment_scores_a_half():
    grid, truth, in_box = grid_and_truth()
    assert in_box.sum() == 320
    perfect = measure_segment(grid, in_box, [0.0, 0.0, 0.0], truth)
    assert perfect.box_iou == pytest.approx(1.0)
    assert perfect.volume_iou == pytest.approx(1.0)  # a box item's solid is its box
    assert perfect.centroid_error_m == pytest.approx(0.0)
    front_half = in_box.copy()
    front_half[:5] = False  # x < 0 removed: 160 of 320 voxels
    half = measure_segment(grid, front_half, [0.025, 0.0, 0.0], truth)
    assert half.box_iou == pytest.approx(0.5)
    assert half.centroid_error_m == pytest.approx(0.025)
    empty = measure_segment(grid, np.zeros_like(in_box), None, truth)
    assert np.isnan(empty.box_iou) and empty.as_dict()["box_iou"] is None


def test_truth_voxels_are_reused_while_the_item_rests_and_redone_when_it_moves():
    grid, truth, in_box = grid_and_truth()
    voxels = TruthVoxels()
    box, solid = voxels.get(grid, truth)
    np.testing.assert_array_equal(box, in_box)
    np.testing.assert_array_equal(solid, in_box)
    resting = dataclasses.replace(truth, X_WItem=RigidTransform([2e-5, 0.0, 0.0]))
    assert voxels.get(grid, resting)[1] is solid  # moved far less than a voxel: reused
    moved = dataclasses.replace(truth, X_WItem=RigidTransform([0.01, 0.0, 0.0]))
    box_moved, solid_moved = voxels.get(grid, moved)
    assert box_moved.sum() == 288 and not box_moved[0].any()  # 1 cm on: the -x layer is out
    np.testing.assert_array_equal(solid_moved, box_moved)
    # Measures with the reused voxels are those of a fresh voxelization.
    assert measure_segment(grid, in_box, [0.01, 0, 0], moved, voxels) == measure_segment(
        grid, in_box, [0.01, 0, 0], moved
    )


def _single_view_of_a_box():
    """A crayola-sized box (label 2) on the floor of a 30 cm box grid, seen once from the front
    and above; the truth and the map of that one frame."""
    grid = VoxelGrid(RigidTransform([0.0, 0.0, 0.15]).GetAsMatrix4(), [0.3, 0.3, 0.3], 0.005)
    X_WItem = RigidTransform([0.0, 0.0, 0.0175])
    truth = TargetTruth(X_WItem=X_WItem, box_size_m=np.array([0.10, 0.075, 0.035]),
                        p_WCenter=X_WItem.translation(), item_name="crayola_24_ct")
    floor = SceneBox(RigidTransform([0.0, 0.0, -0.005]), np.array([0.3, 0.3, 0.01]), 0)
    item = SceneBox(X_WItem, truth.box_size_m, 2)
    intrinsics = CameraIntrinsics.from_fov_y(80, 60, np.deg2rad(45.0))
    X_WC = look_at([0.5, 0.0, 0.35], [0.0, 0.0, 0.02])
    frame = render_boxes([floor, item], intrinsics, X_WC, num_labels=4,
                         true_label_probability=0.9)
    view_map = single_view_map(grid, LabelMapConfig(num_labels=4), 2, frame.depth,
                               frame.probabilities, intrinsics, RigidTransform(X_WC))
    return view_map, truth, frame


def test_single_view_map_goes_through_the_same_segment_completed_and_shell_only():
    view_map, truth, frame = _single_view_of_a_box()
    assert view_map.frames_integrated == 1
    shell = measure_map_segment(view_map, 2, False, truth)
    completed = measure_map_segment(view_map, 2, True, truth)
    # One view sees the front and top faces only; the completion fills the solid under them.
    assert 0.0 < shell.box_iou < completed.box_iou
    assert completed.centroid_error_m < shell.centroid_error_m
    assert target_pixel_count(frame.probabilities, 2) > 50
    assert target_pixel_count(frame.probabilities, 3) == 0
    empty = measure_map_segment(view_map, 3, True, truth)
    assert empty.as_dict() == {"box_iou": None, "volume_iou": None, "centroid_error_m": None}


def test_the_fitted_model_is_reported_with_its_errors_from_the_truth():
    # The crayola box (catalog label 7) seen once from the front and above: the fit fills the
    # hidden back from the catalog's size, where the shell's centroid stays on the seen faces.
    grid = VoxelGrid(RigidTransform([0.0, 0.0, 0.15]).GetAsMatrix4(), [0.3, 0.3, 0.3], 0.005)
    X_WItem = RigidTransform(RollPitchYaw(0, 0, np.deg2rad(20)), [0.01, -0.02, 0.0175])
    truth = TargetTruth(X_WItem=X_WItem, box_size_m=np.array([0.10, 0.075, 0.035]),
                        p_WCenter=X_WItem.translation(), item_name="crayola_24_ct")
    floor = SceneBox(RigidTransform([0.0, 0.0, -0.005]), np.array([0.3, 0.3, 0.01]), 0)
    intrinsics = CameraIntrinsics.from_fov_y(160, 120, np.deg2rad(45.0))
    X_WC = look_at([0.5, 0.0, 0.35], [0.0, 0.0, 0.02])
    frame = render_boxes([floor, SceneBox(X_WItem, truth.box_size_m, 7)], intrinsics, X_WC,
                         num_labels=40, true_label_probability=0.9)
    view_map = single_view_map(grid, LabelMapConfig(), 7, frame.depth, frame.probabilities,
                               intrinsics, RigidTransform(X_WC))
    fit = measurement.measure_model_fit(view_map, truth)
    assert fit["ok"] and fit["shape"] == "box", fit
    assert fit["position_error_m"] < 0.008
    assert fit["orientation_error_deg"] < 10.0
    np.testing.assert_allclose(np.asarray(fit["X_WModel"])[:3, 3], X_WItem.translation(),
                               atol=0.008)
    shell = measure_map_segment(view_map, 7, False, truth)
    assert fit["position_error_m"] < shell.centroid_error_m
    # A map without the target: a refused fit with its reason, not an exception.
    refused = measurement.measure_model_fit(view_map, dataclasses.replace(
        truth, item_name="dove_beauty_bar"))
    assert refused["ok"] is False and refused["reason"]


@pytest.fixture(scope="module")
def station_and_context():
    scenario = load_scenario(SCENARIOS / "paper_dumbbell.yaml")
    scenario.camera.width, scenario.camera.height = 16, 12
    station = make_station(scenario)
    return station, station.diagram.CreateDefaultContext(), scenario


def test_pick_outcome_reads_the_target_in_the_tote_and_items_off_the_shelf(station_and_context):
    station, context, scenario = station_and_context
    plant, plant_context = station.plant, station.plant_context(context)
    target = station.item_instance_name(scenario.target.item, scenario.target.bin)

    def outcome_now(*before):
        return measurement.pick_outcome(
            station, plant_context, target, scenario.ordered_place, *before
        )

    outcome = outcome_now()
    assert not outcome.success and not outcome.target_in_tote and outcome.items_left_shelf == []
    target_body = station.item_body(target)
    plant.SetFreeBodyPose(plant_context, target_body, RigidTransform([1.0, -0.6, 0.745]))
    outcome = outcome_now()
    assert outcome.success and outcome.target_in_tote and outcome.target_at_rest
    other = next(name for name in station.items if name != target)
    plant.SetFreeBodyPose(plant_context, station.item_body(other), RigidTransform([0.8, 0, 0.05]))
    outcome = outcome_now()
    assert not outcome.success and outcome.items_left_shelf == [other]
    truth = measurement.target_truth(station, plant_context, target)
    np.testing.assert_allclose(truth.p_WCenter, [1.0, -0.6, 0.745])
    np.testing.assert_allclose(truth.box_size_m, [0.155, 0.075, 0.065])


def test_a_target_spinning_in_place_counts_as_at_rest(station_and_context):
    station, _, scenario = station_and_context
    context = station.diagram.CreateDefaultContext()
    plant, plant_context = station.plant, station.plant_context(context)
    target = station.item_instance_name(scenario.target.item, scenario.target.bin)

    def outcome_now(*before):
        return measurement.pick_outcome(
            station, plant_context, target, scenario.ordered_place, *before
        )

    target_body = station.item_body(target)
    plant.SetFreeBodyPose(plant_context, target_body, RigidTransform([1.0, -0.6, 0.745]))
    # Spinning about its vertical axis 2 cm off its origin: the origin moves at 0.1 m/s.
    plant.SetFreeBodySpatialVelocity(
        plant_context, target_body, SpatialVelocity([0, 0, 5.0], [0.1, 0, 0])
    )
    assert not outcome_now().target_at_rest
    stayed = outcome_now([1.0, -0.6, 0.747])
    assert stayed.target_at_rest and stayed.success
    moved = outcome_now([1.0, -0.61, 0.745])
    assert not moved.target_at_rest
