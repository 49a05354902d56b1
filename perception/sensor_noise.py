"""Sensor fault models of an RGB-D camera: the math behind ``systems.sensor_faults``.

Plain functions on numpy images, so each fault is unit-tested without a Diagram:

* dropped frames: :func:`frame_is_dropped` (the driver delivers nothing; the consumer keeps the
  last frame it got);
* depth noise growing with distance, sigma = k z^2: :func:`add_depth_noise`;
* missing depth on surfaces a structured-light sensor cannot see (transparent, mesh, black):
  :func:`drop_depth_on_labels`;
* a calibration offset in ``X_WC``: :func:`offset_camera_pose`.

RGB-depth desynchronisation is not here: it is the ``lag_frames`` of
``systems.camera_timing.RgbdTimingModel``, which the fault config only lengthens.

Randomness is a pure function of (scenario seed, frame index, fault stream):
:func:`frame_rng` gives each fault its own generator per frame, so turning one fault on or off
never changes the draws of another, and a run is reproducible bit for bit whatever the number of
times a port is evaluated.

(No ``from __future__ import annotations`` here: ``SensorFaultsConfig`` is loaded by
``yaml_load_typed`` as part of the scenario, which reads the field types at run time.)
"""

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

# Khoshelham & Oude Elberink, "Accuracy and Resolution of Kinect Depth Data for Indoor Mapping
# Applications", Sensors 12(2):1437-1454, 2012: the random depth error of the Kinect grows
# quadratically with distance and reaches about 4 cm at its 5 m maximum range, so
# sigma = k z^2 with k = 0.04 m / (5 m)^2 = 0.0016 /m (1.6 mm at 1 m, 0.4 mm at 0.5 m). Nguyen et
# al. (3DIMPVT 2012) fit 0.0012 + 0.0019 (z - 0.4)^2 m, i.e. 1.9 mm at 1 m: the same class.
KINECT_DEPTH_NOISE_K_PER_M = 0.0016

# Independent random streams per frame (see frame_rng).
STREAM_DROP = 0
STREAM_DEPTH_NOISE = 1
STREAM_MISSING_DEPTH = 2


