"""Tests for the dataset format, split, torch Dataset, and Drake dataset generation."""

import json

import numpy as np
import pytest
import torch

from shelfpick.perception.dataset import (
    AugmentConfig,
    DatasetWriter,
    SegmentationDataset,
    read_dataset_meta,
    read_sample,
    split_for_scene,
    split_indices,
    write_toy_dataset,
)
from shelfpick.perception.dataset_sampling import GenerationConfig
from shelfpick.scenarios.dataset_generation import generate_dataset

INTRINSICS = {"fx": 50.0, "fy": 50.0, "cx": 15.5, "cy": 11.5}


def _writer(root, **kwargs):
    return DatasetWriter(root, seed=7, image_size=(32, 24), intrinsics=INTRINSICS,
                         label_names=[f"c{k}" for k in range(40)], **kwargs)


def test_writer_reader_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    color = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 2.0, (24, 32)).astype(np.float32)
    depth[0, 0] = np.nan  # no return
    label = rng.integers(0, 40, (24, 32)).astype(np.uint8)
    X_WC = np.eye(4)
    X_WC[:3, 3] = [1.0, 0.2, 1.4]
    writer = _writer(tmp_path)
    writer.write_sample(3, color, depth, label, {"scene_index": 0, "X_WC": X_WC, "bin": "bin_H",
                                                 "item_names": ["crayola_24_ct"]})
    header = writer.finalize()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "000003_color.png", "000003_depth.png", "000003_label.png", "000003_meta.json",
        "meta.json"]
    sample = read_sample(tmp_path, 3)
    np.testing.assert_array_equal(sample.color, color)
    np.testing.assert_array_equal(sample.label, label)
    assert np.isnan(sample.depth_m[0, 0])
    np.testing.assert_allclose(sample.depth_m[1:], depth[1:], atol=0.0005 + 1e-6)  # 1 mm steps
    np.testing.assert_allclose(sample.meta["X_WC"], X_WC)
    assert sample.meta["intrinsics"] == {"width": 32, "height": 24, **INTRINSICS}
    assert sample.meta["bin"] == "bin_H"
    assert read_dataset_meta(tmp_path) == header
    assert header["seed"] == 7 and header["num_samples"] == 1
    assert header["image_size"] == {"width": 32, "height": 24}


def test_split_is_by_scene_deterministic_and_8_to_2(tmp_path):
    assert [split_for_scene(s) for s in range(6)] == ["train"] * 4 + ["val", "train"]
    header = write_toy_dataset(tmp_path, 30, image_size=(16, 16), views_per_scene=3)
    # 10 scenes of 3 views: scenes 4 and 9 (samples 12-14 and 27-29) are validation.
    assert header["split"]["val"] == [12, 13, 14, 27, 28, 29]
    assert len(header["split"]["train"]) == 24
    assert split_indices(header, "all") == list(range(30))
    with pytest.raises(ValueError, match="'test'"):
        split_indices(header, "test")


def test_writer_rejects_bad_input(tmp_path):
    writer = _writer(tmp_path)
    good = (np.zeros((24, 32, 3), np.uint8), np.ones((24, 32)), np.zeros((24, 32), np.uint8))
    with pytest.raises(ValueError, match="color"):
        writer.write_sample(0, np.zeros((24, 31, 3), np.uint8), *good[1:], {"scene_index": 0})
    with pytest.raises(ValueError, match=r"label ids must be in \[0, 39\]"):
        writer.write_sample(0, *good[:2], np.full((24, 32), 40), {"scene_index": 0})
    with pytest.raises(ValueError, match="scene_index"):
        writer.write_sample(0, *good, {})
    writer.write_sample(0, *good, {"scene_index": 0})
    writer.finalize()
    with pytest.raises(ValueError, match="already holds a dataset"):
        _writer(tmp_path)
    with pytest.raises(FileNotFoundError, match="meta.json"):
        read_dataset_meta(tmp_path / "nothing")


def test_torch_dataset_items_and_augmentation(tmp_path):
    write_toy_dataset(tmp_path, 10, image_size=(40, 30))
    plain = SegmentationDataset(tmp_path, "train")
    assert len(plain) == 8 and len(SegmentationDataset(tmp_path, "val")) == 2
    rgb, label = plain[0]
    assert rgb.shape == (3, 30, 40) and rgb.dtype == torch.float32
    assert 0.0 <= float(rgb.min()) and float(rgb.max()) <= 1.0
    assert label.shape == (30, 40) and label.dtype == torch.int64
    # Flip-only augmentation keeps label and image aligned: a pixel's class keeps its color.
    flipping = SegmentationDataset(tmp_path, "train", seed=1, augment=AugmentConfig(
        crop_size=(20, 24), brightness=0, contrast=0, saturation=0))
    stored_rgb, stored_label = flipping.load(0)
    for _ in range(6):
        rgb, label = flipping[0]
        assert rgb.shape == (3, 20, 24) and label.shape == (20, 24)
        for class_id in torch.unique(label).tolist():
            stored_mean = stored_rgb[stored_label == class_id].mean(axis=0) / 255.0
            crop_mean = rgb.permute(1, 2, 0)[label == class_id].mean(dim=0).numpy()
            np.testing.assert_allclose(crop_mean, stored_mean, atol=0.06)
    with pytest.raises(ValueError, match="crop_size"):
        SegmentationDataset(tmp_path, augment=AugmentConfig(crop_size=(31, 10)))


def test_generation_is_deterministic_and_labels_hold_the_placed_items(tmp_path):
    config = GenerationConfig(num_images=2, seed=11, views_per_scene=2, width=160, height=120,
                              settle_time_s=0.3)
    for name in ("a", "b"):
        summary = generate_dataset(tmp_path / name, GenerationConfig(**vars(config)),
                                   progress=False)
        assert summary["num_images"] == 2
    for path in sorted((tmp_path / "a").iterdir()):
        assert path.read_bytes() == (tmp_path / "b" / path.name).read_bytes(), path.name
    header = read_dataset_meta(tmp_path / "a")
    assert header["image_size"] == {"width": 160, "height": 120}
    seen = set()
    for index in range(2):
        sample = read_sample(tmp_path / "a", index)
        assert sample.color.shape == (120, 160, 3)
        ids = set(np.unique(sample.label).tolist()) - {0}
        placed = set(sample.meta["item_labels"])
        assert ids, "no item visible"
        assert ids <= placed  # nothing but the scene's items carries an item id
        view_bin_labels = {
            label for label, name in zip(sample.meta["item_labels"], sample.meta["item_names"],
                                         strict=True)
            if name in sample.meta["bin_contents"][sample.meta["bin"]]}
        assert ids & view_bin_labels, "the viewed bin's items are not in the label image"
        assert np.isfinite(sample.depth_m).mean() > 0.5
        seen |= ids
    assert json.loads((tmp_path / "a" / "000000_meta.json").read_text())["scene_index"] == 0
