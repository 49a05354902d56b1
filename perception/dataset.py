"""The on-disk segmentation dataset: writer, reader, train/validation split and a torch Dataset.

Format (``shelfpick-seg-v1``), one directory per dataset::

    meta.json             dataset header, written last (its presence marks a finished dataset):
                            format, seed, num_samples, image_size {width, height},
                            intrinsics {width, height, fx, fy, cx, cy} (pixels of stored images),
                            label_names (40, indexed by catalog id), split_rule,
                            split {train: [sample indices], val: [sample indices]}, generator {...}
    NNNNNN_color.png      RGB uint8 (H, W, 3) (stored as an ordinary 8-bit color PNG)
    NNNNNN_depth.png      depth, uint16 millimeters, 0 = no return (range 0..65.535 m)
    NNNNNN_label.png      uint8 (H, W) catalog ids 0..39 (0 = background: shelf, robot, empty)
    NNNNNN_meta.json      per sample: index, scene_index, view_index, intrinsics {..}, X_WC (4x4
                          row-major list, camera optical frame in world: +z forward, +x right,
                          +y down), bin (the bin the camera looks into), item_names / item_labels
                          (every item placed in the scene), plus generator details

``NNNNNN`` is the zero-padded sample index. Depth in millimeters as a 16-bit PNG is ~4x smaller than
float32 ``.npy`` and loses nothing that matters at 1 mm.

Split (8:2, deterministic, by scene): a sample is in ``val`` when ``scene_index % 5 == 4``, else in
``train``. All views of one scene share a split, so no validation scene was seen in training.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

FORMAT_NAME = "shelfpick-seg-v1"
SPLIT_RULE = "scene_index % 5 == 4 -> val, else train"
SPLITS = ("train", "val", "all")
_INDEX_DIGITS = 6


def split_for_scene(scene_index: int) -> str:
    """Returns ``"val"`` for every fifth scene (``scene_index % 5 == 4``), else ``"train"``."""
    if scene_index < 0:
        raise ValueError(f"scene_index must be >= 0, got {scene_index}")
    return "val" if scene_index % 5 == 4 else "train"


def sample_stem(index: int) -> str:
    """Returns the zero-padded file stem of sample ``index``, e.g. ``000042``."""
    if index < 0:
        raise ValueError(f"sample index must be >= 0, got {index}")
    return f"{index:0{_INDEX_DIGITS}d}"


@dataclasses.dataclass
class Sample:
    """One stored sample.

    Attributes:
        color: (H, W, 3) uint8 RGB.
        depth_m: (H, W) float32 meters, NaN where there is no return.
        label: (H, W) uint8 catalog ids.
        meta: the per-sample JSON dictionary.
    """

    color: np.ndarray
    depth_m: np.ndarray
    label: np.ndarray
    meta: dict


class DatasetWriter:
    """Writes samples into ``root`` and, on :meth:`finalize`, the header with the split.

    Args:
        root: Output directory (created; must not already hold a finished dataset).
        seed: The generation seed recorded in the header.
        image_size: ``(width, height)`` of every stored image.
        intrinsics: ``{"fx", "fy", "cx", "cy"}`` in pixels of the stored images.
        label_names: Class names indexed by label id.
        generator: Free-form description of how the data was made (recorded as is).
    """

    def __init__(self, root: str | Path, seed: int, image_size: tuple[int, int],
                 intrinsics: dict, label_names: tuple[str, ...] | list[str],
                 generator: dict | None = None):
        self.root = Path(root)
        width, height = (int(v) for v in image_size)
        if width <= 0 or height <= 0:
            raise ValueError(f"image_size must be positive (width, height), got {image_size}")
        missing = {"fx", "fy", "cx", "cy"} - set(intrinsics)
        if missing:
            raise ValueError(f"intrinsics lacks {sorted(missing)}")
        if (self.root / "meta.json").exists():
            raise ValueError(f"{self.root} already holds a dataset (meta.json exists)")
        self.root.mkdir(parents=True, exist_ok=True)
        self.seed = int(seed)
        self.width, self.height = width, height
        self.intrinsics = {"width": width, "height": height,
                           **{k: float(intrinsics[k]) for k in ("fx", "fy", "cx", "cy")}}
        self.label_names = list(label_names)
        self.generator = dict(generator or {})
        self._scene_of_sample: dict[int, int] = {}

    def write_sample(self, index: int, color: np.ndarray, depth_m: np.ndarray, label: np.ndarray,
                     meta: dict) -> None:
        """Writes the four files of sample ``index``.

        Args:
            index: Sample index (file stem).
            color: (H, W, 3) uint8 RGB.
            depth_m: (H, W) float depth in meters; NaN/inf/<=0 mean no return.
            label: (H, W) integer catalog ids in ``[0, len(label_names))``.
            meta: Per-sample dictionary; must hold ``scene_index`` (int) and ``X_WC`` (4x4).
        """
        shape = (self.height, self.width)
        color = np.asarray(color)
        if color.shape != shape + (3,) or color.dtype != np.uint8:
            raise ValueError(f"color must be uint8 {shape + (3,)}, got {color.dtype} {color.shape}")
        depth_m = np.asarray(depth_m, dtype=np.float64)
        if depth_m.shape != shape:
            raise ValueError(f"depth must be {shape}, got {depth_m.shape}")
        label = np.asarray(label)
        if label.shape != shape:
            raise ValueError(f"label must be {shape}, got {label.shape}")
        if label.size and (label.min() < 0 or label.max() >= len(self.label_names)):
            raise ValueError(
                f"label ids must be in [0, {len(self.label_names) - 1}], got "
                f"[{label.min()}, {label.max()}]"
            )
        if "scene_index" not in meta:
            raise ValueError("sample meta must hold 'scene_index'")
        X_WC = np.asarray(meta.get("X_WC", np.eye(4)), dtype=float)
        if X_WC.shape != (4, 4):
            raise ValueError(f"X_WC must be 4x4, got shape {X_WC.shape}")

        depth_mm = np.where(np.isfinite(depth_m) & (depth_m > 0), np.round(depth_m * 1000.0), 0)
        depth_mm = np.clip(depth_mm, 0, 65535).astype(np.uint16)
        stem = sample_stem(index)
        _imwrite(self.root / f"{stem}_color.png", cv2.cvtColor(color, cv2.COLOR_RGB2BGR))
        _imwrite(self.root / f"{stem}_depth.png", depth_mm)
        _imwrite(self.root / f"{stem}_label.png", label.astype(np.uint8))
        record = {
            "index": int(index),
            "intrinsics": self.intrinsics,
            **meta,
            "X_WC": X_WC.tolist(),
        }
        _write_json(self.root / f"{stem}_meta.json", record)
        self._scene_of_sample[int(index)] = int(meta["scene_index"])

    def finalize(self) -> dict:
        """Writes ``meta.json`` (header + split) and returns it."""
        indices = sorted(self._scene_of_sample)
        split = {"train": [], "val": []}
        for index in indices:
            split[split_for_scene(self._scene_of_sample[index])].append(index)
        header = {
            "format": FORMAT_NAME,
            "seed": self.seed,
            "num_samples": len(indices),
            "image_size": {"width": self.width, "height": self.height},
            "intrinsics": self.intrinsics,
            "label_names": self.label_names,
            "split_rule": SPLIT_RULE,
            "split": split,
            "generator": self.generator,
        }
        _write_json(self.root / "meta.json", header)
        return header


def _imwrite(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def read_dataset_meta(root: str | Path) -> dict:
    """Returns the header ``meta.json`` of the dataset in ``root``.

    Raises:
        FileNotFoundError: naming the path when there is no finished dataset there.
        ValueError: when the header is not a shelfpick segmentation dataset.
    """
    path = Path(root) / "meta.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"no dataset header at {path} (generate it with `shelfpick dataset`)")
    header = json.loads(path.read_text())
    if header.get("format") != FORMAT_NAME:
        raise ValueError(f"{path}: format {header.get('format')!r} is not {FORMAT_NAME!r}")
    return header


def split_indices(header: dict, split: str) -> list[int]:
    """Returns the sample indices of ``split`` (``train``, ``val`` or ``all``)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    if split == "all":
        return sorted(header["split"]["train"] + header["split"]["val"])
    return list(header["split"][split])


