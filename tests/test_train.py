"""Tests for training (a tiny run on a synthetic dataset)."""

import json

import pytest
import torch

from shelfpick.perception.dataset import write_toy_dataset
from shelfpick.perception.train import TrainConfig, git_revision, train


def test_tiny_training_run_lowers_the_loss_and_writes_checkpoints(tmp_path):
    write_toy_dataset(tmp_path / "data", 20, image_size=(48, 40), num_classes=5)
    config = TrainConfig(data_dir=str(tmp_path / "data"), out_dir=str(tmp_path / "run"),
                         model="fcn8s", width=0.125, iters=40, batch_size=4, crop_size=(32, 32),
                         lr=3e-3, val_every=10, seed=0)
    summary = train(config, progress=False)
    history = summary["history"]
    assert [h["iteration"] for h in history] == [10, 20, 30, 40]
    assert history[-1]["train_loss"] < 0.7 * history[0]["train_loss"]
    assert history[-1]["val_loss"] < history[0]["val_loss"]
    run = tmp_path / "run"
    for name in ("best.pt", "last.pt", "history.json", "learning_curve.png", "train.log",
                 "summary.json"):
        assert (run / name).is_file(), name
    checkpoint = torch.load(run / "best.pt", weights_only=True)
    assert {"model_state", "optimizer_state", "iteration", "config", "git_revision",
            "val_metrics"} <= set(checkpoint)
    assert checkpoint["config"]["model"] == "fcn8s"
    assert checkpoint["config"]["width"] == 0.125
    assert checkpoint["config"]["num_classes"] == 40
    assert checkpoint["config"]["image_size"] == {"width": 48, "height": 40}
    best_iu = max(h["val_mean_iu"] for h in history)
    assert checkpoint["val_metrics"]["mean_iu"] == pytest.approx(best_iu)
    assert len(json.loads((run / "history.json").read_text())) == 4
    assert isinstance(git_revision(), str)


def test_bad_config_names_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"^TrainConfig\.model must be one of .*, got 'unet'"):
        train(TrainConfig(data_dir="x", out_dir="y", model="unet"), progress=False)
    with pytest.raises(ValueError, match=r"^TrainConfig\.lr must be > 0, got 0\.0"):
        train(TrainConfig(data_dir="x", out_dir="y", lr=0.0), progress=False)
    with pytest.raises(FileNotFoundError, match="meta.json"):
        train(TrainConfig(data_dir=str(tmp_path / "none"), out_dir=str(tmp_path / "o")),
              progress=False)


def test_several_datasets_are_concatenated(tmp_path):
    write_toy_dataset(tmp_path / "a", 10, image_size=(48, 40), num_classes=5)
    write_toy_dataset(tmp_path / "b", 15, image_size=(48, 40), num_classes=5)
    config = TrainConfig(data_dir=str(tmp_path / "a"), extra_data_dirs=[str(tmp_path / "b")],
                         out_dir=str(tmp_path / "run"), model="fcn8s", width=0.125, iters=4,
                         batch_size=4, crop_size=(32, 32), val_every=4, seed=0)
    train(config, progress=False)
    checkpoint = torch.load(tmp_path / "run" / "best.pt", weights_only=True)
    assert checkpoint["config"]["dataset_num_samples"] == 25
    assert len(checkpoint["config"]["dataset_seeds"]) == 2
    log = (tmp_path / "run" / "train.log").read_text()
    assert f"from {tmp_path / 'a'}, {tmp_path / 'b'}" in log


def test_datasets_of_different_image_sizes_are_refused(tmp_path):
    write_toy_dataset(tmp_path / "a", 10, image_size=(48, 40), num_classes=5)
    write_toy_dataset(tmp_path / "b", 10, image_size=(64, 48), num_classes=5)
    config = TrainConfig(data_dir=str(tmp_path / "a"), extra_data_dirs=[str(tmp_path / "b")],
                         out_dir=str(tmp_path / "run"), width=0.125, iters=4, batch_size=4,
                         crop_size=(32, 32))
    with pytest.raises(ValueError, match="different image sizes"):
        train(config, progress=False)
