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
    final = result["final"]
    assert final["box_iou"] >= 0.4
    assert final["volume_iou"] >= 0.5
    assert final["centroid_error_m"] <= 0.010
    _assert_like_for_like(result)
    # Views are captured in order, each with the camera still (below the fusion gate's speed).
    times = [view["t"] for view in views]
    assert times == sorted(times)
    assert all(view["camera_speed"] < scenario.gating.max_speed_m_per_s for view in views)
    assert math.isfinite(result["timings"]["total_wall_s"])
    lines = (tmp_path / "views.csv").read_text().splitlines()
    assert len(lines) == 13 and lines[0].startswith("view,t,camera_speed,fused,box_iou")


def _assert_like_for_like(result: dict, shell_gain: bool = True) -> None:
    """The single view is scored like the map (completed and shell-only), chosen without ground
    truth, and (``shell_gain``) on the shell alone the views add up."""
    views = result["views_detail"]
    chosen = result["baseline_single_view"]
    assert chosen["target_pixels"] == max(view["target_pixels"] for view in views)
    assert result["baseline_single_view_shell"]["view"] == chosen["view"]
    gt_best = result["baseline_single_view_gt_best"]
    assert gt_best["box_iou"] == max(
        view["baseline"]["box_iou"] for view in views if view["baseline"]["box_iou"] is not None
    )
    if shell_gain:
        assert result["final_shell"]["box_iou"] > result["baseline_single_view_shell"]["box_iou"]
    assert result["final_shell"]["box_iou"] < result["final"]["box_iou"]
    assert result["controller_believed_success"] == result["success"]


@pytest.mark.slow
def test_tee_shirt_pick_with_the_shipped_fcn(tmp_path):
    """The same pick with the shipped FCN segmenting every frame (no ground-truth labels)."""
    scenario = load_scenario(SCENARIOS / "paper_tee_shirt.yaml")
    options = PickOptions(output_dir=tmp_path, use_meshcat=False, show_progress=False)
    result = run(scenario=scenario, options=options)
    assert result["segmenter"] == "fcn"
    assert result["success"], (result["failure_reason"], result["failure_detail"])
    assert result["final"]["box_iou"] >= 0.4
    assert result["final"]["centroid_error_m"] <= 0.010
    # The lying shirt's shell is its one-voxel top layer: with this grid's phase it lies just
    # above the true box for the map and the single view alike (box IU about 0.01 each), so the
    # shell comparison says nothing here; the dumbbell's test keeps it.
    _assert_like_for_like(result, shell_gain=False)
