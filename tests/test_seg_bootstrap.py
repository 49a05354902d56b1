"""Tests for the bootstrap over scenes and the per-class support flags."""

import numpy as np
import pytest

from shelfpick.perception.seg_bootstrap import (
    bootstrap_over_scenes,
    check_summary_settings,
    summarize_scene_matrices,
)
from shelfpick.perception.seg_metrics import mean_iu, per_class_iu, pixel_accuracy

NAMES = ["__background__", "box", "cup", "rare"]


def _synthetic_scenes(num_scenes: int, seed: int, num_classes: int = 3) -> np.ndarray:
    """(S, n, n) matrices whose accuracy varies from scene to scene, as a real model's does."""
    rng = np.random.default_rng(seed)
    scenes = np.zeros((num_scenes, num_classes, num_classes), dtype=np.int64)
    for s in range(num_scenes):
        accuracy = rng.uniform(0.5, 0.95)
        for i in range(num_classes):
            pixels = int(rng.integers(3000, 6000))
            correct = int(pixels * accuracy)
            scenes[s, i, i] = correct
            scenes[s, i, (i + 1) % num_classes] = pixels - correct
    return scenes


def test_interval_contains_the_point_and_narrows_with_more_scenes():
    widths = {}
    for num_scenes in (8, 128):
        scenes = _synthetic_scenes(num_scenes, seed=num_scenes)
        summary = summarize_scene_matrices(scenes, NAMES[:3], num_resamples=500, seed=1)
        pooled = scenes.sum(axis=0)
        assert summary["pixel_accuracy"] == pytest.approx(pixel_accuracy(pooled))
        for key in ("pixel_accuracy", "mean_iu"):
            low, high = summary[f"{key}_ci"]
            assert low <= summary[key] <= high
            assert low < high
        widths[num_scenes] = np.diff(summary["mean_iu_ci"])[0]
    # 16x the scenes: about a quarter of the width; allow slack for the random scenes.
    assert widths[128] < 0.5 * widths[8]


def test_bootstrap_is_reproducible_from_its_seed():
    scenes = _synthetic_scenes(10, seed=3)
    first = bootstrap_over_scenes(scenes, num_resamples=200, seed=7)
    assert bootstrap_over_scenes(scenes, num_resamples=200, seed=7) == first
    assert bootstrap_over_scenes(scenes, num_resamples=200, seed=8) != first


def _scenes_with_a_rare_class(num_scenes: int = 10) -> np.ndarray:
    """Three well-segmented classes in every scene; class 3 has 50 pixels in scene 0, all wrong."""
    scenes = np.zeros((num_scenes, 4, 4), dtype=np.int64)
    for s in range(num_scenes):
        scenes[s, 0, 0] = 5000
        scenes[s, 1, 1] = 3000
        scenes[s, 2, 2] = 3000
    scenes[0, 3, 0] = 50
    return scenes


def test_a_class_with_few_pixels_is_flagged_and_left_out_of_the_headline_mean():
    scenes = _scenes_with_a_rare_class()
    summary = summarize_scene_matrices(scenes, NAMES, num_resamples=300)
    rare = summary["per_class"][3]
    assert rare["too_few"] and rare["present"]
    assert rare["gt_pixels"] == 50 and rare["scenes"] == 1
    assert "50 GT pixels < 2000" in rare["reason"]
    assert summary["flagged_classes"] == ["rare"]
    iu = per_class_iu(scenes.sum(axis=0))
    assert rare["iu"] == 0.0
    assert summary["mean_iu"] == pytest.approx(np.mean(iu[:3]))
    # Nothing silently dropped: today's mean over every present class still counts it (IU 0).
    assert summary["mean_iu_all_present"] == pytest.approx(mean_iu(scenes.sum(axis=0)))
    assert summary["mean_iu_all_present"] == pytest.approx(np.mean(iu))
    assert summary["mean_iu_all_present"] < 0.76
    assert summary["num_mean_iu_classes"] == 3
    # The bootstrap uses the same rule: the rare class (IU 0) never enters the headline's
    # resamples, while the all-present mean drops to ~0.75 whenever scene 0 is drawn.
    assert summary["mean_iu_ci"][0] > 0.999
    assert summary["mean_iu_all_present_ci"][0] < 0.76


