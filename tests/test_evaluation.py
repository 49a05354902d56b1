"""Tests for ``evaluate_checkpoint`` and ``shelfpick eval``, with a stub in place of the network."""

import json
from pathlib import Path

import numpy as np
import pytest

from shelfpick.perception import evaluation
from shelfpick.perception.dataset import (
    DatasetWriter,
    read_color,
    read_dataset_meta,
    read_label,
    split_indices,
    write_toy_dataset,
)
from shelfpick.perception.evaluation import (
    evaluate_checkpoint,
    format_metrics_table,
    sample_allowed_labels,
    scene_confusion_matrices,
)
from shelfpick.perception.seg_metrics import ConfusionMatrix
from shelfpick.scenarios import segmentation_cli

NUM_CLASSES = 5


def _rule_probabilities(rgb: np.ndarray) -> np.ndarray:
    """A deterministic, imperfect segmentation of the toy images: one class per red band."""
    labels = (rgb[..., 0].astype(np.int64) // 52) % NUM_CLASSES
    probabilities = np.full(rgb.shape[:2] + (NUM_CLASSES,), 0.02, dtype=np.float32)
    np.put_along_axis(probabilities, labels[..., None], 0.92, axis=2)
    return probabilities


class StubSegmenter:
    """Stands in for :class:`Segmenter`: ``predict`` returns ``self.rule(rgb)``."""

    rule = staticmethod(_rule_probabilities)

    def __init__(self, checkpoint=None, num_threads=2, flip_average=False):
        self.num_classes = NUM_CLASSES
        self.checkpoint_path = Path(checkpoint or "stub.pt")

    def predict(self, rgb: np.ndarray) -> np.ndarray:
        return type(self).rule(rgb)


@pytest.fixture()
def stub_segmenter(monkeypatch):
    monkeypatch.setattr(evaluation, "Segmenter", StubSegmenter)
    return StubSegmenter


@pytest.fixture()
def toy_dir(tmp_path) -> Path:
    write_toy_dataset(tmp_path / "toy", num_samples=12, seed=4, views_per_scene=2,
                      num_classes=NUM_CLASSES)
    return tmp_path / "toy"


def test_summed_scene_matrices_equal_the_pooled_matrix(toy_dir, stub_segmenter):
    indices = split_indices(read_dataset_meta(toy_dir), "all")
    pooled = ConfusionMatrix(NUM_CLASSES)
    for index in indices:
        pooled.update(read_label(toy_dir, index),
                      _rule_probabilities(read_color(toy_dir, index)).argmax(axis=2))
    matrices = scene_confusion_matrices(toy_dir, indices, StubSegmenter(), [""] * NUM_CLASSES)
    assert list(matrices) == [0, 1, 2, 3, 4, 5]  # two views per scene
    np.testing.assert_array_equal(sum(m.matrix for m in matrices.values()), pooled.matrix)
    metrics = evaluate_checkpoint(toy_dir, split="all", num_resamples=100)
    # Today's figures are unchanged: pixel accuracy, and the nanmean over every present class.
    assert metrics["pixel_accuracy"] == pytest.approx(pooled.pixel_accuracy())
    assert metrics["mean_iu_all_present"] == pytest.approx(pooled.mean_iu())
    assert metrics["num_images"] == 12 and metrics["num_scenes"] == 6
    assert metrics["scenes"] == [0, 1, 2, 3, 4, 5]
    assert 0 < metrics["pixel_accuracy"] < 1
    low, high = metrics["pixel_accuracy_ci"]
    assert low <= metrics["pixel_accuracy"] <= high


def _write_bin_dataset(root: Path, meta_extra: dict) -> None:
    """Two scenes of one view each: the left half of every frame shows class 2, the rest is 0."""
    names = ["__background__", "class_1", "class_2", "class_3", "class_4"]
    writer = DatasetWriter(root, 0, (8, 6), {"fx": 8, "fy": 8, "cx": 4, "cy": 3}, names)
    label = np.zeros((6, 8), dtype=np.uint8)
    label[:, :4] = 2
    for index in range(2):
        writer.write_sample(index, np.zeros((6, 8, 3), dtype=np.uint8), np.ones((6, 8)), label,
                            {"scene_index": index, **meta_extra})
    writer.finalize()


def _confuses_class_2_with_class_1(rgb: np.ndarray) -> np.ndarray:
    probabilities = np.zeros(rgb.shape[:2] + (NUM_CLASSES,), dtype=np.float32)
    probabilities[:, :4, 1] = 0.6  # class 1, not in the bin, wins the argmax...
    probabilities[:, :4, 2] = 0.4  # ...over class 2, which the bin holds
    probabilities[:, 4:, 0] = 1.0
    return probabilities


def test_bin_contents_prior_changes_a_prediction_of_a_label_the_shelf_does_not_hold(
        tmp_path, stub_segmenter, monkeypatch):
    monkeypatch.setattr(StubSegmenter, "rule", staticmethod(_confuses_class_2_with_class_1))
    _write_bin_dataset(tmp_path / "bins", {"bin": "bin_A", "bin_contents": {
        "bin_A": ["class_2"], "bin_B": ["class_3"]}})
    plain = evaluate_checkpoint(tmp_path / "bins", split="all", min_class_scenes=1,
                                num_resamples=20)
    prior = evaluate_checkpoint(tmp_path / "bins", split="all", min_class_scenes=1,
                                num_resamples=20, bin_contents_prior=True)
    assert plain["pixel_accuracy"] == pytest.approx(0.5)
    assert plain["per_class"][1]["predicted_pixels"] == 48
    assert prior["pixel_accuracy"] == pytest.approx(1.0)
    assert prior["per_class"][1]["predicted_pixels"] == 0
    assert prior["per_class_iu"]["class_2"] == pytest.approx(1.0)
    assert prior["bin_contents_prior"] is True and plain["bin_contents_prior"] is False


def test_bin_contents_prior_without_recorded_contents_names_the_sample(tmp_path, stub_segmenter):
    _write_bin_dataset(tmp_path / "bare", {"bin": "bin_A"})
    with pytest.raises(ValueError, match=r"sample 000000 of .*bare.*bin_contents"):
        evaluate_checkpoint(tmp_path / "bare", split="all", bin_contents_prior=True)


def test_sample_allowed_labels_are_every_bins_items_a_view_can_see():
    names = ["__background__", "a", "b", "c"]
    # The view into bin_B also sees bin_A's item: it stays allowed.
    viewed = {"bin": "bin_B", "bin_contents": {"bin_A": ["a"], "bin_B": ["b"]},
              "item_labels": [1, 2]}
    assert sample_allowed_labels(viewed, names) == [1, 2]
    assert sample_allowed_labels({"bin": "bin_C", "item_labels": [3, 1]}, names) == [1, 3]
    assert sample_allowed_labels({"item_names": ["c"]}, names) == [3]
    with pytest.raises(ValueError, match="sample 7.*neither"):
        sample_allowed_labels({"bin": "bin_A"}, names, "sample 7")
    with pytest.raises(ValueError, match="'zebra'"):
        sample_allowed_labels({"item_names": ["zebra"]}, names)


def test_bad_settings_are_refused_before_any_image_is_read(tmp_path):
    with pytest.raises(ValueError, match="num_resamples must be an integer >= 1, got 0"):
        evaluate_checkpoint(tmp_path / "missing", num_resamples=0)
    with pytest.raises(ValueError, match="min_class_pixels .* got -3"):
        evaluate_checkpoint(tmp_path / "missing", min_class_pixels=-3)


def test_one_scene_split_reports_a_degenerate_interval(tmp_path, stub_segmenter):
    write_toy_dataset(tmp_path / "one", num_samples=3, seed=1, views_per_scene=3,
                      num_classes=NUM_CLASSES)
    metrics = evaluate_checkpoint(tmp_path / "one", split="all", num_resamples=50)
    assert metrics["num_scenes"] == 1 and metrics["interval_degenerate"]
    assert metrics["pixel_accuracy_ci"] == [pytest.approx(metrics["pixel_accuracy"])] * 2
    assert "degenerate: 1 scene" in format_metrics_table(metrics)


def test_eval_command_prints_the_intervals_and_writes_the_json(toy_dir, stub_segmenter, capsys,
                                                               tmp_path):
    out = tmp_path / "eval.json"
    code = segmentation_cli.main([
        "eval", "--data", str(toy_dir), "--split", "all", "--json", str(out), "--no-progress",
        "--min-class-pixels", "500", "--min-class-scenes", "6", "--bootstrap-resamples", "40",
        "--bootstrap-seed", "3"])
    assert code == 0
    metrics = json.loads(out.read_text())
    printed = capsys.readouterr().out
    assert metrics["thresholds"] == {"min_class_pixels": 500, "min_class_scenes": 6}
    assert metrics["bootstrap"]["num_resamples"] == 40 and metrics["bootstrap"]["seed"] == 3
    for key in ("pixel_accuracy_ci", "mean_iu_ci", "mean_iu_all_present", "per_class",
                "flagged_classes", "min_class_iu", "min_class_iu_class", "num_scenes"):
        assert key in metrics
    assert set(metrics["per_class"][0]) >= {"id", "name", "iu", "gt_pixels", "scenes", "too_few"}
    # Toy classes each occur in fewer than all 6 scenes: every item class is flagged, by name.
    flagged = [r["name"] for r in metrics["per_class"] if r["too_few"] and r["present"]]
    assert flagged and metrics["flagged_classes"] == flagged
    assert f"flagged (too few, left out of mean IU): {', '.join(flagged)}" in printed
    assert "95 % interval [" in printed and "6 scenes" in printed
    assert "GT pixels" in printed and "lowest unflagged class:" in printed


def test_eval_command_names_a_bad_resample_count(toy_dir, stub_segmenter, capsys):
    code = segmentation_cli.main(["eval", "--data", str(toy_dir), "--bootstrap-resamples", "0",
                                  "--no-progress"])
    assert code == 2
    assert "num_resamples must be an integer >= 1, got 0" in capsys.readouterr().err
