"""Bad input fails clearly, and no run loses its results (issue 8).

One test per bad input of the issue. Those whose natural home is another module's test file are
tested there and listed here, so the list is complete in one place:

* malformed or contradictory scenario files: ``test_schema.py`` (unknown keys, wrong types,
  unknown items and bins, the target not in its bin, too many items, poses outside the bin, bad
  faults) and :func:`test_contradictory_scenarios_name_both_fields` here; the CLI prints them
  as one line without a traceback: ``test_cli.py::test_bad_scenario_exits_2_with_one_line...``;
* missing, corrupt or mismatched checkpoints: ``test_segmenter.py::
  test_missing_corrupt_and_wrong_checkpoints_name_the_file`` and ``test_pick_runner.py::
  test_missing_fcn_checkpoint_is_an_error_not_an_oracle_fallback``, and on the command line
  :func:`test_a_corrupt_checkpoint_on_the_command_line_is_one_line_without_traceback` here;
* RGB and depth of different sizes: :func:`test_rgb_and_depth_of_different_sizes_are_skipped_
  by_name` here (the probabilities follow the RGB image), and ``test_map_integrator.py::
  test_bad_input_is_named``;
* depth with NaN, inf, zeros or negative values: ``test_map_integrator.py::
  test_no_return_changes_nothing`` (each value) and :func:`test_invalid_depth_values_are_no_
  returns_in_the_fused_map` here;
* probabilities of wrong shape or not normalized: :func:`test_unnormalized_probabilities_are_
  refused_by_name` here, ``test_label_map_fusion.py::test_no_clip_box_and_bad_input_are_
  skipped_with_reasons`` (wrong number of labels), ``test_fcn_segmenter.py::
  test_bad_predictor_and_wrong_shapes_raise``;
* invalid intrinsics: ``test_camera_model.py::test_intrinsics_validation_names_the_bad_field``
  and ``test_shelf_localizer.py::test_bad_constructor_arguments_raise``;
* checkerboard not visible (retry the other views, then ``shelf_not_found``):
  ``test_picking_controller.py::test_no_shelf_estimate_after_the_localization_views_is_shelf_
  not_found``;
* target never seen (``target_not_found`` after the look-around): ``test_picking_controller.py::
  test_look_around_visits_every_view_and_captures_each_once``;
* IK infeasible: :func:`test_target_out_of_reach_is_reach_infeasible` here (the controller) and
  ``test_reach.py::test_a_point_far_outside_the_workspace_is_reach_infeasible`` (the planner);
* the item slips out of the hand (the robot's finger joints, retry once, then ``dropped``):
  ``test_picking_controller.py::test_fingers_closing_while_carrying_is_dropped`` and the two
  tests after it;
* a crash inside the run: :func:`test_a_crash_inside_the_run_is_a_result_with_its_outputs` here.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F

from shelfpick.models.humanoid import add_humanoid, nominal_positions
from shelfpick.models.scene_config import OrderedPlace
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.perception.camera_model import CameraIntrinsics, look_at
from shelfpick.perception.input_checks import check_probability_image
from shelfpick.perception.label_map import LabelMapConfig
from shelfpick.planning.reach import REACH_INFEASIBLE
from shelfpick.scenarios import pick_runner
from shelfpick.scenarios.cli import main
from shelfpick.scenarios.schema import (
    ScenarioError,
    default_scenario_path,
    load_scenario,
    load_scenario_text,
)
from shelfpick.systems.label_map_fusion import LabelMapFusion, LabelMapFusionConfig
from shelfpick.systems.picking_controller import (
    PickingController,
    PickingControllerConfig,
    PickMode,
)

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
INTRINSICS = CameraIntrinsics.from_fov_y(40, 30, np.deg2rad(45.0))
CLIP_BOX = bin_inner_box_W("bin_H", RigidTransform())


# ---- scenarios -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("  z_near: 0.2", "  z_near: 3.5", "camera.z_near 3.5 must be < camera.z_far 3.0"),
        (
            "  wall_thickness_m: 0.01",
            "  wall_thickness_m: 0.2",
            "ordered_place.wall_thickness_m 0.2 leaves no room inside a tote of size",
        ),
        ("  p_min: 0.12", "  p_min: 0.6", "map.p_min must be < 0.5, got 0.6"),
    ],
)
def test_contradictory_scenarios_name_both_fields(old, new, message):
    text = default_scenario_path().read_text()
    assert old in text
    with pytest.raises(ScenarioError) as info:
        load_scenario_text(text.replace(old, new, 1), source="contradictory.yaml")
    assert str(info.value).startswith("contradictory.yaml: ")
    assert message in str(info.value)


# ---- images --------------------------------------------------------------------------------------


def fusion_with(depth: np.ndarray, probabilities: np.ndarray):
    fusion = LabelMapFusion(
        INTRINSICS, LabelMapFusionConfig(dwell_s=0.0), LabelMapConfig(voxel_size_m=0.01),
        period_s=0.1,
    )
    context = fusion.CreateDefaultContext()
    image = ImageDepth32F(depth.shape[1], depth.shape[0])
    image.mutable_data[:, :, 0] = depth
    fusion.GetInputPort("depth_image").FixValue(context, image)
    fusion.GetInputPort("probabilities").FixValue(context, probabilities)
    p_WBin = CLIP_BOX.X_ShelfBin.translation()
    fusion.GetInputPort("X_WC").FixValue(
        context, RigidTransform(look_at(p_WBin + [0.5, 0.0, 0.0], p_WBin))
    )
    fusion.GetInputPort("V_WC").FixValue(context, np.zeros(6))
    fusion.GetInputPort("clip_box").FixValue(context, CLIP_BOX)
    Simulator(fusion, context).AdvanceTo(0.05)
    return fusion, context, fusion.GetOutputPort("fusion_stats").Eval(context)


def uniform_probabilities(height, width, labels=40):
    return np.full((height, width, labels), 1.0 / labels, np.float32)


def test_rgb_and_depth_of_different_sizes_are_skipped_by_name():
    # The probabilities come from a 40 x 30 RGB image, the depth is 20 x 15.
    depth = np.full((15, 20), 0.5, np.float32)
    fusion, context, stats = fusion_with(depth, uniform_probabilities(30, 40))
    assert stats.frames_fused == 0 and stats.last_decision == "bad_input"
    assert "(30, 40)" in stats.last_error and "(15, 20)" in stats.last_error
    assert fusion.GetOutputPort("map").Eval(context) is None


def test_invalid_depth_values_are_no_returns_in_the_fused_map():
    depth = np.full((30, 40), 0.5, np.float32)  # the bin's center, 0.5 m ahead
    depth[:, :10], depth[:, 10:20], depth[:, 20:30], depth[:, 30:] = np.nan, np.inf, 0.0, -1.0
    fusion, context, stats = fusion_with(depth, uniform_probabilities(30, 40))
    assert stats.frames_fused == 1 and stats.last_error == ""
    label_map = fusion.GetOutputPort("map").Eval(context)
    assert not label_map.hit_count.any() and not label_map.log_odds.any()


def test_unnormalized_probabilities_are_refused_by_name():
    depth = np.full((30, 40), 0.5, np.float32)
    logits = uniform_probabilities(30, 40) * 3.0  # rows sum to 3
    _, _, stats = fusion_with(depth, logits)
    assert stats.frames_fused == 0 and stats.last_decision == "bad_input"
    assert "not normalized" in stats.last_error and "sum to 3" in stats.last_error
    good = uniform_probabilities(2, 3, 4)
    assert check_probability_image(good) is not None
    negative = good.copy()
    negative[0, 0] = [-0.5, 0.5, 0.5, 0.5]
    with pytest.raises(ValueError, match=r"in \[0, 1\], got the range \[-0.5"):
        check_probability_image(negative)
    nan = good.copy()
    nan[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"not finite at pixel \(row 1, col 2\)"):
        check_probability_image(nan)
    with pytest.raises(ValueError, match=r"\(H, W, N\) with N >= 2 labels, got shape \(2, 3\)"):
        check_probability_image(good[:, :, 0])
    with pytest.raises(ValueError, match="has 4 labels, the map expects 40"):
        check_probability_image(good, num_labels=40)


# ---- the controller ------------------------------------------------------------------------------


def test_target_out_of_reach_is_reach_infeasible():
    plant = MultibodyPlant(0.0)
    humanoid = add_humanoid(plant)
    plant.Finalize()
    controller = PickingController(
        PickingControllerConfig(localize_shelf=False), target_bin="bin_I",
        ordered_place=OrderedPlace(), look_around=None, plant=plant,
    )
    simulator = Simulator(controller)
    context = simulator.get_mutable_context()
    # The shelf (estimate) 2.5 m behind where the robot stands: the target is out of reach.
    X_WShelf = RigidTransform([-2.5, 0.0, 0.0])
    box = bin_inner_box_W("bin_I", X_WShelf)
    centroid = box.X_ShelfBin.translation() + [0.0, 0.0, -box.half_size_m[2] + 0.03]
    points = centroid + np.random.default_rng(0).uniform(-0.03, 0.03, (50, 3))
    q = nominal_positions(plant, humanoid, (1.15, 0.0, np.pi))
    controller.GetInputPort("humanoid_state").FixValue(context, np.concatenate([q, 0 * q]))
    controller.GetInputPort("X_WShelf").FixValue(context, X_WShelf)
    controller.GetInputPort("shelf_status").FixValue(context, None)
    controller.GetInputPort("centroid_W").FixValue(context, points.mean(axis=0))
    controller.GetInputPort("target_points_W").FixValue(context, points)
    controller.GetInputPort("fusion_stats").FixValue(context, None)
    simulator.Initialize()
    simulator.AdvanceTo(0.2)
    memory = controller.memory(context)
    assert memory.mode == PickMode.FAILED
    assert memory.failure_reason == REACH_INFEASIBLE
    assert memory.failure_detail


# ---- no lost results -----------------------------------------------------------------------------


# pydrake raises a failed Drake condition (e.g. a plant state gone non-finite) as SystemExit.
@pytest.mark.parametrize("error", [
    RuntimeError("injected fault in the controller"),
    SystemExit("Failure at multibody_plant.h: condition 'AllFinite(q_v)' failed (injected fault "
               "in the controller)"),
])
def test_a_crash_inside_the_run_is_a_result_with_its_outputs(tmp_path, monkeypatch, error):
    original_step = PickingController._step

    def step_that_breaks(self, context, memory, t, q):
        if t > 0.3:
            raise error
        original_step(self, context, memory, t, q)

    monkeypatch.setattr(PickingController, "_step", step_that_breaks)
    scenario = load_scenario(SCENARIOS / "paper_dumbbell.yaml")
    scenario.camera.width, scenario.camera.height = 160, 120
    scenario.faults.dropped_frame_probability = 0.3  # the fault system is in the diagram too
    out = tmp_path / "out"
    options = pick_runner.PickOptions(
        output_dir=out, use_meshcat=True, segmenter="oracle", max_sim_time_s=2.0,
        show_progress=False,
    )
    result = pick_runner.run(scenario=scenario, options=options)
    assert not result["success"]
    assert result["failure_reason"] == pick_runner.RUN_CRASHED
    assert "injected fault in the controller" in result["failure_detail"]
    assert 0.3 < result["timings"]["sim_time_s"] < 0.5
    for name in ("result.json", "views.csv", "meshcat.html", "iou_vs_time.png"):
        assert (out / name).is_file(), name
        assert name in result["files"]
    written = json.loads((out / "result.json").read_text())
    assert written["failure_reason"] == "crashed" and written["sensor_frames"] is not None


def test_a_corrupt_checkpoint_on_the_command_line_is_one_line_without_traceback(
    tmp_path, capsys
):
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a checkpoint")
    scenario = tmp_path / "small.yaml"
    text = (SCENARIOS / "paper_dumbbell.yaml").read_text()
    scenario.write_text(text.replace("  width: 320", "  width: 32").replace("  height: 240",
                                                                           "  height: 24"))
    code = main(["run", str(scenario), "--checkpoint", str(corrupt), "--no-meshcat",
                 "--out", str(tmp_path / "out")])
    error = capsys.readouterr().err.strip()
    assert code == 2
    assert error.startswith("shelfpick: error: ") and "corrupt.pt" in error
    assert "\n" not in error and "Traceback" not in error
