"""The same scenario and seed give the same run: ``result.json`` bit for bit, timings aside."""

import json

import numpy as np
import pytest

from shelfpick.perception.sensor_noise import frame_is_dropped
from shelfpick.scenarios.pick_runner import PickOptions, run
from shelfpick.scenarios.pipeline import make_station
from shelfpick.scenarios.schema import default_scenario_path, load_scenario


def short_scenario(seed: int):
    """The default scenario (one item dropped at a sampled pose) with every random fault on,
    a 320 x 240 camera and a one-view look-around."""
    scenario = load_scenario(default_scenario_path())
    scenario.random_seed = seed
    scenario.camera.width, scenario.camera.height = 320, 240
    scenario.look_around.standing_heights_lowered_m = [0.0]
    scenario.look_around.head_pitch_offsets_deg = [0.0]
    scenario.settle_time_s = 0.4
    faults = scenario.faults
    faults.dropped_frame_probability = 0.3
    faults.depth_noise_k_per_m = 0.0016
    faults.missing_depth_fraction = 0.5
    faults.missing_depth_on_dark_items = True
    return scenario


def run_short(scenario, out):
    options = PickOptions(output_dir=out, use_meshcat=False, max_sim_time_s=7.0,
                          show_progress=False)
    run(scenario=scenario, options=options)
    result = json.loads((out / "result.json").read_text())
    timings = result.pop("timings")
    return result, timings


@pytest.mark.slow
def test_two_runs_with_one_seed_give_identical_results(tmp_path):
    first, first_timings = run_short(short_scenario(7), tmp_path / "first")
    second, second_timings = run_short(short_scenario(7), tmp_path / "second")
    # The run got as far as fusing a view (the FCN, the faults and the map all took part).
    assert first["fusion"]["frames_fused"] >= 1, first["controller_log"]
    assert first["sensor_frames"]["frames_dropped"] > 0
    assert first["failure_reason"] == "timed_out"
    assert first_timings["sim_time_s"] == second_timings["sim_time_s"]
    assert json.dumps(first, sort_keys=True) == json.dumps(second, sort_keys=True)
    maps = [np.load(tmp_path / name / "map.npz") for name in ("first", "second")]
    assert sorted(maps[0].files) == sorted(maps[1].files)
    for key in maps[0].files:
        np.testing.assert_array_equal(maps[0][key], maps[1][key], err_msg=key)


def test_the_seed_reaches_the_item_poses_and_the_faults():

    poses = []
    for seed in (7, 7, 8):
        scenario = short_scenario(seed)
        scenario.camera.width, scenario.camera.height = 32, 24
        station = make_station(scenario)
        poses.append(
            {name: X.GetAsMatrix4() for name, X in station.initial_item_poses.items()}
        )
    sampled = [name for name in poses[0] if "dove_beauty_bar" in name]
    assert sampled, list(poses[0])
    for name in poses[0]:
        np.testing.assert_array_equal(poses[0][name], poses[1][name])
    assert not np.array_equal(poses[0][sampled[0]], poses[2][sampled[0]])
    drops = [[frame_is_dropped(seed, k, 0.3) for k in range(200)] for seed in (7, 7, 8)]
    assert drops[0] == drops[1] != drops[2]
