"""Inference API: one RGB frame in, per-pixel class probabilities out.

``Segmenter(checkpoint_path=None)`` loads a training checkpoint (None = the shipped default in
``perception/checkpoints/``) and ``predict(rgb)`` returns ``(H, W, num_classes)`` float32 softmax
probabilities for an ``(H, W, 3)`` uint8 frame of any size.

Scale: an FCN works at any size, but it learned items at the training images' scale. With
``inference_scale=None`` (default) the frame is resized so its width equals the training image
width (a 640x480 head-camera frame becomes 320x240 for a network trained at 320x240, area
interpolation), the network and its softmax run there, and the probabilities are upsampled
bilinearly back to H x W. Pass a float to force a scale (1.0 = run at the input resolution).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from shelfpick.models.catalog import NUM_CLASSES
from shelfpick.perception.fcn import create_model

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
DEFAULT_CHECKPOINT = CHECKPOINT_DIR / "fcn_default.pt"


class SegmenterError(ValueError):
    """A checkpoint that cannot be used (corrupt, wrong format, wrong number of classes)."""


def load_checkpoint(path: str | Path) -> dict:
    """Loads a training checkpoint dictionary (tensors only, no pickled code).

    Raises:
        FileNotFoundError: naming the path when it does not exist.
        SegmenterError: naming the path when it is not a readable shelfpick checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"segmentation checkpoint not found: {path}")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    # torch.load raises many unrelated exception kinds on junk bytes (even IndexError).
    except Exception as error:
        raise SegmenterError(f"corrupt or unreadable checkpoint {path}: {error}") from error
    if not isinstance(checkpoint, dict) or "model_state" not in checkpoint or "config" not in (
        checkpoint
    ):
        raise SegmenterError(f"{path} is not a shelfpick checkpoint (no model_state/config)")
    return checkpoint


def model_from_checkpoint(checkpoint: dict, path: str | Path = "<checkpoint>") -> torch.nn.Module:
    """Builds the network of ``checkpoint["config"]`` and loads its weights (eval mode)."""
    config = checkpoint["config"]
    try:
        model = create_model(
            config["model"], num_classes=int(config["num_classes"]), width=float(config["width"]),
            fc6_kernel_size=int(config.get("fc6_kernel_size", 3)),
            batch_norm=bool(config.get("batch_norm", True)),
            dropout=float(config.get("dropout", 0.0)),
        )
        model.load_state_dict(checkpoint["model_state"])
    except (KeyError, ValueError, RuntimeError, TypeError) as error:
        raise SegmenterError(f"checkpoint {path} does not match its config: {error}") from error
    model.eval()
    return model


class Segmenter:
    """Per-pixel class probabilities from a trained FCN.

    Args:
        checkpoint_path: A training checkpoint; None = the shipped default.
        num_threads: torch intra-op threads used by :meth:`predict`.
        inference_scale: Resize factor applied before the network; None = match the training
            image width (see the module docstring).
        expected_num_classes: The checkpoint must predict this many classes.
        flip_average: Also run the mirrored frame and average the two probability maps
            (test-time augmentation: the net is trained with horizontal flips, so both halves are
            in-distribution; twice the network time, a steadier labelling of item edges).

    Raises:
        FileNotFoundError: the checkpoint does not exist (message names the path).
        SegmenterError: it is corrupt, or trained for another number of classes (names the path).
    """

    def __init__(self, checkpoint_path: str | Path | None = None, num_threads: int = 2,
                 inference_scale: float | None = None,
                 expected_num_classes: int = NUM_CLASSES, flip_average: bool = False):
        if inference_scale is not None and not inference_scale > 0:
            raise ValueError(f"inference_scale must be > 0, got {inference_scale}")
        if num_threads < 1:
            raise ValueError(f"num_threads must be >= 1, got {num_threads}")
        self.checkpoint_path = Path(checkpoint_path) if checkpoint_path else DEFAULT_CHECKPOINT
        checkpoint = load_checkpoint(self.checkpoint_path)
        config = checkpoint["config"]
        num_classes = int(config.get("num_classes", -1))
        if num_classes != expected_num_classes:
            raise SegmenterError(
                f"checkpoint {self.checkpoint_path} predicts {num_classes} classes, expected "
                f"{expected_num_classes}"
            )
        self.model = model_from_checkpoint(checkpoint, self.checkpoint_path)
        self.num_classes = num_classes
        self.config = config
        self.val_metrics = checkpoint.get("val_metrics", {})
        self.label_names = tuple(checkpoint.get("label_names", ()))
        image_size = config.get("image_size") or {}
        self.training_width = int(image_size.get("width", 0)) or None
        self.inference_scale = inference_scale
        self.num_threads = num_threads
        self.flip_average = flip_average

    def scale_for(self, width: int) -> float:
        """Returns the resize factor used for a frame ``width`` pixels wide."""
        if self.inference_scale is not None:
            return self.inference_scale
        if self.training_width is None:
            return 1.0
        return self.training_width / width

    def predict(self, rgb: np.ndarray) -> np.ndarray:
        """Returns (H, W, num_classes) float32 probabilities (each pixel's sum is 1).

        Args:
            rgb: (H, W, 3) uint8 RGB frame (an RGBA frame's alpha is dropped).

        Raises:
            ValueError: for anything else than an (H, W, 3|4) uint8 image.
        """
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] not in (3, 4) or rgb.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 image, got {rgb.dtype} {rgb.shape}")
        rgb = rgb[:, :, :3]
        height, width = rgb.shape[:2]
        if height < 1 or width < 1:
            raise ValueError(f"image must not be empty, got shape {rgb.shape}")
        scale = self.scale_for(width)
        net_w = max(1, int(round(width * scale)))
        net_h = max(1, int(round(height * scale)))
        if (net_w, net_h) != (width, height):
            interpolation = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
            rgb = cv2.resize(rgb, (net_w, net_h), interpolation=interpolation)
        previous_threads = torch.get_num_threads()
        torch.set_num_threads(self.num_threads)
        try:
            with torch.inference_mode():
                x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float()
                if self.flip_average:
                    x = torch.cat([x, torch.flip(x, dims=[3])])
                softmax = torch.softmax(self.model(x / 255.0), dim=1)
                if self.flip_average:
                    softmax = 0.5 * (softmax[:1] + torch.flip(softmax[1:], dims=[3]))
                probabilities = softmax[0].permute(1, 2, 0).contiguous()
        finally:
            torch.set_num_threads(previous_threads)
        probabilities = probabilities.numpy()
        if (net_w, net_h) != (width, height):
            # Bilinear weights are convex, so upsampled probabilities still sum to 1; doing it on
            # the (H, W, C) array with OpenCV is ~3x faster than interpolating logits in torch.
            probabilities = cv2.resize(probabilities, (width, height),
                                       interpolation=cv2.INTER_LINEAR)
            if probabilities.ndim == 2:  # OpenCV drops a single channel axis
                probabilities = probabilities[:, :, None]
            probabilities /= probabilities.sum(axis=2, keepdims=True)
        return probabilities

    def predict_labels(self, rgb: np.ndarray) -> np.ndarray:
        """Returns the (H, W) uint8 most probable label per pixel."""
        return self.predict(rgb).argmax(axis=2).astype(np.uint8)
