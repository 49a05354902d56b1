"""The label occupancy grid map: a dense voxel grid over one shelf bin, log-odds per label.

This is the data structure of Wada et al. 2016's ``M_t = g(M_{t-1}, I_proba_t, C_t)``: a grid
bounded to a clip box (the inside of the target bin) with, per voxel, one log-odds value per label,
each an independent one-vs-rest occupancy ("occupied by label k") as the authors'
LabelOccupancyOcTree keeps it, or a single channel for the target label only. The update rule
lives in :mod:`shelfpick.perception.map_integrator`, the grid's geometry in
:mod:`shelfpick.perception.voxel_grid`; this module holds the storage, the queries and save/load.

Storage is dense, proportional to the clip box: (V, C) float32 log-odds with C = 40 (all labels)
or 1 (target only), a (V,) float32 miss shift, two uint16 bookkeeping counters and a (V,) bool
observed mask: a voxel observed only at p = 0.5 keeps log-odds 0, the prior, like one never
observed, and the mask tells them apart as OctoMap does by whether the node exists. Arrays are
allocated with ``np.zeros``, whose pages the OS maps lazily, so the resident memory grows with
what the sensor touched (the bin floor touches every page of the log-odds and hit counts; the miss
shift is never written without carving). The hit integration also keeps a (V,) int32 scratch
(:meth:`LabelOccupancyMap.voxel_slots`), allocated at the first hit and likewise resident only
where points fell, and per-frame output buffers (:meth:`LabelOccupancyMap.hit_buffers`). Float16
or int8 log-odds were not taken: at 3.5 float16 rounds by 2e-3 per update, so the rule would
drift, and the map's values would change. Sparse blocks were not tried. 40 labels at 1 mm (over 5
GB) is not a configuration to use.

Occupancy. A voxel is occupied by label k when its log-odds for k is the largest of its labels and
is > 0. A voxel occupied by no label gets :data:`NO_LABEL` (-1) from :meth:`label_grid` (0 is the
background class, a real label).

The settings are :class:`~shelfpick.perception.label_map_config.LabelMapConfig` (a scenario's
``map:`` block), defined in :mod:`shelfpick.perception.label_map_config` and importable from here.
"""

import dataclasses

import numpy as np
from pydrake.perception import BaseField, Fields, PointCloud

from shelfpick.models.catalog import label_palette_rgb
from shelfpick.perception.label_map_config import LabelMapConfig
from shelfpick.perception.label_map_config import logit as logit  # re-exported
from shelfpick.perception.label_map_io import MapFileContents, read_map_file, write_map_file
from shelfpick.perception.voxel_grid import (
    VoxelGrid,
    segment_axis_aligned_box_W,
    segment_centroid_W,
    segment_oriented_box_W,
)

NO_LABEL = -1
"""What :meth:`LabelOccupancyMap.label_grid` holds for voxels occupied by no label."""

