"""Perceive from an LCM log through the runners: bad messages reported, the CLI, the pick's
source block, and the acceptance check that a recorded sim look-around replays to the same map.

Only ``memq://`` buses and log files in ``tmp_path``: nothing leaves the process.
"""

import json

import numpy as np
import pytest
from conftest import small_scenario_text
from lcm_helpers import ConstantPredictor, write_driver_log
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from shelfpick.models import humanoid as humanoid_model
from shelfpick.models.catalog import item_by_name
from shelfpick.perception.label_map import LabelOccupancyMap
from shelfpick.perception.target_segment import target_segment_mask
from shelfpick.planning.look_around import (
    LookAroundConfig,
    localization_viewpoints,
    look_around_viewpoints,
)
from shelfpick.scenarios.cli import main
from shelfpick.scenarios.perceive_runner import run_perceive
from shelfpick.scenarios.pipeline import (
    build_pick_diagram,
    camera_intrinsics_for,
    make_station,
    perception_config_for,
)
from shelfpick.scenarios.schema import load_scenario_text
from shelfpick.systems.camera_source import CameraSourceConfig
from shelfpick.systems.lcm_log import LcmLogWriter, add_lcm_recorder
from shelfpick.systems.perception_diagram import CameraSourcePorts, add_perception
from shelfpick.systems.station import humanoid_desired_state, nominal_humanoid_positions

# ---- perceive from a log -----------------------------------------------------------------------


def test_perceive_reports_bad_messages_in_fusion_stats_and_goes_on(tmp_path):
    scenario = load_scenario_text(small_scenario_text(width=32, height=24))
    log = tmp_path / "driver.lcmlog"
    write_driver_log(log)
    result = run_perceive(scenario, log, tmp_path / "out", use_meshcat=False,
                          predictor=ConstantPredictor(), show_progress=False)
    stats = result["fusion_stats"]
    assert stats["frames_skipped"]["bad_message"] == 2
    assert stats["camera_messages"]["rejected"] == {"missing_image": 0, "wrong_size": 1,
                                                   "encoding": 1}
    assert stats["camera_messages"]["frames_accepted"] == 10
    assert "16x24" in stats["camera_messages"]["last_error"]
    # The run went on to the end of the log, one gate decision per tick: the 0.3 s dwell
    # (ticks 0..8), then no clip box (the wall shows no checkerboard: ticks 9..11).
    assert stats["frames_fused"] == 0
    assert stats["frames_skipped"]["dwell"] == 9 and stats["frames_skipped"]["no_clip_box"] == 3
    assert result["replay"]["messages"]["HEAD_CAMERA_IMAGES"] == 12
    assert result["centroid_W"] is None and result["shelf"]["source"] == "none"
    saved = json.loads((tmp_path / "out" / "result.json").read_text())
    assert saved["fusion_stats"] == stats


def test_perceive_command_writes_result_and_meshcat(tmp_path, capsys):
    scenario = tmp_path / "small.yaml"
    scenario.write_text(small_scenario_text(width=32, height=24))
    log = tmp_path / "driver.lcmlog"
    write_driver_log(log, bad=False)
    out = tmp_path / "out"
    code = main(["perceive", "--lcm-log", str(log), "--scenario", str(scenario), "--out",
                 str(out)])
    assert code == 1  # a wall without the shelf: no target, said so, nothing crashed
    assert "not found; 0 frames fused, 0 bad messages skipped" in capsys.readouterr().out
    result = json.loads((out / "result.json").read_text())
    assert result["files"] == ["meshcat.html", "result.json"]  # no map: nothing was fused
    assert (out / "meshcat.html").read_text().startswith("<")


def test_perceive_command_names_a_missing_log(tmp_path, capsys):
    code = main(["perceive", "--lcm-log", str(tmp_path / "missing.lcmlog"), "--no-meshcat",
                 "--out", str(tmp_path / "out")])
    assert code == 2
    assert "missing.lcmlog" in capsys.readouterr().err


# ---- the pick's wiring --------------------------------------------------------------------------


def test_pick_diagram_with_the_lcm_source_changes_the_source_block_only():
    sim = build_pick_diagram(load_scenario_text(small_scenario_text()))
    lcm = build_pick_diagram(load_scenario_text(
        small_scenario_text() + "\ncamera_source:\n  kind: lcm\n  lcm_url: memq://\n"))

    def systems(pick):
        # By qualified name: the target segment's class is made per diagram.
        return {system.get_name(): f"{type(system).__module__}.{type(system).__qualname__}"
                for system in pick.diagram.GetSystems()}

    sim_systems, lcm_systems = systems(sim), systems(lcm)
    assert set(lcm_systems) - set(sim_systems) == {
        "lcm_interface", "lcm_image_subscriber", "lcm_image_decoder"}
    assert set(sim_systems) <= set(lcm_systems)
    for name, kind in sim_systems.items():
        assert lcm_systems[name] == kind, name
    assert type(lcm.controller).__name__ == "PickingController"

    with pytest.raises(ValueError, match="'replay' is for `shelfpick perceive"):
        build_pick_diagram(load_scenario_text(
            small_scenario_text() + "\ncamera_source:\n  kind: replay\n  log_file: x.lcmlog\n"))