def test_a_class_in_too_few_scenes_is_flagged_whatever_its_pixels():
    scenes = _scenes_with_a_rare_class()
    scenes[0, 3, 3] = 40000
    summary = summarize_scene_matrices(scenes, NAMES, num_resamples=50)
    assert summary["per_class"][3]["too_few"]
    assert summary["per_class"][3]["reason"] == "1 scenes < 3"
    relaxed = summarize_scene_matrices(scenes, NAMES, min_class_scenes=1, num_resamples=50)
    assert not relaxed["per_class"][3]["too_few"]
    assert relaxed["flagged_classes"] == []


def test_min_class_iu_names_the_lowest_unflagged_class():
    scenes = _scenes_with_a_rare_class()
    scenes[:, 2, 2] = 1000
    scenes[:, 2, 0] = 2000  # cup: IU 1000 / (3000 + 1000 - 1000) = 1/3
    summary = summarize_scene_matrices(scenes, NAMES, num_resamples=50)
    assert summary["min_class_iu_class"] == "cup"
    assert summary["min_class_iu"] == pytest.approx(1 / 3)


def test_one_scene_gives_a_degenerate_interval_equal_to_the_point():
    scenes = _synthetic_scenes(1, seed=5)
    summary = summarize_scene_matrices(scenes, NAMES[:3], min_class_scenes=1, num_resamples=100)
    assert summary["num_scenes"] == 1 and summary["interval_degenerate"]
    for key in ("pixel_accuracy", "mean_iu"):
        assert summary[f"{key}_ci"] == [pytest.approx(summary[key])] * 2
    assert summarize_scene_matrices(_synthetic_scenes(2, 5), NAMES[:3], num_resamples=10)[
        "interval_degenerate"] is False


def test_no_class_passing_the_thresholds_gives_none_not_nan():
    scenes = _synthetic_scenes(2, seed=6)
    summary = summarize_scene_matrices(scenes, NAMES[:3], num_resamples=20)  # 2 scenes < 3
    assert summary["mean_iu"] is None and summary["mean_iu_ci"] == [None, None]
    assert summary["min_class_iu"] is None and summary["min_class_iu_class"] is None
    assert summary["mean_iu_all_present"] is not None


@pytest.mark.parametrize(("setting", "value"), [
    ("num_resamples", 0), ("num_resamples", -5), ("num_resamples", 2.5),
    ("num_resamples", True), ("min_class_pixels", -1), ("min_class_pixels", 100.0),
    ("min_class_scenes", -2), ("min_class_scenes", "3"), ("seed", -1), ("confidence", 1.5),
])
def test_bad_settings_name_the_value(setting, value):
    with pytest.raises(ValueError, match=repr(value).replace(".", r"\.")):
        check_summary_settings(**{setting: value})
    with pytest.raises(ValueError, match=repr(value).replace(".", r"\.")):
        bootstrap_over_scenes(_synthetic_scenes(2, 0), **{setting: value})


def test_malformed_matrices_are_refused():
    with pytest.raises(ValueError, match="at least one scene"):
        summarize_scene_matrices([], NAMES)
    with pytest.raises(ValueError, match="differ in shape"):
        summarize_scene_matrices([np.zeros((3, 3)), np.zeros((4, 4))], NAMES)
    with pytest.raises(ValueError, match="3 label names for 4-class"):
        summarize_scene_matrices(_scenes_with_a_rare_class(), NAMES[:3])


def test_a_class_only_predicted_is_flagged_as_a_false_positive_and_kept_in_all_present():
    scenes = _scenes_with_a_rare_class()
    scenes[:, 3, 0] = 0
    scenes[:, 1, 3] = 30  # "rare" predicted on box pixels, never in the ground truth
    scenes[:, 1, 1] -= 30
    summary = summarize_scene_matrices(scenes, NAMES, num_resamples=50)
    rare = summary["per_class"][3]
    assert rare["iu"] == 0.0 and rare["too_few"] and rare["gt_pixels"] == 0
    assert rare["reason"] == "not in ground truth, 300 pixels predicted"
    assert summary["flagged_classes"] == ["rare"]
    assert summary["mean_iu_all_present"] < summary["mean_iu"]
    # With no thresholds nothing is flagged and the headline is today's all-present mean.
    open_rule = summarize_scene_matrices(scenes, NAMES, min_class_pixels=0, min_class_scenes=0,
                                         num_resamples=50)
    assert open_rule["flagged_classes"] == []
    assert open_rule["mean_iu"] == pytest.approx(open_rule["mean_iu_all_present"])