@dataclasses.dataclass
class SensorFaultsConfig:
    """Sensor faults of the head RGB-D camera (all off by default); the scenario's ``faults:``.

    Attributes:
        dropped_frame_probability: Probability that the driver drops a frame (each frame drawn
            independently); the consumers keep the last delivered frame. In [0, 1).
        extra_rgb_depth_lag_frames: Frames the depth stream lags the color stream beyond the
            sensor's usual one frame (RGB-depth desynchronisation while moving).
        depth_noise_k_per_m: Depth noise sigma = k z^2 (Gaussian, per pixel); a Kinect-class
            sensor is ``KINECT_DEPTH_NOISE_K_PER_M`` (0.0016 /m). 0 turns it off.
        missing_depth_fraction: Fraction of the pixels of items flagged ``no_usable_depth`` in
            the catalog (transparent, mesh: the pencil cup, the water bottle, the dog bowl) that
            return no depth, drawn per pixel and frame. In [0, 1].
        missing_depth_on_dark_items: Apply ``missing_depth_fraction`` to the catalog's ``dark``
            items too (black surfaces absorb the projected pattern).
        calibration_translation_m: Error of the camera's extrinsic calibration: the reported
            ``X_WC`` is the true one times this offset, expressed in the camera frame (x right,
            y down, z forward).
        calibration_rpy_deg: The rotation of that offset (roll, pitch, yaw about the camera's
            axes, degrees).
    """

    dropped_frame_probability: float = 0.0
    extra_rgb_depth_lag_frames: int = 0
    depth_noise_k_per_m: float = 0.0
    missing_depth_fraction: float = 0.0
    missing_depth_on_dark_items: bool = False
    calibration_translation_m: list[float] = dataclasses.field(
        default_factory=lambda: [0.0, 0.0, 0.0]
    )
    calibration_rpy_deg: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])

    def validate(self, prefix: str = "SensorFaultsConfig") -> None:
        """Raises ValueError naming the first bad field (as ``prefix.field``) and its value."""
        p = self.dropped_frame_probability
        if not (math.isfinite(p) and 0.0 <= p < 1.0):
            raise ValueError(f"{prefix}.dropped_frame_probability must be in [0, 1), got {p!r}")
        lag = self.extra_rgb_depth_lag_frames
        if isinstance(lag, bool) or int(lag) != lag or not 0 <= lag <= 29:
            raise ValueError(
                f"{prefix}.extra_rgb_depth_lag_frames must be an integer in [0, 29], got {lag!r}"
            )
        k = self.depth_noise_k_per_m
        if not (math.isfinite(k) and 0.0 <= k <= 0.1):
            raise ValueError(f"{prefix}.depth_noise_k_per_m must be in [0, 0.1] /m, got {k!r}")
        fraction = self.missing_depth_fraction
        if not (math.isfinite(fraction) and 0.0 <= fraction <= 1.0):
            raise ValueError(
                f"{prefix}.missing_depth_fraction must be in [0, 1], got {fraction!r}"
            )
        if self.missing_depth_on_dark_items and fraction == 0:
            raise ValueError(
                f"{prefix}.missing_depth_on_dark_items is true but {prefix}."
                "missing_depth_fraction is 0: set the fraction of pixels that lose depth"
            )
        for field in ("calibration_translation_m", "calibration_rpy_deg"):
            values = list(getattr(self, field))
            if len(values) != 3 or not all(math.isfinite(float(v)) for v in values):
                raise ValueError(f"{prefix}.{field} must be 3 finite numbers, got {values!r}")
        if any(abs(float(v)) > 0.5 for v in self.calibration_translation_m):
            raise ValueError(
                f"{prefix}.calibration_translation_m must be within 0.5 m per axis, got "
                f"{list(self.calibration_translation_m)!r}"
            )
        if any(abs(float(v)) > 45.0 for v in self.calibration_rpy_deg):
            raise ValueError(
                f"{prefix}.calibration_rpy_deg must be within 45 deg per axis, got "
                f"{list(self.calibration_rpy_deg)!r}"
            )

    def has_calibration_offset(self) -> bool:
        return any(float(v) != 0.0 for v in (*self.calibration_translation_m,
                                               *self.calibration_rpy_deg))

    def frame_faults_active(self) -> bool:
        """Whether any fault acts on the frames themselves (the SensorFaults system is needed);
        the lag is the timing model's."""
        return (
            self.dropped_frame_probability > 0
            or self.depth_noise_k_per_m > 0
            or self.missing_depth_fraction > 0
            or self.has_calibration_offset()
        )

    def any_active(self) -> bool:
        """Whether any fault is on."""
        return self.frame_faults_active() or self.extra_rgb_depth_lag_frames > 0


def frame_index(time_s: float, period_s: float) -> int:
    """The camera frame index of a sample at ``time_s`` (robust to float round-off at ticks)."""
    return int(math.floor(time_s / period_s + 1e-6))


def frame_rng(seed: int, index: int, stream: int) -> np.random.Generator:
    """The generator of one fault stream for one frame: a pure function of its three ints."""
    if index < 0:
        raise ValueError(f"frame index must be >= 0, got {index}")
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(index), int(stream)])


def frame_is_dropped(seed: int, index: int, probability: float) -> bool:
    """Whether frame ``index`` is dropped (one uniform draw of its own stream)."""
    if probability <= 0:
        return False
    return bool(frame_rng(seed, index, STREAM_DROP).random() < probability)


def _check_depth(depth: np.ndarray) -> np.ndarray:
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be an (H, W) image in meters, got shape {depth.shape}")
    return depth


def valid_depth_mask(depth: np.ndarray) -> np.ndarray:
    """Pixels with a return: finite and > 0 (NaN, inf, 0 and negatives mean no return)."""
    depth = _check_depth(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0)


