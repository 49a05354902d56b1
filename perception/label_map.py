"""The label occupancy grid map: a dense voxel grid over one shelf bin, log-odds per label.

This is the data structure of Wada et al. 2016's ``M_t = g(M_{t-1}, I_proba_t, C_t)``: a grid
bounded to a clip box (the inside of the target bin) with, per voxel, one log-odds value per label,
each an independent one-vs-rest occupancy ("occupied by label k") as the authors'
LabelOccupancyOcTree keeps it, or a single channel for the target label only. The update rule
lives in :mod:`shelfpick.perception.map_integrator`; this module holds the storage, the geometry,
the queries and save/load.

Geometry. The clip box frame ``Box`` sits at the box center with its axes along the box edges; the
box spans ``[-size_m/2, size_m/2)``. Voxel ``(i, j, k)`` covers
``[-size_m/2 + (i, j, k) * voxel_size_m, ... + voxel_size_m)`` in Box, so the grid starts at the box
corner and has ``ceil(size_m / voxel_size_m)`` voxels per axis (the last layer overhangs the box
when the size is not a multiple of the voxel size; points outside the box are still ignored).
Flat voxel indices are C-order over ``(nx, ny, nz)``.

Storage is dense, proportional to the clip box: (V, C) float32 log-odds with C = 40 (all labels)
or 1 (target only), a (V,) float32 miss shift, plus uint16 bookkeeping counters: 250 bytes per
voxel with 40 labels (81 MB for the 0.45 x 0.30 x 0.30 m bin at 5 mm, 10 MB at 10 mm), 16 bytes
with one (648 MB allocated at 1 mm). Arrays are allocated with ``np.zeros``, whose pages the OS
maps lazily, so the resident memory grows with what the sensor touched: a 1 mm target-only map
of that bin added 242 MB of resident memory over 12 frames (the bin floor touches every page of
the log-odds and hit counts; the miss shift is never written without carving). The hit
integration also keeps a (V,) int32 scratch (:meth:`LabelOccupancyMap.voxel_scratch`, 4 bytes
per voxel, allocated at the first hit and likewise resident only where points fell: 162 MB
allocated at 1 mm, about as much resident as the log-odds). Float16 or int8 log-odds were not
taken: at 3.5 float16 rounds by 2e-3 per update, so the rule would drift. Sparse blocks were not
tried. 40 labels at 1 mm (6.5 GB) is not a configuration to use.

Occupancy. A voxel is occupied by label k when its log-odds for k is the largest of its labels and
is > 0. A voxel occupied by no label gets :data:`NO_LABEL` (-1) from :meth:`label_grid` (0 is the
background class, a real label).
"""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from shelfpick.models.catalog import item_by_label
from shelfpick.perception.camera_model import as_pose_matrix, invert_pose

NO_LABEL = -1
"""What :meth:`LabelOccupancyMap.label_grid` holds for voxels occupied by no label."""

MIN_VOXEL_SIZE_M = 0.001
MAX_VOXEL_SIZE_M = 0.01
COUNT_MAX = np.iinfo(np.uint16).max
MAX_MAP_BYTES = 4 * 2**30
"""Largest map allocation accepted (40 labels at 1 mm over a bin would need 6.5 GB)."""
_FILE_FORMAT_VERSION = 1


def logit(p):
    """Returns ``log(p / (1 - p))``."""
    p = np.asarray(p, dtype=np.float64)
    return np.log(p) - np.log1p(-p)