def _imread(path: Path, flags: int) -> np.ndarray:
    image = cv2.imread(str(path), flags)
    if image is None:
        raise FileNotFoundError(f"missing or unreadable image {path}")
    return image


def read_color(root: str | Path, index: int) -> np.ndarray:
    """Returns the (H, W, 3) uint8 RGB image of sample ``index``."""
    bgr = _imread(Path(root) / f"{sample_stem(index)}_color.png", cv2.IMREAD_COLOR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_label(root: str | Path, index: int) -> np.ndarray:
    """Returns the (H, W) uint8 catalog-id image of sample ``index``."""
    return _imread(Path(root) / f"{sample_stem(index)}_label.png", cv2.IMREAD_UNCHANGED)


def read_sample_meta(root: str | Path, index: int) -> dict:
    """Returns the per-sample JSON dictionary of sample ``index``.

    Raises:
        FileNotFoundError: naming the path when the sample has no metadata file.
    """
    meta_path = Path(root) / f"{sample_stem(index)}_meta.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"missing sample metadata {meta_path}")
    return json.loads(meta_path.read_text())


def read_sample(root: str | Path, index: int) -> Sample:
    """Reads all four files of sample ``index``."""
    root = Path(root)
    stem = sample_stem(index)
    depth_mm = _imread(root / f"{stem}_depth.png", cv2.IMREAD_UNCHANGED)
    depth_m = depth_mm.astype(np.float32) / 1000.0
    depth_m[depth_mm == 0] = np.nan
    meta = read_sample_meta(root, index)
    return Sample(
        color=read_color(root, index),
        depth_m=depth_m,
        label=read_label(root, index),
        meta=meta,
    )


@dataclasses.dataclass
class AugmentConfig:
    """Training-time augmentation.

    Attributes:
        crop_size: ``(height, width)`` random crop, or None for the whole image.
        horizontal_flip: Flip left-right with probability 0.5.
        brightness: Max relative brightness change (0.2 -> factor in [0.8, 1.2]).
        contrast: Max relative contrast change.
        saturation: Max relative saturation change.
    """

    crop_size: tuple[int, int] | None = None
    horizontal_flip: bool = True
    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2


def color_jitter(rgb: np.ndarray, rng: np.random.Generator, brightness: float, contrast: float,
                 saturation: float) -> np.ndarray:
    """Returns ``rgb`` (uint8) with random brightness, contrast and saturation factors applied."""
    image = rgb.astype(np.float32)
    if saturation > 0:
        gray = image @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
        factor = rng.uniform(1 - saturation, 1 + saturation)
        image = gray[..., None] + factor * (image - gray[..., None])
    if contrast > 0:
        factor = rng.uniform(1 - contrast, 1 + contrast)
        image = image.mean() + factor * (image - image.mean())
    if brightness > 0:
        image = image * rng.uniform(1 - brightness, 1 + brightness)
    return np.clip(image, 0, 255).astype(np.uint8)


class SegmentationDataset(Dataset):
    """A torch Dataset over one split of ``(rgb float (3, H, W) in [0, 1], label long (H, W))``.

    Args:
        root: Dataset directory.
        split: ``train``, ``val`` or ``all``.
        augment: Augmentation, or None for the stored images as they are.
        seed: Seed of the augmentation random stream.
        cache: Keep decoded images in memory (a 320x240 sample is ~300 kB).
    """

    def __init__(self, root: str | Path, split: str = "train", augment: AugmentConfig | None = None,
                 seed: int = 0, cache: bool = True):
        self.root = Path(root)
        self.header = read_dataset_meta(self.root)
        self.indices = split_indices(self.header, split)
        self.split = split
        self.augment = augment
        self.rng = np.random.default_rng(seed)
        self.cache = cache
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        height = self.header["image_size"]["height"]
        width = self.header["image_size"]["width"]
        if augment is not None and augment.crop_size is not None:
            crop_h, crop_w = augment.crop_size
            if not (0 < crop_h <= height and 0 < crop_w <= width):
                raise ValueError(
                    f"crop_size {augment.crop_size} must fit the {height}x{width} images"
                )

    def __len__(self) -> int:
        return len(self.indices)

    def load(self, position: int) -> tuple[np.ndarray, np.ndarray]:
        """Returns the stored (rgb uint8, label uint8) of the split's ``position``-th sample."""
        index = self.indices[position]
        if index in self._cache:
            return self._cache[index]
        pair = (read_color(self.root, index), read_label(self.root, index))
        if self.cache:
            self._cache[index] = pair
        return pair

    def __getitem__(self, position: int) -> tuple[torch.Tensor, torch.Tensor]:
        rgb, label = self.load(position)
        if self.augment is not None:
            rgb, label = self._augment(rgb, label)
        rgb_t = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float() / 255.0
        label_t = torch.from_numpy(np.ascontiguousarray(label)).long()
        return rgb_t, label_t

    def _augment(self, rgb: np.ndarray, label: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        config = self.augment
        if config.crop_size is not None:
            crop_h, crop_w = config.crop_size
            top = int(self.rng.integers(0, rgb.shape[0] - crop_h + 1))
            left = int(self.rng.integers(0, rgb.shape[1] - crop_w + 1))
            rgb = rgb[top:top + crop_h, left:left + crop_w]
            label = label[top:top + crop_h, left:left + crop_w]
        if config.horizontal_flip and self.rng.random() < 0.5:
            rgb = rgb[:, ::-1]
            label = label[:, ::-1]
        if config.brightness or config.contrast or config.saturation:
            rgb = color_jitter(rgb, self.rng, config.brightness, config.contrast,
                               config.saturation)
        return rgb, label


def write_toy_dataset(root: str | Path, num_samples: int, seed: int = 0,
                      image_size: tuple[int, int] = (64, 48), num_classes: int = 5,
                      views_per_scene: int = 1) -> dict:
    """Writes a synthetic dataset of flat colored rectangles on a gray background (for tests).

    Class k >= 1 is a rectangle of a fixed, distinct color, so a network can learn it quickly.
    Returns the header.
    """
    if num_samples < 1:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    width, height = image_size
    rng = np.random.default_rng(seed)
    palette = np.array(
        [[128, 128, 128], [220, 40, 40], [40, 200, 60], [40, 70, 220], [230, 210, 40],
         [200, 60, 200], [40, 200, 200], [250, 150, 30]], dtype=np.uint8)
    if num_classes > len(palette):
        raise ValueError(f"num_classes must be <= {len(palette)}, got {num_classes}")
    names = [f"class_{k}" for k in range(num_classes)]
    names[0] = "__background__"
    writer = DatasetWriter(root, seed, image_size, {"fx": width, "fy": width, "cx": width / 2,
                                                    "cy": height / 2}, names,
                           generator={"kind": "toy rectangles"})
    for index in range(num_samples):
        label = np.zeros((height, width), dtype=np.uint8)
        for class_id in rng.permutation(np.arange(1, num_classes))[: rng.integers(1, num_classes)]:
            w = int(rng.integers(width // 6, width // 2))
            h = int(rng.integers(height // 6, height // 2))
            x = int(rng.integers(0, width - w))
            y = int(rng.integers(0, height - h))
            label[y:y + h, x:x + w] = class_id
        color = palette[label].astype(np.int16) + rng.integers(-12, 13, (height, width, 3))
        depth = np.full((height, width), 1.0, dtype=np.float32)
        writer.write_sample(index, np.clip(color, 0, 255).astype(np.uint8), depth, label,
                            {"scene_index": index // views_per_scene, "bin": "bin_A",
                             "item_names": [], "X_WC": np.eye(4)})
    return writer.finalize()