COUNT_MAX = np.iinfo(np.uint16).max
MAX_MAP_BYTES = 4 * 2**30
"""Largest map allocation accepted (40 labels at 1 mm over a bin would need over 5 GB)."""
# The map's arrays, in the order they are saved.
_ARRAY_NAMES = ("_base_log_odds", "_miss_shift", "hit_count", "miss_count", "observed")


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
        target_label: The label a target-only map (``config.target_only``) keeps, required
            there; ignored by a map of all labels, so that a caller may always pass its target.

    Raises:
        ValueError: On a bad config, clip box or ``target_label``, or a map too large.

    Attributes:
        config: The :class:`LabelMapConfig`.
        grid: The :class:`~shelfpick.perception.voxel_grid.VoxelGrid`.
        hit_count: (V,) uint16, frames in which the voxel held a return (``count_hits``).
        miss_count: (V,) uint16, frames in which the voxel was carved free.
        observed: (V,) bool, voxels hit or carved at least once (kept whatever ``count_hits``).
        frames_integrated: Frames fused so far.

    Counters saturate at 65535.
    """

    def __init__(
        self,
        X_WBox,
        size_m,
        config: LabelMapConfig | None = None,
        target_label: int | None = None,
    ):
        config = dataclasses.replace(config) if config is not None else LabelMapConfig()
        config.validate()
        self.config = config
        self._target_label = _checked_target_label(config, target_label)
        self.grid = VoxelGrid(X_WBox, size_m, config.voxel_size_m)
        num_voxels = self.grid.num_voxels
        if num_voxels >= 2**31:
            raise ValueError(
                f"size_m {self.grid.size_m.tolist()} at voxel_size_m {config.voxel_size_m} makes "
                f"{num_voxels} voxels; at most 2^31 - 1 are supported"
            )
        num_channels = config.num_channels
        # Log-odds, miss shift, two counters, the observed mask and the hit scratch.
        bytes_per_voxel = 4 * num_channels + 4 + 2 * 2 + 1 + 4
        if num_voxels * bytes_per_voxel > MAX_MAP_BYTES:
            raise ValueError(
                f"a map of {num_voxels} voxels (size_m {self.grid.size_m.tolist()}, voxel_size_m "
                f"{config.voxel_size_m}) with {num_channels} label channels needs "
                f"{num_voxels * bytes_per_voxel / 2**30:.1f} GiB, over the "
                f"{MAX_MAP_BYTES / 2**30:.0f} GiB limit: use target_only or larger voxels"
            )
        self._base_log_odds = np.zeros((num_voxels, num_channels), dtype=np.float32)
        self._miss_shift = np.zeros(num_voxels, dtype=np.float32)
        self._has_misses = False
        self.hit_count = np.zeros(num_voxels, dtype=np.uint16)
        self.miss_count = np.zeros(num_voxels, dtype=np.uint16)
        self.observed = np.zeros(num_voxels, dtype=bool)
        self._voxel_scratch = None
        self._slot_base = 0
        self._hit_buffers = None
        self.frames_integrated = 0

    # ----------------------------------------------------------------------------------------
    # Labels and channels.

    @property
    def target_label(self) -> int | None:
        """The label a target-only map keeps; None for a map of all labels."""
        return self._target_label

    @property
    def labels(self) -> tuple[int, ...]:
        """The label of each log-odds channel: ``(target_label,)`` or ``(0, ..., N-1)``."""
        if self._target_label is not None:
            return (self._target_label,)
        return tuple(range(int(self.config.num_labels)))

    @property
    def channel_labels(self) -> tuple[int, ...]:
        """The label held by each log-odds channel (the same as :attr:`labels`)."""
        return self.labels

    @property
    def num_channels(self) -> int:
        return self._base_log_odds.shape[1]

    @property
    def is_target_only(self) -> bool:
        return self._target_label is not None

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
        other._target_label = self._target_label
        other.grid = self.grid
        for name, array in self._arrays().items():
            setattr(other, name, array.copy())
        other._has_misses = self._has_misses
        other._voxel_scratch = None
        other._slot_base = 0
        other._hit_buffers = None
        other.frames_integrated = self.frames_integrated
        return other

    def _arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in _ARRAY_NAMES}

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
        self.observed[voxels] = True
        if shift is not None:
            self._miss_shift[voxels[shift != 0]] = 0.0

    def hit_update_arrays(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """The storage a compiled hit update writes in place, bypassing :meth:`add_hit_log_odds`.

        Returns:
            ``(base_log_odds (V, C) float32, miss_shift (V,) float32, has_misses)``: the
            writer must apply :meth:`add_hit_log_odds`'s rule (fold a voxel's shift into its
            row, clamped below, then reset the shift) when ``has_misses``, and may leave
            ``miss_shift`` untouched otherwise (it is all 0); it also sets :attr:`observed`.
        """
        return self._base_log_odds, self._miss_shift, self._has_misses

    def miss_update_arrays(self) -> tuple[np.ndarray, np.float32, np.float32]:
        """The storage a compiled carving pass writes in place, bypassing :meth:`add_miss`.

        Marks the map as having misses (the caller is about to write them).

        Returns:
            ``(miss_shift (V,) float32, logit(p_miss), shift_floor)``: the writer applies
            :meth:`add_miss`'s rule ``shift = max(shift + logit(p_miss), shift_floor)`` in
            float32 to each missed voxel, and sets its :attr:`observed` and ``miss_count``.
        """
        config = self.config
        self._has_misses = True
        return (
            self._miss_shift,
            config.log_odds_miss,
            np.float32(config.log_odds_min - config.log_odds_max),
        )

    def voxel_slots(self, capacity: int) -> tuple[np.ndarray, int]:
        """A (V,) int32 slot scratch owned by the map and its stamp base, for kernels that group
        a frame's points by voxel.

        A kernel numbers up to ``capacity`` voxels as slots and writes ``base + slot + 1`` at
        each; every value ``<= base`` means "no slot in this frame". After the kernel's frame,
        :meth:`retire_slots` raises the base past its stamps, so that no pass has to clear
        them. Allocated on first use (and anew when the stamps would overflow int32) and not
        saved or copied; its pages become resident only where points fell, like the log-odds'.
        """
        if self._voxel_scratch is None or self._slot_base + capacity >= np.iinfo(np.int32).max:
            self._voxel_scratch = np.zeros(self.grid.num_voxels, dtype=np.int32)
            self._slot_base = 0
        return self._voxel_scratch, self._slot_base

    def retire_slots(self, num_slots: int) -> None:
        """Ends a frame's use of :meth:`voxel_slots`, which numbered ``num_slots`` voxels."""
        self._slot_base += int(num_slots)

    def hit_buffers(self, capacity: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Output buffers owned by the map for kernels that sum a frame's points by voxel.

        Reused from frame to frame (allocated again only for a larger ``capacity``), so that a
        frame does not fault in fresh pages for its rows; not saved or copied.

        Returns:
            ``(slot_voxels (capacity,) int64, slot_counts (capacity,) int32, sums (capacity, C)
            float32)``, of undefined contents.
        """
        if self._hit_buffers is None or self._hit_buffers[0].size < capacity:
            self._hit_buffers = (
                np.empty(capacity, dtype=np.int64),
                np.empty(capacity, dtype=np.int32),
                np.empty((capacity, self.num_channels), dtype=np.float32),
            )
        return self._hit_buffers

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
            np.logical_or(self.observed, voxels, out=self.observed)
            return
        shifted = self._miss_shift[voxels] + config.log_odds_miss
        self._miss_shift[voxels] = np.maximum(shifted, shift_floor)
        self.observed[voxels] = True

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

    def occupancy_log_odds_flat(self) -> np.ndarray:
        """(V,) float32 log-odds of each voxel's most likely label (> 0: occupied)."""
        return self._best_channel()[1]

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

    def to_point_cloud(self, label: int | None = None, color_by: str = "label") -> PointCloud:
        """The occupied voxels as a ``pydrake.perception.PointCloud`` with RGBs (for Meshcat)."""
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
            "voxels_observed": int(np.count_nonzero(self.observed)),
            "voxels_hit": int(np.count_nonzero(self.hit_count)),
            "voxels_carved": int(np.count_nonzero(self.miss_count)),
            "voxels_occupied": int(occupied.size),
            "occupied_per_label": {int(k): int(n) for k, n in enumerate(per_label) if n},
        }

    # ----------------------------------------------------------------------------------------
    # Save / load.

    def save(self, path) -> None:
        """Writes the map, its settings and its target label to one ``.npz`` file (exact; see
        :mod:`shelfpick.perception.label_map_io`)."""
        write_map_file(path, MapFileContents(
            config_fields=dataclasses.asdict(self.config),
            target_label=self._target_label,
            X_WBox=self.grid.X_WBox,
            size_m=self.grid.size_m,
            frames_integrated=self.frames_integrated,
            arrays={name.lstrip("_"): array for name, array in self._arrays().items()},
        ))

    @staticmethod
    def load(path) -> "LabelOccupancyMap":
        """Reads a map written by :meth:`save` (or in a format before it).

        Raises:
            ValueError: If the file is not a label map of a known format or its arrays do not
                match its settings.
        """
        contents = read_map_file(
            path, [name.lstrip("_") for name in _ARRAY_NAMES], optional_names=("observed",)
        )
        label_map = LabelOccupancyMap(
            contents.X_WBox, contents.size_m, LabelMapConfig(**contents.config_fields),
            contents.target_label,
        )
        arrays = contents.arrays
        if "observed" not in arrays:
            # A file from before the mask: what its values still show (a voxel observed only at
            # p = 0.5 in a map without hit counts cannot be recovered).
            arrays["observed"] = (
                (arrays["hit_count"] > 0)
                | (arrays["miss_count"] > 0)
                | (arrays["miss_shift"] != 0)
                | np.any(arrays["base_log_odds"] != 0, axis=1)
            )
        for name, expected in label_map._arrays().items():
            stored = arrays[name.lstrip("_")]
            if stored.shape != expected.shape or stored.dtype != expected.dtype:
                raise ValueError(
                    f"{path}: {name.lstrip('_')} has shape {stored.shape} dtype "
                    f"{stored.dtype}, expected {expected.shape} {expected.dtype}"
                )
            setattr(label_map, name, stored)
        label_map._has_misses = bool(np.any(label_map._miss_shift))
        label_map.frames_integrated = contents.frames_integrated
        return label_map


def _checked_target_label(config: LabelMapConfig, target_label: int | None) -> int | None:
    """The label a map built from ``config`` keeps alone, or None when it keeps them all."""
    if not config.target_only:
        return None
    if target_label is None:
        raise ValueError("LabelOccupancyMap: target_label is required when config.target_only")
    if int(target_label) != target_label or not 0 <= target_label < config.num_labels:
        raise ValueError(
            f"LabelOccupancyMap: target_label must be an integer in [0, {config.num_labels}), "
            f"got {target_label!r}"
        )
    return int(target_label)


def probability_ramp_rgb(probability: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 blue (p = 0.5) to red (p = 1) ramp."""
    t = np.clip((np.asarray(probability, dtype=np.float64) - 0.5) * 2.0, 0.0, 1.0)
    rgb = np.stack([t, 0.2 * np.ones_like(t), 1.0 - t], axis=-1)
    return np.round(rgb * 255.0).astype(np.uint8)