@dataclasses.dataclass
class LabelMapConfig:
    """Settings of a label occupancy map and of its integration.

    Loadable with ``pydrake.common.yaml.yaml_load_typed``; :meth:`validate` runs when a map is
    built from it.

    Attributes:
        voxel_size_m: Voxel edge length, in [0.001, 0.01] m.
        num_labels: N, the classes of the probability images (0 is background).
        target_label: None for a one-vs-rest log-odds per label (N channels); a label id for a
            target-only map that keeps one channel fed with that label's probability.
        p_min: Lower clamp of each voxel's occupancy probability (OctoMap's 0.12).
        p_max: Upper clamp (OctoMap's 0.97).
        p_miss: Probability of a miss: carved voxels get ``logit(p_miss)`` on every label.
        carve_free_space: Whether voxels seen in front of a return are carved (missed).
        carve_margin_voxels: A voxel is free when its depth along the pixel ray is smaller than the
            measured depth minus this many voxel sizes (keeps the surface voxel from being carved).
        min_depth_m: Returns at or below this depth are ignored.
        max_depth_m: Returns beyond this depth are ignored (the sensor's range).
        track_shadows: Whether integration records, per voxel and label, how often the voxel's
            center lay behind a return of that label (within ``shadow_thickness_m``): the
            evidence that :mod:`shelfpick.perception.solid_completion` fills interiors from.
            Like carving, it costs one projective pass over the grid per frame.
        shadow_thickness_m: How far behind a labelled return a voxel still counts as shadowed:
            the largest depth of object the completion may fill along a view ray. Set it from
            the target's size when known (the catalog's dims); 0.10 m suits most APC items.
        count_hits: Whether ``hit_count`` is kept. It costs one more random memory access per
            hit voxel and frame, and neither the queries nor the solid completion need it.
    """

    voxel_size_m: float = 0.005
    num_labels: int = 40
    target_label: int | None = None
    p_min: float = 0.12
    p_max: float = 0.97
    p_miss: float = 0.4
    carve_free_space: bool = True
    carve_margin_voxels: float = 1.0
    min_depth_m: float = 0.0
    max_depth_m: float = 10.0
    track_shadows: bool = True
    shadow_thickness_m: float = 0.1
    count_hits: bool = True

    def validate(self) -> None:
        """Raises ValueError naming the first bad field and its value."""
        if not (MIN_VOXEL_SIZE_M - 1e-12 <= self.voxel_size_m <= MAX_VOXEL_SIZE_M + 1e-12):
            raise ValueError(
                f"LabelMapConfig.voxel_size_m must be in [{MIN_VOXEL_SIZE_M}, "
                f"{MAX_VOXEL_SIZE_M}] m, got {self.voxel_size_m}"
            )
        if int(self.num_labels) != self.num_labels or self.num_labels < 1:
            raise ValueError(
                f"LabelMapConfig.num_labels must be a positive integer, got {self.num_labels}"
            )
        if self.target_label is not None and not (0 <= self.target_label < self.num_labels):
            raise ValueError(
                f"LabelMapConfig.target_label must be None or in [0, {self.num_labels}), got "
                f"{self.target_label}"
            )
        for field in ("p_min", "p_max", "p_miss"):
            value = getattr(self, field)
            if not (0.0 < value < 1.0):
                raise ValueError(f"LabelMapConfig.{field} must be in (0, 1), got {value}")
        if not (self.p_miss < 0.5):
            raise ValueError(f"LabelMapConfig.p_miss must be < 0.5 (a miss), got {self.p_miss}")
        if not (self.p_min < 0.5 < self.p_max):
            raise ValueError(
                f"LabelMapConfig needs p_min < 0.5 < p_max, got p_min={self.p_min}, "
                f"p_max={self.p_max}"
            )
        if not (math.isfinite(self.carve_margin_voxels) and self.carve_margin_voxels >= 0):
            raise ValueError(
                f"LabelMapConfig.carve_margin_voxels must be finite and >= 0, got "
                f"{self.carve_margin_voxels}"
            )
        if not (self.min_depth_m >= 0 and self.max_depth_m > self.min_depth_m):
            raise ValueError(
                f"LabelMapConfig needs 0 <= min_depth_m < max_depth_m, got min_depth_m="
                f"{self.min_depth_m}, max_depth_m={self.max_depth_m}"
            )
        if not (math.isfinite(self.shadow_thickness_m) and self.shadow_thickness_m >= 0):
            raise ValueError(
                f"LabelMapConfig.shadow_thickness_m must be finite and >= 0, got "
                f"{self.shadow_thickness_m}"
            )

    @property
    def channel_labels(self) -> tuple[int, ...]:
        """The label held by each log-odds channel."""
        if self.target_label is not None:
            return (int(self.target_label),)
        return tuple(range(int(self.num_labels)))

    @property
    def log_odds_min(self) -> np.float32:
        return np.float32(logit(self.p_min))

    @property
    def log_odds_max(self) -> np.float32:
        return np.float32(logit(self.p_max))

    @property
    def log_odds_miss(self) -> np.float32:
        return np.float32(logit(self.p_miss))


