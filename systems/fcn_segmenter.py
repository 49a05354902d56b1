"""FcnSegmenter: per-pixel class probabilities of the color image, as a Drake System.

A thin adapter over :class:`shelfpick.perception.segmenter.Segmenter` (or any object with a
``predict(rgb (H, W, 3) uint8) -> (H, W, N) float32`` method).

Ports:

* input ``color_image`` (ImageRgba8U);
* outputs ``probabilities`` ((H, W, N) float32 numpy array, rows sum to 1; abstract) and
  ``label_image`` (ImageLabel16I, the argmax).

When the order lists what the bin holds (``allowed_labels``), both outputs are restricted to those
items and the background (:func:`shelfpick.perception.label_prior.restrict_to_labels`).

The network runs in one cache entry whose only prerequisite is the input port: both outputs
share it, Drake recomputes it only when the color image changes, and nothing runs unless an
output is evaluated (e.g. only when the map fusion fuses a frame).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.systems.framework import Context, LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageLabel16I, ImageRgba8U

from shelfpick.models.catalog import NUM_CLASSES
from shelfpick.perception.camera_model import label_image_to_probabilities
from shelfpick.perception.label_prior import allowed_label_mask, restrict_to_labels
from shelfpick.perception.segmenter import Segmenter
from shelfpick.stage_timer import stage


class FcnSegmenter(LeafSystem):
    """Segments each color frame with an FCN.

    Args:
        predictor: An object with ``predict(rgb) -> (H, W, N)``; None builds a
            ``Segmenter(checkpoint_path, num_threads)``.
        checkpoint_path: The checkpoint for the default ``Segmenter`` (None: the shipped one).
        num_threads: torch threads for the default ``Segmenter``.
        num_classes: N, checked against every prediction.
        flip_average: For the default ``Segmenter``: average each frame with its mirror.
        allowed_labels: The labels besides the background that the pixels used can show (the
            target bin's contents, from the order; the map fuses nothing outside the bin, the
            place check nothing outside the tote); None allows every label.

    Raises:
        ValueError: when ``predictor`` has no ``predict`` method, ``num_classes`` < 1, or an
            allowed label is out of range.
    """

    def __init__(
        self,
        predictor=None,
        checkpoint_path: str | Path | None = None,
        num_threads: int = 2,
        num_classes: int = NUM_CLASSES,
        flip_average: bool = False,
        allowed_labels: Sequence[int] | None = None,
    ):
        super().__init__()
        if int(num_classes) != num_classes or num_classes < 1:
            raise ValueError(f"num_classes must be a positive integer, got {num_classes}")
        self._allowed = (
            None if allowed_labels is None else allowed_label_mask(allowed_labels, num_classes)
        )
        if predictor is None:
            predictor = Segmenter(checkpoint_path, num_threads=num_threads,
                                  expected_num_classes=int(num_classes),
                                  flip_average=flip_average)
        if not callable(getattr(predictor, "predict", None)):
            raise ValueError(f"predictor {predictor!r} has no predict(rgb) method")
        self._predictor = predictor
        self._num_classes = int(num_classes)
        self._color_port = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U())
        )
        self._probabilities_cache = self.DeclareCacheEntry(
            "probabilities",
            ValueProducer(
                allocate=lambda: Value[object](np.zeros((0, 0, self._num_classes), np.float32)),
                calc=self._calc_probabilities_cache,
            ),
            {self._color_port.ticket()},
        )
        self.DeclareAbstractOutputPort(
            "probabilities",
            lambda: Value[object](np.zeros((0, 0, self._num_classes), np.float32)),
            self._calc_probabilities,
            prerequisites_of_calc={self._probabilities_cache.ticket()},
        )
        self.DeclareAbstractOutputPort(
            "label_image",
            lambda: AbstractValue.Make(ImageLabel16I()),
            self._calc_label_image,
            prerequisites_of_calc={self._probabilities_cache.ticket()},
        )
        self.predictions = 0
        """How many times the network ran (for tests and benchmarks; not state)."""
        # The last frame's digest and probabilities. Drake recomputes the cache whenever the
        # source's state is rewritten, also when it holds the same frame (a sensor sampling on
        # demand); the network is deterministic, so an identical frame reuses the result.
        self._last: tuple[bytes, np.ndarray] | None = None

    @property
    def predictor(self):
        return self._predictor

    def _calc_probabilities_cache(self, context: Context, value) -> None:
        color = self._color_port.Eval(context)
        if color.width() == 0 or color.height() == 0:
            raise ValueError(
                f"FcnSegmenter got an empty color_image ({color.width()}x{color.height()})"
            )
        digest = hashlib.blake2b(np.ascontiguousarray(color.data), digest_size=16).digest()
        if self._last is not None and self._last[0] == digest:
            value.set_value(self._last[1])
            return
        with stage("fcn"):
            probabilities = np.asarray(self._predictor.predict(color.data[:, :, :3]))
        expected = (color.height(), color.width(), self._num_classes)
        if probabilities.shape != expected:
            raise ValueError(
                f"predictor returned probabilities of shape {probabilities.shape}, expected "
                f"{expected}"
            )
        self.predictions += 1
        probabilities = np.ascontiguousarray(probabilities, dtype=np.float32)
        if self._allowed is not None:
            probabilities = restrict_to_labels(probabilities, self._allowed)
        probabilities.flags.writeable = False  # shared by every reuse
        self._last = (digest, probabilities)
        value.set_value(probabilities)

    def _calc_probabilities(self, context: Context, output) -> None:
        output.set_value(self._probabilities_cache.Eval(context))

    def _calc_label_image(self, context: Context, output) -> None:
        probabilities = self._probabilities_cache.Eval(context)
        height, width = probabilities.shape[:2]
        image = ImageLabel16I(width, height)
        image.mutable_data[:, :, 0] = np.argmax(probabilities, axis=2).astype(np.int16)
        output.set_value(image)


class OracleSegmenter(LeafSystem):
    """The oracle: a stand-in segmenter for measurement, probabilities from the renderer's label
    image (``--segmenter oracle``).

    Each pixel's true label gets ``true_label_probability`` and the other classes share the
    rest (``label_image_to_probabilities``). Reads the renderer's labels, so only measurement
    code (ablations of the map fusion that must not depend on the network) may use it.

    Ports: input ``label_image`` (ImageLabel16I of catalog ids 0..N-1); output
    ``probabilities`` ((H, W, N) float32), cached on the input.
    """

    def __init__(self, num_classes: int = NUM_CLASSES, true_label_probability: float = 0.9):
        super().__init__()
        self._num_classes = int(num_classes)
        self._true_label_probability = float(true_label_probability)
        if not 1.0 / num_classes <= true_label_probability <= 1.0:
            raise ValueError(
                f"true_label_probability must be in [1/num_classes, 1], got "
                f"{true_label_probability}"
            )
        self._label_port = self.DeclareAbstractInputPort(
            "label_image", AbstractValue.Make(ImageLabel16I())
        )
        self.DeclareAbstractOutputPort(
            "probabilities",
            lambda: Value[object](np.zeros((0, 0, self._num_classes), np.float32)),
            self._calc_probabilities,
            prerequisites_of_calc={self._label_port.ticket()},
        )

    def _calc_probabilities(self, context: Context, output) -> None:
        labels = np.asarray(self._label_port.Eval(context).data)[:, :, 0]
        output.set_value(
            label_image_to_probabilities(labels, self._num_classes, self._true_label_probability)
        )