# ---- acceptance: a recorded sim look-around replays to the same map ----------------------------


def record_look_around(scenario, log_path, view_s: float = 1.0):
    """Simulates a short look-around (the checkerboard view, then 3 views into the target bin)
    with the sim camera source feeding the pick's perception, recording to ``log_path``.

    Returns:
        ``(end time, fused map, fusion stats, the target segment's centroid)``.
    """
    station = make_station(scenario)
    plant, humanoid = station.plant, station.humanoid
    q0 = nominal_humanoid_positions(station)
    # The test scripts the views from the true shelf pose; perception never sees it.
    board_view = localization_viewpoints(plant, humanoid, q0, station.X_WShelf)[4]
    bin_views = look_around_viewpoints(
        plant, humanoid, q0, station.X_WShelf, scenario.target.bin,
        LookAroundConfig(standing_heights_lowered_m=[0.05],
                         head_pitch_offsets_deg=[-15.0, 0.0, 15.0]))
    postures = [humanoid_model.positions_from_joint_values(plant, humanoid, v.joint_values(), q0)
                for v in [board_view, *bin_views]]
    breaks = [0.0, 0.6, *(0.6 + view_s * (i + 1) for i in range(3))]
    set_points = np.stack([humanoid_desired_state(plant, humanoid, q)
                           for q in [*postures, postures[-1]]], axis=1)

    builder = DiagramBuilder()
    station_system = builder.AddNamedSystem("station", station.diagram)
    schedule = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, set_points)))
    builder.Connect(schedule.get_output_port(),
                    station_system.GetInputPort("humanoid_desired_state"))
    port = station_system.GetOutputPort
    perception = add_perception(
        builder,
        CameraSourcePorts(color_image=port("color_image"), depth_image=port("depth_image"),
                          X_WC=port("X_WC"), plant_state=port("plant_state")),
        camera_intrinsics_for(scenario), perception_config_for(scenario, "fcn"),
        plant=plant, camera_frame=plant.GetFrameByName(humanoid_model.CAMERA_FRAME, humanoid),
    )
    writer = LcmLogWriter(log_path)
    add_lcm_recorder(builder, writer, port("color_image"), port("depth_image"),
                     port("humanoid_state"), plant, humanoid, 1.0 / scenario.camera.fps,
                     CameraSourceConfig())
    simulator = Simulator(builder.Build())
    plant.SetPositions(plant.GetMyContextFromRoot(simulator.get_mutable_context()), humanoid,
                       postures[0])
    simulator.AdvanceTo(breaks[-1])
    writer.close()
    fusion_context = perception.fusion.GetMyContextFromRoot(simulator.get_context())
    segment_context = perception.target_segment.GetMyContextFromRoot(simulator.get_context())
    return (
        breaks[-1],
        perception.map.Eval(fusion_context),
        perception.fusion_stats.Eval(fusion_context),
        perception.centroid_W.Eval(segment_context),
    )


@pytest.mark.slow
def test_replaying_a_recorded_look_around_gives_the_same_map_voxel_for_voxel(tmp_path):
    scenario = load_scenario_text(small_scenario_text(settle_time_s=0.2))
    log = tmp_path / "look_around.lcmlog"
    end_s, sim_map, sim_stats, sim_centroid = record_look_around(scenario, log)
    assert sim_stats.frames_fused == 4  # the board view and the 3 bin views, with the FCN

    result = run_perceive(scenario, log, tmp_path / "perceive", use_meshcat=False,
                          until_s=end_s, show_progress=False)
    replayed = load_map(tmp_path / "perceive" / "map.npz")
    stats = result["fusion_stats"]
    assert stats["frames_fused"] == sim_stats.frames_fused
    assert {k: v for k, v in stats["frames_skipped"].items() if k != "bad_message"} == dict(
        sim_stats.frames_skipped)
    assert stats["frames_skipped"]["bad_message"] == 0
    np.testing.assert_array_equal(replayed.grid.X_WBox, sim_map.grid.X_WBox)
    np.testing.assert_array_equal(replayed.log_odds, sim_map.log_odds)
    np.testing.assert_array_equal(replayed.hit_count, sim_map.hit_count)
    np.testing.assert_array_equal(replayed.miss_count, sim_map.miss_count)
    # The target segment the pick reaches to: same voxels, same centroid.
    label = target_label_of(scenario)
    solid_completion = scenario.target_segment.solid_completion
    sim_mask = target_segment_mask(sim_map, label, solid_completion)
    assert sim_mask.any()
    np.testing.assert_array_equal(target_segment_mask(replayed, label, solid_completion), sim_mask)
    sim_segment_centroid = sim_map.grid.centers_W(np.flatnonzero(sim_mask.reshape(-1))).astype(
        np.float32).astype(np.float64).mean(axis=0)
    np.testing.assert_array_equal(result["centroid_W"], sim_segment_centroid)
    np.testing.assert_array_equal(result["centroid_W"], sim_centroid)


def load_map(path):
    return LabelOccupancyMap.load(path)


def target_label_of(scenario) -> int:
    return item_by_name(scenario.target.item).label
