"""Tests for the Segmenter inference API and its checkpoint errors."""

import numpy as np
import pytest
import torch

from shelfpick.perception.fcn import create_model
from shelfpick.perception.segmenter import DEFAULT_CHECKPOINT, Segmenter, SegmenterError


def _save_checkpoint(path, num_classes=40, image_width=320, model="fcn8s"):
    torch.manual_seed(0)
    network = create_model(model, num_classes=num_classes, width=0.125)
    torch.save({
        "model_state": network.state_dict(),
        "optimizer_state": {},
        "iteration": 0,
        "config": {"model": model, "width": 0.125, "num_classes": num_classes,
                   "image_size": {"width": image_width, "height": image_width * 3 // 4}},
        "git_revision": "unknown",
        "val_metrics": {},
    }, path)
    return path


@pytest.mark.parametrize("model", ["fcn32s", "fcn8s"])
def test_predict_gives_normalized_probabilities_for_odd_sizes(tmp_path, model):
    path = _save_checkpoint(tmp_path / "net.pt", model=model)
    segmenter = Segmenter(path, num_threads=1)
    rgb = np.random.default_rng(0).integers(0, 256, (97, 131, 3), dtype=np.uint8)
    probabilities = segmenter.predict(rgb)
    assert probabilities.shape == (97, 131, 40)
    assert probabilities.dtype == np.float32
    np.testing.assert_allclose(probabilities.sum(axis=2), 1.0, atol=1e-5)
    assert probabilities.min() >= 0.0
    assert segmenter.predict_labels(rgb).shape == (97, 131)


def test_inference_scale_follows_training_width(tmp_path):
    segmenter = Segmenter(_save_checkpoint(tmp_path / "net.pt", image_width=320))
    assert segmenter.scale_for(640) == 0.5
    assert segmenter.scale_for(320) == 1.0
    forced = Segmenter(tmp_path / "net.pt", inference_scale=1.0)
    assert forced.scale_for(640) == 1.0
    # Running at half scale and upsampling gives the same shape as running at full scale.
    rgb = np.random.default_rng(1).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    assert Segmenter(tmp_path / "net.pt", inference_scale=0.5).predict(rgb).shape == (48, 64, 40)


def test_flip_average_is_the_mean_of_the_frame_and_its_mirror(tmp_path):
    path = _save_checkpoint(tmp_path / "net.pt", image_width=64)
    rgb = np.random.default_rng(2).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    plain = Segmenter(path, num_threads=1)
    averaged = Segmenter(path, num_threads=1, flip_average=True).predict(rgb)
    mirrored = plain.predict(np.ascontiguousarray(rgb[:, ::-1]))[:, ::-1]
    np.testing.assert_allclose(averaged, 0.5 * (plain.predict(rgb) + mirrored), atol=1e-5)
    np.testing.assert_allclose(averaged.sum(axis=2), 1.0, atol=1e-5)
    # Averaging with the mirror makes the output mirror-equivariant.
    np.testing.assert_allclose(
        Segmenter(path, num_threads=1, flip_average=True).predict(
            np.ascontiguousarray(rgb[:, ::-1]))[:, ::-1], averaged, atol=1e-5)


def test_missing_corrupt_and_wrong_checkpoints_name_the_file(tmp_path):
    missing = tmp_path / "missing.pt"
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        Segmenter(missing)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"this is not a checkpoint")
    with pytest.raises(SegmenterError, match="corrupt.pt"):
        Segmenter(corrupt)
    other = _save_checkpoint(tmp_path / "five_classes.pt", num_classes=5)
    with pytest.raises(SegmenterError, match="five_classes.pt.*5 classes"):
        Segmenter(other)
    not_ours = tmp_path / "dict.pt"
    torch.save({"weights": torch.zeros(3)}, not_ours)
    with pytest.raises(SegmenterError, match="dict.pt"):
        Segmenter(not_ours)
    assert issubclass(SegmenterError, ValueError)


def test_bad_image_is_rejected(tmp_path):
    segmenter = Segmenter(_save_checkpoint(tmp_path / "net.pt"))
    with pytest.raises(ValueError, match="uint8"):
        segmenter.predict(np.zeros((10, 10, 3), dtype=np.float32))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        segmenter.predict(np.zeros((10, 10), dtype=np.uint8))


def test_shipped_default_checkpoint_loads_and_segments_a_full_frame():
    assert DEFAULT_CHECKPOINT.is_file(), f"missing shipped checkpoint {DEFAULT_CHECKPOINT}"
    assert DEFAULT_CHECKPOINT.stat().st_size <= 20 * 1024 * 1024
    segmenter = Segmenter()
    assert segmenter.num_classes == 40
    assert segmenter.config["model"] == "fcn8s"
    # Recorded by the evaluation on the training datasets' validation splits (MODEL_CARD.md).
    assert segmenter.val_metrics["pixel_accuracy"] >= 0.95
    assert segmenter.val_metrics["num_images"] >= 200
    probabilities = segmenter.predict(np.full((480, 640, 3), 128, dtype=np.uint8))
    assert probabilities.shape == (480, 640, 40)
    np.testing.assert_allclose(probabilities.sum(axis=2), 1.0, atol=1e-4)


def test_shipped_default_checkpoint_meets_the_accuracy_and_mean_iu_goals():
    # Recorded in the checkpoint by the evaluations of MODEL_CARD.md: the whole validation splits
    # of the training datasets, and a test set rendered with a seed never used in training.
    segmenter = Segmenter()
    assert segmenter.val_metrics["mean_iu"] >= 0.60
    test_metrics = torch.load(DEFAULT_CHECKPOINT, weights_only=True)["test_metrics"]
    assert test_metrics["num_images"] >= 200
    assert test_metrics["pixel_accuracy"] >= 0.95
    assert test_metrics["mean_iu"] >= 0.60
