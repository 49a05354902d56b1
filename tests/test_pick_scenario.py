"""End to end (slow): one paper pick through the whole diagram, checked through result.json.

The dumbbell pick at 320 x 240 with the stand-in segmenter (the renderer's labels at 90 %, so the
test does not depend on a trained network): localize the shelf from its checkerboard, 12 views,
fuse, reach, grasp by contact, place. About a minute on a laptop core.
"""

import json
import math
from pathlib import Path

import pytest

from shelfpick.scenarios.pick_runner import PickOptions, run
from shelfpick.scenarios.schema import load_scenario

SCENARIOS = Path(__file__).parents[1] / "scenarios"


@pytest.mark.slow
def test_dumbbell_pick_end_to_end_writes_a_successful_measured_result(tmp_path):
    scenario = load_scenario(SCENARIOS / "paper_dumbbell.yaml")
    scenario.camera.width, scenario.camera.height = 320, 240
    options = PickOptions(
        output_dir=tmp_path, use_meshcat=False, segmenter="oracle", show_progress=False
    )
    run(scenario=scenario, options=options)
    result = json.loads((tmp_path / "result.json").read_text())
    for name in ("map.npz", "views.csv", "views.png", "iou_vs_time.png"):
        assert (tmp_path / name).stat().st_size > 0, name

    assert result["success"], (result["failure_reason"], result["failure_detail"])
    assert result["failure_reason"] == ""
    assert result["target"] == "fitness_gear_3lb_dumbbell" and result["bin"] == "bin_I"
    assert result["outcome"]["items_left_shelf"] == []
    views = result["views"]
    assert len(views) == 12
    assert all(view["fused"] for view in views)
    assert set(views[0]) == {"t", "camera_speed", "fused", "box_iou", "volume_iou",
                             "centroid_error_m"}  # fmt: skip
    final, baseline = result["final"], result["baseline_single_view"]
    assert final["box_iou"] >= 0.4
    assert final["volume_iou"] >= 0.5
    assert final["box_iou"] >= 2 * baseline["box_iou"]
    assert final["centroid_error_m"] <= 0.010
    assert final["centroid_error_m"] < baseline["centroid_error_m"]
    # Views are captured in order, each with the camera still (below the fusion gate's speed).
    times = [view["t"] for view in views]
    assert times == sorted(times)
    assert all(view["camera_speed"] < scenario.gating.max_speed_m_per_s for view in views)
    assert math.isfinite(result["timings"]["total_wall_s"])
    lines = (tmp_path / "views.csv").read_text().splitlines()
    assert len(lines) == 13 and lines[0].startswith("view,t,camera_speed,fused,box_iou")
