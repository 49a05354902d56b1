"""The settings of a label occupancy map and of its integration (a scenario's ``map:`` block).

(No ``from __future__ import annotations``: ``LabelMapConfig`` is loaded with
``yaml_load_typed``, which needs the field types as real types.)
"""

import dataclasses
import math

import numpy as np

from shelfpick.perception.input_checks import check_depth_range

MIN_VOXEL_SIZE_M = 0.001
MAX_VOXEL_SIZE_M = 0.01


def logit(p):
    """Returns ``log(p / (1 - p))``."""
    p = np.asarray(p, dtype=np.float64)
    return np.log(p) - np.log1p(-p)


@dataclasses.dataclass
class LabelMapConfig:
    """Settings of a label occupancy map and of its integration: a scenario's ``map:`` block.

    :meth:`validate` runs when a map is built from it.

    Attributes:
        voxel_size_m: Voxel edge length, in [0.001, 0.01] m.
        num_labels: N, the classes of the probability images (0 is background).
        target_only: False for a one-vs-rest log-odds per label (N channels); True for a map that
            keeps one channel, fed with the target's probability (the target's label is given
            when the map is built: :class:`LabelOccupancyMap`'s ``target_label``).
        p_min: Lower clamp of each voxel's occupancy probability: 0.12, the authors' setting
            (OctoMap's default is 0.1192; the log-odds arithmetic is OctoMap's, so an OctoMap
            tree given the same clamps and p_miss holds the same values, tested).
        p_max: Upper clamp: 0.97, the authors' (OctoMap's default is 0.971).
        p_miss: Probability of a miss: carved voxels get ``logit(p_miss)`` on every label
            (0.4, OctoMap's default prob_miss). A hit adds ``logit`` of the voxel's mean class
            probability, where OctoMap's binary hit adds ``logit(prob_hit)`` (0.7 by default).
        carve_free_space: Whether voxels seen in front of a return are carved (missed).
        carve_margin_voxels: A voxel is free when its depth along the pixel ray is smaller than the
            measured depth minus this many voxel sizes (keeps the surface voxel from being carved).
        min_depth_m: Returns at or below this depth are ignored.
        max_depth_m: Returns beyond this depth are ignored (the sensor's range).
        count_hits: Whether ``hit_count`` is kept. It costs one more random memory access per
            hit voxel and frame, and none of the queries need it.
    """

    voxel_size_m: float = 0.005
    num_labels: int = 40
    target_only: bool = False
    p_min: float = 0.12
    p_max: float = 0.97
    p_miss: float = 0.4
    carve_free_space: bool = True
    carve_margin_voxels: float = 1.0
    min_depth_m: float = 0.0
    max_depth_m: float = 10.0
    count_hits: bool = True

    def validate(self, prefix: str = "LabelMapConfig") -> None:
        """Raises ValueError naming the first bad field and its value.

        Args:
            prefix: How the config is named in the message (e.g. ``Scenario.map``).
        """
        if not (MIN_VOXEL_SIZE_M - 1e-12 <= self.voxel_size_m <= MAX_VOXEL_SIZE_M + 1e-12):
            raise ValueError(
                f"{prefix}.voxel_size_m must be in [{MIN_VOXEL_SIZE_M}, {MAX_VOXEL_SIZE_M}] m, "
                f"got {self.voxel_size_m!r}"
            )
        if int(self.num_labels) != self.num_labels or self.num_labels < 1:
            raise ValueError(
                f"{prefix}.num_labels must be a positive integer, got {self.num_labels!r}"
            )
        for field in ("p_min", "p_max", "p_miss"):
            value = getattr(self, field)
            if not (0.0 < value < 1.0):
                raise ValueError(f"{prefix}.{field} must be in (0, 1), got {value!r}")
        if not self.p_miss < 0.5:
            raise ValueError(f"{prefix}.p_miss must be < 0.5 (a miss), got {self.p_miss!r}")
        # The clamps must hold the prior (p = 0.5) between them.
        if not self.p_min < 0.5:
            raise ValueError(f"{prefix}.p_min must be < 0.5, got {self.p_min!r}")
        if not self.p_max > 0.5:
            raise ValueError(f"{prefix}.p_max must be > 0.5, got {self.p_max!r}")
        if not (math.isfinite(self.carve_margin_voxels) and self.carve_margin_voxels >= 0):
            raise ValueError(
                f"{prefix}.carve_margin_voxels must be finite and >= 0, got "
                f"{self.carve_margin_voxels!r}"
            )
        check_depth_range(prefix, self.min_depth_m, self.max_depth_m)

    @property
    def num_channels(self) -> int:
        """Log-odds channels of a map built from this config: 1 when target-only, else N."""
        return 1 if self.target_only else int(self.num_labels)

    @property
    def log_odds_min(self) -> np.float32:
        return np.float32(logit(self.p_min))

    @property
    def log_odds_max(self) -> np.float32:
        return np.float32(logit(self.p_max))

    @property
    def log_odds_miss(self) -> np.float32:
        return np.float32(logit(self.p_miss))
