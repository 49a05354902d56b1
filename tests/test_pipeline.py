"""The pick's wiring without a simulation: segmenter choice, arguments, sensor-fault insertion."""

import argparse
from pathlib import Path

import pytest

from shelfpick.scenarios.pick_runner import add_pick_arguments
from shelfpick.scenarios.pipeline import (
    build_pick_diagram,
    perception_config_for,
    resolve_segmenter,
)
from shelfpick.scenarios.schema import load_scenario


def test_segmenter_choice_is_checked():
    assert resolve_segmenter("oracle", None) == "oracle"
    with pytest.raises(ValueError, match="'cnn'"):
        resolve_segmenter("cnn", None)


def test_missing_fcn_checkpoint_is_an_error_not_an_oracle_fallback(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        resolve_segmenter("fcn", missing)


def test_run_arguments_parse_with_their_defaults():
    parser = argparse.ArgumentParser()
    add_pick_arguments(parser)
    args = parser.parse_args(["scenarios/paper_dumbbell.yaml", "--segmenter", "oracle"])
    assert args.scenario == "scenarios/paper_dumbbell.yaml"
    assert args.segmenter == "oracle" and args.out is None and not args.no_meshcat
    assert args.max_sim_time == 120.0
    with pytest.raises(SystemExit):
        parser.parse_args(["--segmenter", "cnn"])


def test_sensor_faults_sit_between_the_camera_and_perception_only_when_on():
    scenario = load_scenario(Path(__file__).parents[1] / "scenarios" / "paper_dumbbell.yaml")
    scenario.camera.width, scenario.camera.height = 32, 24
    clean = build_pick_diagram(scenario, segmenter="oracle")
    assert clean.sensor_faults is None
    assert not clean.diagram.HasSubsystemNamed("sensor_faults")
    scenario.faults.depth_noise_k_per_m = 0.0016
    scenario.faults.extra_rgb_depth_lag_frames = 2
    faulty = build_pick_diagram(scenario, segmenter="oracle")
    assert faulty.diagram.GetSubsystemByName("sensor_faults") is faulty.sensor_faults
    timing = faulty.diagram.GetSubsystemByName("rgbd_timing")
    assert timing.config.lag_frames == 3  # the sensor's one frame + two
    # Perception reads the faulty frames: the timing model's inputs come from the fault system.
    connections = faulty.diagram.connection_map()
    sources = {
        connections[(timing, timing.GetInputPort(name).get_index())]
        for name in ("color_image", "depth_image", "X_WC")
    }
    assert {system.get_name() for system, _ in sources} == {"sensor_faults"}


def test_the_fcn_gets_the_threads_the_pick_asks_for():
    scenario = load_scenario(Path(__file__).parents[1] / "scenarios" / "paper_dumbbell.yaml")
    assert perception_config_for(scenario).num_threads == 2
    assert perception_config_for(scenario, fcn_threads=1).num_threads == 1