def add_depth_noise(
    depth: np.ndarray, k_per_m: float, rng: np.random.Generator
) -> np.ndarray:
    """Returns ``depth`` plus Gaussian noise of standard deviation ``k_per_m * z**2`` per pixel.

    Pixels without a return stay as they are; a noisy value that falls to 0 or below becomes
    "no return" (NaN) rather than a negative depth.

    Args:
        depth: (H, W) float depth in meters.
        k_per_m: The quadratic coefficient (>= 0), e.g. ``KINECT_DEPTH_NOISE_K_PER_M``.
        rng: The frame's generator (:func:`frame_rng` with ``STREAM_DEPTH_NOISE``).
    """
    if not (math.isfinite(k_per_m) and k_per_m >= 0):
        raise ValueError(f"k_per_m must be >= 0, got {k_per_m!r}")
    depth = _check_depth(depth)
    noisy = np.array(depth, dtype=np.float32, copy=True)
    if k_per_m == 0:
        return noisy
    valid = valid_depth_mask(depth)
    z = noisy[valid].astype(np.float64)
    z_noisy = z + rng.standard_normal(z.shape) * (k_per_m * z * z)
    z_noisy[z_noisy <= 0] = np.nan
    noisy[valid] = z_noisy.astype(np.float32)
    return noisy


def drop_depth_on_labels(
    depth: np.ndarray,
    labels: np.ndarray,
    label_ids,
    fraction: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Returns ``depth`` with a ``fraction`` of the pixels labelled one of ``label_ids`` set to
    NaN (no return), drawn per pixel.

    Args:
        depth: (H, W) float depth in meters.
        labels: (H, W) integer catalog labels of the same pixels (the renderer's label image:
            this is sensor simulation, not perception).
        label_ids: The labels whose surfaces lose depth.
        fraction: In [0, 1]; 1 removes every such pixel.
        rng: The frame's generator (:func:`frame_rng` with ``STREAM_MISSING_DEPTH``).
    """
    if not (math.isfinite(fraction) and 0.0 <= fraction <= 1.0):
        raise ValueError(f"fraction must be in [0, 1], got {fraction!r}")
    depth = _check_depth(depth)
    labels = np.asarray(labels)
    if labels.ndim == 3 and labels.shape[2] == 1:
        labels = labels[:, :, 0]
    if labels.shape != depth.shape:
        raise ValueError(
            f"label image shape {labels.shape} does not match depth image shape {depth.shape}"
        )
    result = np.array(depth, dtype=np.float32, copy=True)
    ids = np.asarray(list(label_ids), dtype=np.int64)
    if fraction == 0 or ids.size == 0:
        return result
    on_surface = np.isin(labels, ids)
    # One draw per pixel of the whole image, so a pixel's draw does not depend on the others.
    missing = on_surface & (rng.random(depth.shape) < fraction)
    result[missing] = np.nan
    return result


def offset_camera_pose(
    X_WC: RigidTransform, translation_m, rpy_deg
) -> RigidTransform:
    """The pose a miscalibrated camera reports: ``X_WC * X_CCreported`` with the offset given in
    the camera frame (translation in meters, roll-pitch-yaw in degrees)."""
    translation = np.asarray(translation_m, dtype=float)
    rpy = np.asarray(rpy_deg, dtype=float)
    if translation.shape != (3,) or rpy.shape != (3,):
        raise ValueError(
            f"translation_m and rpy_deg need 3 numbers each, got {translation_m!r}, {rpy_deg!r}"
        )
    if not (np.all(np.isfinite(translation)) and np.all(np.isfinite(rpy))):
        raise ValueError(f"the calibration offset must be finite, got {translation_m!r}, "
                         f"{rpy_deg!r}")
    X_CCreported = RigidTransform(RollPitchYaw(np.deg2rad(rpy)), translation)
    return X_WC @ X_CCreported