class VoxelGrid:
    """The geometry of a grid aligned with an oriented clip box (immutable).

    Args:
        X_WBox: The clip box's pose (frame at its center), RigidTransform or 4x4.
        size_m: The box's (3,) edge lengths along its own axes.
        voxel_size_m: The voxel edge length.

    Raises:
        ValueError: On a bad pose, a non-positive size or voxel size.
    """

    def __init__(self, X_WBox, size_m, voxel_size_m: float):
        self._X_WBox = as_pose_matrix(X_WBox, "X_WBox")
        size_m = np.asarray(size_m, dtype=np.float64)
        if size_m.shape != (3,) or not np.all(np.isfinite(size_m)) or not np.all(size_m > 0):
            raise ValueError(f"size_m must be 3 finite positive lengths, got {size_m.tolist()}")
        if not (math.isfinite(voxel_size_m) and voxel_size_m > 0):
            raise ValueError(f"voxel_size_m must be finite and > 0, got {voxel_size_m}")
        self._size_m = size_m
        self._voxel_size_m = float(voxel_size_m)
        # The tolerance keeps 0.30 / 0.005 at 60 voxels despite float rounding.
        self._shape = tuple(int(n) for n in np.ceil(size_m / voxel_size_m - 1e-6))
        self._centers_Box = None
        for array in (self._X_WBox, self._size_m):
            array.flags.writeable = False

    @property
    def X_WBox(self) -> np.ndarray:
        """The clip box pose as a read-only 4x4 array."""
        return self._X_WBox

    @property
    def size_m(self) -> np.ndarray:
        return self._size_m

    @property
    def voxel_size_m(self) -> float:
        return self._voxel_size_m

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxels along the box's x, y, z axes."""
        return self._shape

    @property
    def num_voxels(self) -> int:
        return self._shape[0] * self._shape[1] * self._shape[2]

    @property
    def voxel_volume_m3(self) -> float:
        return self._voxel_size_m**3

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, VoxelGrid)
            and np.array_equal(self._X_WBox, other._X_WBox)
            and np.array_equal(self._size_m, other._size_m)
            and self._voxel_size_m == other._voxel_size_m
        )

    def __repr__(self) -> str:
        return (
            f"VoxelGrid(shape={self._shape}, voxel_size_m={self._voxel_size_m}, "
            f"size_m={self._size_m.tolist()})"
        )

    def centers_Box(self) -> np.ndarray:
        """(3, V) float32 voxel centers in the box frame (cached, read-only)."""
        if self._centers_Box is None:
            axes = [
                -0.5 * self._size_m[axis] + (np.arange(n) + 0.5) * self._voxel_size_m
                for axis, n in enumerate(self._shape)
            ]
            grids = np.meshgrid(*axes, indexing="ij")
            centers = np.stack([g.reshape(-1) for g in grids]).astype(np.float32)
            centers.flags.writeable = False
            self._centers_Box = centers
        return self._centers_Box

    def centers_W(self, flat_indices: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) float32 world positions of the given voxels' centers (all voxels if None)."""
        if flat_indices is None:
            flat_indices = np.arange(self.num_voxels)
        ijk = np.stack(np.unravel_index(np.asarray(flat_indices), self._shape), axis=1)
        p_Box = -0.5 * self._size_m + (ijk + 0.5) * self._voxel_size_m
        return (p_Box @ self._X_WBox[:3, :3].T + self._X_WBox[:3, 3]).astype(np.float32)

    def points_to_voxels(self, points_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Finds the voxels of world points.

        Returns:
            ``(flat_indices, inside)``: the (M,) int64 voxel index of each point inside the clip
            box, and the (N,) bool mask saying which points were inside.
        """
        points_W = np.asarray(points_W, dtype=np.float64).reshape(-1, 3)
        X_BoxW = invert_pose(self._X_WBox)
        scaled = (points_W @ X_BoxW[:3, :3].T + X_BoxW[:3, 3] + 0.5 * self._size_m) / (
            self._voxel_size_m
        )
        with np.errstate(invalid="ignore"):
            inside = np.all((scaled >= 0) & (scaled < self._size_m / self._voxel_size_m), axis=1)
        ijk = np.minimum(np.floor(scaled[inside]).astype(np.int64), np.array(self._shape) - 1)
        return np.ravel_multi_index(ijk.T, self._shape), inside


class LabelOccupancyMap:
    """A label occupancy grid map over one clip box.

    Storage. The log-odds ``l[v, c]`` of voxel v for channel c is kept as
    ``max(base[v, c] + miss_shift[v], logit(p_min))``: a miss adds the same ``logit(p_miss) < 0``
    to every label and the lower clamp commutes with repeated misses
    (``max(max(x + m, lo) + m, lo) = max(x + 2m, lo)``), so a miss changes one float per voxel
    instead of one per label; a hit folds the shift into the voxel's row first. The values equal
    the sequential rule up to float rounding (about 1e-7). Read log-odds through :attr:`log_odds`
    or :meth:`log_odds_grid`, and update them through :meth:`add_hit_log_odds` and
    :meth:`add_miss`.

    Args:
        X_WBox: Pose of the clip box (the inside of the target bin), RigidTransform or 4x4.
        size_m: The clip box's (3,) edge lengths.
        config: The map's settings; validated here.

    Attributes:
        config: The :class:`LabelMapConfig`.
        grid: The :class:`VoxelGrid`.
        hit_count: (V,) uint16, frames in which the voxel held a return (``count_hits``).
        miss_count: (V,) uint16, frames in which the voxel was carved free.
        blocked_count: (V,) uint16, frames in which the voxel was in view with a return on its
            pixel at most ``carve_margin_voxels`` in front of it or behind it (its line of sight
            was blocked at or before the voxel).
        shadow_count: (V, C) uint16, frames in which the voxel's center lay behind the return
            on its pixel by at most ``shadow_thickness_m``, that pixel's most probable class
            being the channel's label.
        frames_integrated: Frames fused so far.

    Counters saturate at 65535. The counters other than ``hit_count`` only move in frames that
    run the projective pass (``carve_free_space`` or ``track_shadows``).
    """

    def __init__(self, X_WBox, size_m, config: LabelMapConfig | None = None):
        config = dataclasses.replace(config) if config is not None else LabelMapConfig()
        config.validate()
        self.config = config
        self.grid = VoxelGrid(X_WBox, size_m, config.voxel_size_m)
        num_voxels = self.grid.num_voxels
        if num_voxels >= 2**31:
            raise ValueError(
                f"size_m {self.grid.size_m.tolist()} at voxel_size_m {config.voxel_size_m} makes "
                f"{num_voxels} voxels; at most 2^31 - 1 are supported"
            )
        num_channels = len(config.channel_labels)
        # Log-odds, miss shift, three counters, shadow counts and the hit scratch.
        bytes_per_voxel = 4 * num_channels + 4 + 3 * 2 + 2 * num_channels + 4
        if num_voxels * bytes_per_voxel > MAX_MAP_BYTES:
            raise ValueError(
                f"a map of {num_voxels} voxels (size_m {self.grid.size_m.tolist()}, voxel_size_m "
                f"{config.voxel_size_m}) with {num_channels} label channels needs "
                f"{num_voxels * bytes_per_voxel / 2**30:.1f} GiB, over the "
                f"{MAX_MAP_BYTES / 2**30:.0f} GiB limit: use target_label or larger voxels"
            )
        self._base_log_odds = np.zeros((num_voxels, num_channels), dtype=np.float32)
        self._miss_shift = np.zeros(num_voxels, dtype=np.float32)
        self._has_misses = False
        self.hit_count = np.zeros(num_voxels, dtype=np.uint16)
        self.miss_count = np.zeros(num_voxels, dtype=np.uint16)
        self.blocked_count = np.zeros(num_voxels, dtype=np.uint16)
        self.shadow_count = np.zeros((num_voxels, num_channels), dtype=np.uint16)
        self._voxel_scratch = None
        self.frames_integrated = 0

    # ----------------------------------------------------------------------------------------
    # Labels and channels.

    @property
    def labels(self) -> tuple[int, ...]:
        """The label of each log-odds channel: ``(target_label,)`` or ``(0, ..., N-1)``."""
        return self.config.channel_labels

    @property
    def num_channels(self) -> int:
        return self._base_log_odds.shape[1]

    @property
    def is_target_only(self) -> bool:
        return self.config.target_label is not None

    @property
    def nbytes(self) -> int:
        """Bytes of the map's arrays (allocated; resident only where pages were touched)."""
        return sum(array.nbytes for array in self._arrays().values())

    def channel_of(self, label: int) -> int:
        """The log-odds channel holding ``label``; ValueError if the map does not keep it."""
        labels = self.labels
        if self.is_target_only:
            if label != labels[0]:
                raise ValueError(
                    f"label {label} is not kept by this target-only map (target_label="
                    f"{labels[0]})"
                )
            return 0
        if int(label) != label or not (0 <= label < len(labels)):
            raise ValueError(f"label must be an integer in [0, {len(labels)}), got {label}")
        return int(label)

    def reset(self) -> None:
        """Forgets every observation (prior log-odds 0, counters 0)."""
        for array in self._arrays().values():
            array.fill(0)
        self._has_misses = False
        self.frames_integrated = 0

    def copy(self) -> "LabelOccupancyMap":
        """A deep copy."""
        other = LabelOccupancyMap.__new__(LabelOccupancyMap)
        other.config = dataclasses.replace(self.config)
        other.grid = self.grid
        for name, array in self._arrays().items():
            setattr(other, name, array.copy())
        other._has_misses = self._has_misses
        other._voxel_scratch = None
        other.frames_integrated = self.frames_integrated
        return other

    def _arrays(self) -> dict[str, np.ndarray]:
        return {
            "_base_log_odds": self._base_log_odds,
            "_miss_shift": self._miss_shift,
            "hit_count": self.hit_count,
            "miss_count": self.miss_count,
            "blocked_count": self.blocked_count,
            "shadow_count": self.shadow_count,
        }

    # ----------------------------------------------------------------------------------------
    # Updates (the integrator's primitives).

    def add_hit_log_odds(self, voxels: np.ndarray, delta: np.ndarray) -> None:
        """``l[voxels, :] = clip(l[voxels, :] + delta)`` for unique voxel indices.

        Args:
            voxels: (U,) unique flat voxel indices.
            delta: (U, C) float32 log-odds increments (``logit(p)`` of each channel).
        """
        config = self.config
        # A map that never carved has no shift to fold in (and leaves its pages untouched).
        shift = self._miss_shift[voxels] if self._has_misses else None
        if self.num_channels == 1:
            base = self._base_log_odds.reshape(-1)
            values = base[voxels]
            if shift is not None:
                values += shift
                np.maximum(values, config.log_odds_min, out=values)
            values += delta.reshape(-1)
        else:
            base = self._base_log_odds
            values = base[voxels]
            if shift is not None:
                values += shift[:, np.newaxis]
                np.maximum(values, config.log_odds_min, out=values)
            values += delta
        np.clip(values, config.log_odds_min, config.log_odds_max, out=values)
        base[voxels] = values
        if shift is not None:
            self._miss_shift[voxels[shift != 0]] = 0.0

    def hit_update_arrays(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The storage a compiled hit update writes in place, bypassing :meth:`add_hit_log_odds`.

        Returns:
            ``(base_log_odds (V, C) float32, miss_shift (V,) float32, has_misses)``: the
            writer must apply :meth:`add_hit_log_odds`'s rule (fold a voxel's shift into its
            row, clamped below, then reset the shift) when ``has_misses``, and may leave
            ``miss_shift`` untouched otherwise (it is all 0).
        """
        return self._base_log_odds, self._miss_shift, self._has_misses

    def voxel_scratch(self) -> np.ndarray:
        """A (V,) int32 array of zeros owned by the map, for kernels that group points by voxel.

        Allocated on first use and not saved or copied. A user must leave it all zero. Its pages
        become resident only where points fell, like the log-odds'.
        """
        if self._voxel_scratch is None:
            self._voxel_scratch = np.zeros(self.grid.num_voxels, dtype=np.int32)
        return self._voxel_scratch

    def add_miss(self, voxels: np.ndarray) -> None:
        """``l[voxels, :] = max(l[voxels, :] + logit(p_miss), logit(p_min))`` for every channel.

        Args:
            voxels: (M,) unique flat voxel indices, or a (V,) boolean mask of the grid.
        """
        config = self.config
        self._has_misses = True
        # Below this shift every channel sits at the clamp whatever its base (base <= max).
        shift_floor = np.float32(config.log_odds_min - config.log_odds_max)
        voxels = np.asarray(voxels)
        if voxels.dtype == bool:
            if voxels.shape != self._miss_shift.shape:
                raise ValueError(
                    f"a voxel mask must have shape {self._miss_shift.shape}, got {voxels.shape}"
                )
            np.add(self._miss_shift, config.log_odds_miss, out=self._miss_shift, where=voxels)
            np.maximum(self._miss_shift, shift_floor, out=self._miss_shift, where=voxels)
            return
        shifted = self._miss_shift[voxels] + config.log_odds_miss
        self._miss_shift[voxels] = np.maximum(shifted, shift_floor)

    # ----------------------------------------------------------------------------------------
    # Per-voxel queries.

    def _as_grid(self, flat: np.ndarray) -> np.ndarray:
        return flat.reshape(self.grid.shape)

    @property
    def log_odds(self) -> np.ndarray:
        """(V, C) float32 one-vs-rest log-odds of each voxel for each channel label (a new
        array; O(V C))."""
        values = self._base_log_odds + self._miss_shift[:, np.newaxis]
        return np.maximum(values, self.config.log_odds_min, out=values)

    def _channel_log_odds(self, channel: int) -> np.ndarray:
        values = self._base_log_odds[:, channel] + self._miss_shift
        return np.maximum(values, self.config.log_odds_min, out=values)

    def log_odds_grid(self, label: int) -> np.ndarray:
        """(nx, ny, nz) float32 log-odds of ``label``."""
        return self._as_grid(self._channel_log_odds(self.channel_of(label)))

    def probability_grid(self, label: int) -> np.ndarray:
        """(nx, ny, nz) float32 occupancy probability of ``label``, ``1 / (1 + exp(-l))``."""
        return (1.0 / (1.0 + np.exp(-self.log_odds_grid(label)))).astype(np.float32)

    def _best_channel(self) -> tuple[np.ndarray, np.ndarray]:
        """Each voxel's channel of largest log-odds and that log-odds."""
        if self.num_channels == 1:
            return np.zeros(self.grid.num_voxels, dtype=np.int64), self._channel_log_odds(0)
        # The shift is common to a voxel's channels and max(., lo) is monotone: the argmax of
        # the base is the argmax of the log-odds.
        best = np.argmax(self._base_log_odds, axis=1)
        best_log_odds = np.take_along_axis(self._base_log_odds, best[:, np.newaxis], 1)[:, 0]
        best_log_odds += self._miss_shift
        return best, np.maximum(best_log_odds, self.config.log_odds_min, out=best_log_odds)

    def label_flat(self) -> np.ndarray:
        """(V,) int16 label of each voxel: argmax of its log-odds when > 0, else NO_LABEL."""
        labels = np.asarray(self.labels, dtype=np.int16)
        best, best_log_odds = self._best_channel()
        return np.where(best_log_odds > 0, labels[best], np.int16(NO_LABEL)).astype(np.int16)

    def label_grid(self) -> np.ndarray:
        """(nx, ny, nz) int16 label of each voxel (NO_LABEL = -1 when no label is occupied)."""
        return self._as_grid(self.label_flat())

    def occupied_flat_indices(self, label: int) -> np.ndarray:
        """Flat indices (sorted) of the voxels occupied by ``label``."""
        channel = self.channel_of(label)
        best, best_log_odds = self._best_channel()
        return np.flatnonzero((best == channel) & (best_log_odds > 0))

    def occupied_mask(self, label: int) -> np.ndarray:
        """(nx, ny, nz) bool, the voxels occupied by ``label``."""
        mask = np.zeros(self.grid.num_voxels, dtype=bool)
        mask[self.occupied_flat_indices(label)] = True
        return self._as_grid(mask)

    def probabilities_at_W(self, points_W: np.ndarray) -> np.ndarray:
        """(N, C) float32 per-channel probabilities at world points; NaN rows outside the box."""
        flat_indices, inside = self.grid.points_to_voxels(points_W)
        log_odds = self._base_log_odds[flat_indices] + self._miss_shift[flat_indices, np.newaxis]
        log_odds = np.maximum(log_odds, self.config.log_odds_min)
        result = np.full((inside.size, self.num_channels), np.nan, dtype=np.float32)
        result[inside] = 1.0 / (1.0 + np.exp(-log_odds))
        return result

    def labels_at_W(self, points_W: np.ndarray) -> np.ndarray:
        """(N,) int16 label at world points (NO_LABEL outside the box or where unoccupied)."""
        flat_indices, inside = self.grid.points_to_voxels(points_W)
        result = np.full(inside.size, NO_LABEL, dtype=np.int16)
        result[inside] = self.label_flat()[flat_indices]
        return result

    # ----------------------------------------------------------------------------------------
    # Segment queries (one label's occupied voxels).

    def occupied_points_W(self, label: int) -> np.ndarray:
        """(N, 3) float32 world centers of the voxels occupied by ``label``."""
        return self.grid.centers_W(self.occupied_flat_indices(label))

    def volume_m3(self, label: int) -> float:
        """Volume of the voxels occupied by ``label``."""
        return float(self.occupied_flat_indices(label).size * self.grid.voxel_volume_m3)

    def centroid_W(self, label: int) -> np.ndarray | None:
        """(3,) float64 mean of the occupied voxel centers; None when ``label`` has no voxel."""
        return segment_centroid_W(self.occupied_points_W(label))

    def axis_aligned_bounding_box_W(self, label: int) -> tuple[np.ndarray, np.ndarray] | None:
        """``(lower_W, upper_W)`` world-axis box around the occupied voxel cubes, or None."""
        return segment_axis_aligned_box_W(self.occupied_points_W(label), self.grid.voxel_size_m)

    def oriented_bounding_box_W(self, label: int) -> tuple[np.ndarray, np.ndarray] | None:
        """``(X_WObb 4x4, size_m (3,))`` PCA box around the occupied voxels, or None."""
        return segment_oriented_box_W(self.occupied_points_W(label), self.grid.voxel_size_m)

    # ----------------------------------------------------------------------------------------
    # Visualization.

    def meshcat_points(
        self, label: int | None = None, color_by: str = "label"
    ) -> tuple[np.ndarray, np.ndarray]:
        """Occupied voxel centers and colors, shaped as Drake's ``PointCloud`` wants them.

        Args:
            label: One label's voxels, or None for every occupied voxel.
            color_by: ``"label"`` (the catalog palette) or ``"probability"`` (a blue-to-red
                ramp of the voxel's occupancy probability for its label, p = 0.5 to 1).

        Returns:
            ``(positions_W, colors)``: (3, N) float32 and (3, N) uint8.
        """
        if color_by not in ("label", "probability"):
            raise ValueError(f"color_by must be 'label' or 'probability', got {color_by!r}")
        best, best_log_odds = self._best_channel()
        occupied = best_log_odds > 0
        if label is not None:
            occupied &= best == self.channel_of(label)
        flat_indices = np.flatnonzero(occupied)
        if color_by == "label":
            voxel_labels = np.asarray(self.labels, dtype=np.int64)[best[flat_indices]]
            colors = label_palette_rgb(self.config.num_labels)[voxel_labels]
        else:
            probability = 1.0 / (1.0 + np.exp(-best_log_odds[flat_indices].astype(np.float64)))
            colors = probability_ramp_rgb(probability)
        positions = self.grid.centers_W(flat_indices)
        return np.ascontiguousarray(positions.T), np.ascontiguousarray(colors.T)

    def to_point_cloud(self, label: int | None = None, color_by: str = "label"):
        """The occupied voxels as a ``pydrake.perception.PointCloud`` with RGBs (for Meshcat)."""
        from pydrake.perception import BaseField, Fields, PointCloud

        positions, colors = self.meshcat_points(label, color_by)
        cloud = PointCloud(positions.shape[1], Fields(BaseField.kXYZs | BaseField.kRGBs))
        cloud.mutable_xyzs()[:] = positions
        cloud.mutable_rgbs()[:] = colors
        return cloud

    def statistics(self) -> dict:
        """Counts for logging: frames, observed voxels, occupied voxels per label."""
        labels_flat = self.label_flat()
        occupied = labels_flat[labels_flat != NO_LABEL]
        per_label = np.bincount(occupied.astype(np.int64), minlength=self.config.num_labels)
        return {
            "frames_integrated": int(self.frames_integrated),
            "voxels": int(self.grid.num_voxels),
            "voxels_hit": int(np.count_nonzero(self.hit_count)),
            "voxels_carved": int(np.count_nonzero(self.miss_count)),
            "voxels_occupied": int(occupied.size),
            "occupied_per_label": {int(k): int(n) for k, n in enumerate(per_label) if n},
        }

    # ----------------------------------------------------------------------------------------
    # Save / load.

    def save(self, path) -> None:
        """Writes the map and its settings to one ``.npz`` file (zip-compressed, exact).

        Compressed because a bin's map is mostly prior and unobserved voxels: a 40-label 5 mm
        map is ~57 MB raw and a small fraction of that compressed; loading is unchanged.
        """
        np.savez_compressed(
            Path(path),
            format_version=np.array(_FILE_FORMAT_VERSION),
            config_json=np.array(json.dumps(dataclasses.asdict(self.config))),
            X_WBox=self.grid.X_WBox,
            size_m=self.grid.size_m,
            frames_integrated=np.array(self.frames_integrated, dtype=np.int64),
            **{name.lstrip("_"): array for name, array in self._arrays().items()},
        )

    @staticmethod
    def load(path) -> "LabelOccupancyMap":
        """Reads a map written by :meth:`save`.

        Raises:
            ValueError: If the file is not a label map of a known format or its arrays do not
                match its settings.
        """
        with np.load(Path(path), allow_pickle=False) as data:
            if "format_version" not in data or int(data["format_version"]) != _FILE_FORMAT_VERSION:
                raise ValueError(f"{path} is not a label map file of format {_FILE_FORMAT_VERSION}")
            config = LabelMapConfig(**json.loads(str(data["config_json"])))
            label_map = LabelOccupancyMap(data["X_WBox"], data["size_m"], config)
            for name, expected in label_map._arrays().items():
                stored = data[name.lstrip("_")]
                if stored.shape != expected.shape or stored.dtype != expected.dtype:
                    raise ValueError(
                        f"{path}: {name.lstrip('_')} has shape {stored.shape} dtype "
                        f"{stored.dtype}, expected {expected.shape} {expected.dtype}"
                    )
                setattr(label_map, name, np.array(stored))
            label_map._has_misses = bool(np.any(label_map._miss_shift))
            label_map.frames_integrated = int(data["frames_integrated"])
        return label_map


# --------------------------------------------------------------------------------------------
# Segment geometry from voxel centers (also used by the metrics and the solid completion).


def segment_centroid_W(points_W: np.ndarray) -> np.ndarray | None:
    """Mean of (N, 3) points as float64, or None when N is 0."""
    if len(points_W) == 0:
        return None
    return np.asarray(points_W, dtype=np.float64).mean(axis=0)


def segment_axis_aligned_box_W(
    points_W: np.ndarray, voxel_size_m: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """World-axis bounds of the voxel cubes centered at ``points_W`` (the grid's own axes are the
    box's; this bounds the cubes' centers padded by half a voxel), or None when empty."""
    if len(points_W) == 0:
        return None
    points_W = np.asarray(points_W, dtype=np.float64)
    half = 0.5 * voxel_size_m
    return points_W.min(axis=0) - half, points_W.max(axis=0) + half


def segment_oriented_box_W(
    points_W: np.ndarray, voxel_size_m: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """PCA-oriented bounding box of voxel centers, padded by one voxel per axis.

    Returns:
        ``(X_WObb, size_m)``: a 4x4 pose whose axes are the principal axes (largest extent
        first, right-handed) centered on the box, and its (3,) edge lengths; None when empty.
    """
    if len(points_W) == 0:
        return None
    points_W = np.asarray(points_W, dtype=np.float64)
    mean = points_W.mean(axis=0)
    centered = points_W - mean
    if len(points_W) >= 3:
        _, eigenvectors = np.linalg.eigh(centered.T @ centered)
        R_WObb = eigenvectors[:, ::-1].copy()
    else:
        R_WObb = np.eye(3)
    if np.linalg.det(R_WObb) < 0:
        R_WObb[:, 2] *= -1
    p_Obb = centered @ R_WObb
    lower, upper = p_Obb.min(axis=0), p_Obb.max(axis=0)
    X_WObb = np.eye(4)
    X_WObb[:3, :3] = R_WObb
    X_WObb[:3, 3] = mean + R_WObb @ (0.5 * (lower + upper))
    return X_WObb, (upper - lower) + voxel_size_m


def label_palette_rgb(num_labels: int = 40) -> np.ndarray:
    """(num_labels, 3) uint8 colors: the catalog item's main color, gray for background.

    Labels beyond the catalog get a deterministic hue cycle.
    """
    palette = np.zeros((num_labels, 3), dtype=np.uint8)
    palette[0] = (128, 128, 128)
    for label in range(1, num_labels):
        try:
            rgb = item_by_label(label).colors[0]
        except KeyError:
            rgb = _hsv_to_rgb((label * 0.618034) % 1.0, 0.8, 0.9)
        palette[label] = np.clip(np.round(np.asarray(rgb) * 255.0), 0, 255)
    return palette


def probability_ramp_rgb(probability: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 blue (p = 0.5) to red (p = 1) ramp."""
    t = np.clip((np.asarray(probability, dtype=np.float64) - 0.5) * 2.0, 0.0, 1.0)
    rgb = np.stack([t, 0.2 * np.ones_like(t), 1.0 - t], axis=-1)
    return np.round(rgb * 255.0).astype(np.uint8)


def _hsv_to_rgb(hue: float, saturation: float, value: float) -> tuple[float, float, float]:
    sector = int(hue * 6.0) % 6
    fraction = hue * 6.0 - int(hue * 6.0)
    p = value * (1 - saturation)
    q = value * (1 - fraction * saturation)
    t = value * (1 - (1 - fraction) * saturation)
    return [
        (value, t, p),
        (q, value, p),
        (p, value, t),
        (p, q, value),
        (t, p, value),
        (value, p, q),
    ][sector]
