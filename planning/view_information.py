"""Expected information of a camera view over a label occupancy map (for the next-best view).

Plain array code: the map arrives as a :class:`MapGrid` (the systems layer copies it out of a
:class:`~shelfpick.perception.label_map.LabelOccupancyMap`), the camera as a pose and rays.

A candidate view is scored the way volumetric next-best-view planners score one (occlusion-aware
information gain, as in Isler et al., ICRA 2016): rays are cast from the candidate camera through
the map's grid, each voxel a ray passes carries an *information* value, and a voxel counts as
much as the probability that the ray reaches it (the product of one minus the occupancy of the
voxels before it on the ray).

Per voxel, once per map (:func:`voxel_information`):

* **information**: 1 for a voxel never observed; 0 for one observed free (carved: a ray passed
  through it); for one observed occupied, how far its occupancy log-odds ``l`` is from known,
  ``clip(1 - l / known_log_odds, 0, 1)``, or, when it may be the target, the same measure of the
  target's log-odds ``|l_t|`` if larger, or ``1 - hits / confirm_hits`` for a surface seen in few
  frames if larger still; times the voxel's prior weight (where the target is believed to be).
* **occlusion**: the probability that the voxel stops a ray: its occupancy when it is observed and
  occupied (log-odds > 0), 0 when it is observed free, ``unknown_occlusion`` when never observed
  (the bin is mostly empty: a small per-voxel chance of meeting an item).

The map's clip box is the inside of a bin: a ray counts only when it enters the box through its
front face (the bin's open side, +x of the box frame); rays that would enter through a wall, the
floor or the ceiling meet the shelf first.
"""

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform


@dataclasses.dataclass
class ViewInformationConfig:
    """How views are scored (a scenario's ``look_around.active.information`` block).

    Attributes:
        ray_stride_px: One ray per this many pixels along each image axis.
        known_log_odds: |log-odds| at which a voxel counts as known (2.0 is the map's clamps,
            p = 0.12 / 0.88).
        unknown_occlusion: Probability that a never-observed voxel stops a ray, in [0, 1).
        max_range_m: Rays are followed this far from the camera.
        prior_floor: Weight of voxels far from the believed target, in (0, 1]; 1 near it.
        prior_sigma_m: Width of the weight's bump around the believed target (a Gaussian).
        confirm_hits: Frames an occupied voxel must be seen in before its label counts as known
            (when the map counts hits).
    """

    ray_stride_px: int = 10
    known_log_odds: float = 2.0
    unknown_occlusion: float = 0.3
    max_range_m: float = 1.6
    prior_floor: float = 0.1
    prior_sigma_m: float = 0.06
    confirm_hits: int = 3

    def validate(self, prefix: str = "ViewInformationConfig") -> None:
        """Raises ValueError naming the first bad field and its value."""
        for name in ("ray_stride_px", "confirm_hits"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"{prefix}.{name} must be a positive integer, got {value!r}")
        for name in ("known_log_odds", "max_range_m", "prior_sigma_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{prefix}.{name} must be finite and > 0, got {value!r}")
        if not (0.0 <= self.unknown_occlusion < 1.0):
            raise ValueError(
                f"{prefix}.unknown_occlusion must be in [0, 1), got {self.unknown_occlusion!r}"
            )
        if not (0.0 < self.prior_floor <= 1.0):
            raise ValueError(f"{prefix}.prior_floor must be in (0, 1], got {self.prior_floor!r}")


@dataclasses.dataclass(frozen=True)
class MapGrid:
    """A label map's grid geometry and the per-voxel evidence the scoring reads (flat, C order
    over ``shape``, as :class:`~shelfpick.perception.label_map.LabelOccupancyMap` keeps it).

    Attributes:
        X_WBox: The clip box pose (4x4; the bin's open side toward the box's +x).
        size_m: The clip box's (3,) edge lengths.
        voxel_size_m: The voxel edge.
        occupancy_log_odds: (V,) log-odds of each voxel's most likely label (> 0: occupied).
        target_log_odds: (V,) log-odds of the target's label.
        observed: (V,) bool, voxels hit or carved at least once.
        hit_count: (V,) frames in which each voxel held a return, or None when the map does not
            count them.
    """

    X_WBox: np.ndarray
    size_m: np.ndarray
    voxel_size_m: float
    occupancy_log_odds: np.ndarray
    target_log_odds: np.ndarray
    observed: np.ndarray
    hit_count: np.ndarray | None = None

    def __post_init__(self):
        size_m = np.asarray(self.size_m, dtype=np.float64)
        if size_m.shape != (3,) or not np.all(size_m > 0):
            raise ValueError(f"MapGrid.size_m must be 3 positive lengths, got {size_m.tolist()}")
        if not (math.isfinite(self.voxel_size_m) and self.voxel_size_m > 0):
            raise ValueError(f"MapGrid.voxel_size_m must be > 0, got {self.voxel_size_m!r}")
        num_voxels = int(np.prod(self.shape))
        for name in ("occupancy_log_odds", "target_log_odds", "observed", "hit_count"):
            if name == "hit_count" and self.hit_count is None:
                continue
            if np.shape(getattr(self, name)) != (num_voxels,):
                raise ValueError(
                    f"MapGrid.{name} must have shape ({num_voxels},) for a {self.shape} grid, "
                    f"got {np.shape(getattr(self, name))}"
                )

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxels per axis (the last layer overhangs the box when its size is no multiple)."""
        counts = np.ceil(np.asarray(self.size_m, dtype=np.float64) / self.voxel_size_m - 1e-6)
        return tuple(int(n) for n in counts)

    def centers_W(self) -> np.ndarray:
        """(V, 3) voxel centers in world."""
        axes = [
            -0.5 * self.size_m[axis] + (np.arange(n) + 0.5) * self.voxel_size_m
            for axis, n in enumerate(self.shape)
        ]
        p_Box = np.stack([g.reshape(-1) for g in np.meshgrid(*axes, indexing="ij")], axis=1)
        X_WBox = np.asarray(self.X_WBox, dtype=np.float64)
        return p_Box @ X_WBox[:3, :3].T + X_WBox[:3, 3]


@dataclasses.dataclass(frozen=True)
class VoxelInformation:
    """Per-voxel values of one map that every candidate view reads.

    Attributes:
        information: (V,) float32 weighted information of each voxel (see the module docstring).
        occlusion: (V,) float32 probability that each voxel stops a ray.
        grid: The map's grid.
        weights: (V,) float32 prior weight of each voxel (:func:`prior_weights`).
    """

    information: np.ndarray
    occlusion: np.ndarray
    grid: MapGrid
    weights: np.ndarray

    def knowing_nothing(self, config: ViewInformationConfig) -> "VoxelInformation":
        """The same grid and weights on a map that never observed a voxel (what a view could
        gain at most)."""
        return VoxelInformation(
            information=self.weights,
            occlusion=np.full_like(self.occlusion, config.unknown_occlusion),
            grid=self.grid,
            weights=self.weights,
        )

    @property
    def total(self) -> float:
        """The information of the whole map (what an all-seeing view would gain)."""
        return float(self.information.sum(dtype=np.float64))


def prior_weights(
    grid: MapGrid,
    p_WTarget: np.ndarray | None,
    config: ViewInformationConfig,
    segment_points_W: np.ndarray | None = None,
) -> np.ndarray:
    """(V,) float32 weight of each voxel: 1 everywhere without a believed target, else
    ``prior_floor`` plus a Gaussian bump of height ``1 - prior_floor`` around ``p_WTarget``, and 1
    inside the bounding box (in the grid's axes) of the target's current segment, whose unknown
    voxels the segment's completion would fill."""
    num_voxels = int(np.prod(grid.shape))
    if p_WTarget is None:
        return np.ones(num_voxels, dtype=np.float32)
    p_WTarget = np.asarray(p_WTarget, dtype=np.float64).reshape(-1)
    if p_WTarget.shape != (3,) or not np.all(np.isfinite(p_WTarget)):
        raise ValueError(f"p_WTarget must be a finite 3-vector, got {p_WTarget.tolist()}")
    centers_W = grid.centers_W()
    squared = np.sum((centers_W - p_WTarget) ** 2, axis=1)
    bump = np.exp(-0.5 * squared / config.prior_sigma_m**2)
    weights = config.prior_floor + (1.0 - config.prior_floor) * bump
    if segment_points_W is not None and len(segment_points_W):
        X_WBox = np.asarray(grid.X_WBox, dtype=np.float64)
        R_BoxW, p_WBox = X_WBox[:3, :3].T, X_WBox[:3, 3]
        segment_Box = (np.asarray(segment_points_W, dtype=np.float64) - p_WBox) @ R_BoxW.T
        centers_Box = (centers_W - p_WBox) @ R_BoxW.T
        half_voxel = 0.5 * grid.voxel_size_m
        inside = np.all(
            (centers_Box >= segment_Box.min(axis=0) - half_voxel)
            & (centers_Box <= segment_Box.max(axis=0) + half_voxel),
            axis=1,
        )
        weights = np.where(inside, 1.0, weights)
    return weights.astype(np.float32)


def voxel_information(
    grid: MapGrid,
    config: ViewInformationConfig,
    p_WTarget: np.ndarray | None = None,
    segment_points_W: np.ndarray | None = None,
) -> VoxelInformation:
    """The per-voxel information and occlusion of a map (see the module docstring).

    Args:
        grid: The map's grid and evidence.
        config: The scoring settings; validated here.
        p_WTarget: Where the target is believed to be (its fitted center or segment centroid);
            None weighs the whole bin alike.
        segment_points_W: (N, 3) the target's current segment (with ``p_WTarget``): its
            bounding box weighs 1.
    """
    config.validate()
    known = np.float32(config.known_log_odds)
    best_log_odds = np.asarray(grid.occupancy_log_odds, dtype=np.float32)
    target_log_odds = np.asarray(grid.target_log_odds, dtype=np.float32)
    observed = np.asarray(grid.observed, dtype=bool)
    occupied = best_log_odds > 0
    # A carved voxel is free: a ray passed through it. An occupied one is in doubt while its
    # occupancy, or its target evidence when it may be the target, is short of known.
    occupancy_doubt = np.clip(1.0 - best_log_odds / known, 0.0, 1.0)
    label_doubt = np.where(
        target_log_odds > -known, np.clip(1.0 - np.abs(target_log_odds) / known, 0.0, 1.0), 0.0
    )
    doubt = np.maximum(occupancy_doubt, label_doubt)
    if grid.hit_count is not None:
        # One frame's class probabilities can be confidently wrong: a surface seen in fewer than
        # confirm_hits frames is still in doubt.
        hits = np.asarray(grid.hit_count, dtype=np.float32)
        doubt = np.maximum(doubt, np.clip(1.0 - hits / config.confirm_hits, 0.0, 1.0))
    doubt = np.where(occupied, doubt, 0.0)
    doubt = np.where(observed, doubt, 1.0)
    occupancy = 1.0 / (1.0 + np.exp(-best_log_odds))
    occlusion = np.where(observed, np.where(occupied, occupancy, 0.0), config.unknown_occlusion)
    weights = prior_weights(grid, p_WTarget, config, segment_points_W)
    return VoxelInformation(
        information=(doubt * weights).astype(np.float32),
        occlusion=occlusion.astype(np.float32),
        grid=grid,
        weights=weights,
    )


def subsampled_rays_C(
    width: int, height: int, fx: float, fy: float, cx: float, cy: float, stride_px: int
) -> np.ndarray:
    """(3, R) unit ray directions in the camera frame (+z forward, +x right, +y down), one per
    ``stride_px`` pixels along each image axis."""
    if int(stride_px) != stride_px or stride_px < 1:
        raise ValueError(f"stride_px must be a positive integer, got {stride_px!r}")
    u = (np.arange(stride_px // 2, width, stride_px) - cx) / fx
    v = (np.arange(stride_px // 2, height, stride_px) - cy) / fy
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([uu.reshape(-1), vv.reshape(-1), np.ones(uu.size)])
    return rays / np.linalg.norm(rays, axis=0)


def view_gain(
    info: VoxelInformation, X_WC, rays_C: np.ndarray, max_range_m: float = 1.6
) -> float:
    """The expected information a camera at ``X_WC`` gains along ``rays_C``.

    Args:
        info: The map's per-voxel values (:func:`voxel_information`).
        X_WC: The camera pose (RigidTransform or 4x4; +z along the optical axis).
        rays_C: (3, R) unit ray directions in the camera frame (:func:`subsampled_rays_C`).
        max_range_m: Rays end this far from the camera.

    Returns:
        The sum over rays of each visited voxel's information times the probability that the
        ray reaches it (0 when no ray enters the box through its front face).
    """
    grid = info.grid
    X_WBox = RigidTransform(np.asarray(grid.X_WBox, dtype=np.float64))
    X_WC = X_WC if isinstance(X_WC, RigidTransform) else RigidTransform(np.asarray(X_WC, float))
    X_BoxC = (X_WBox.inverse() @ X_WC).GetAsMatrix4()
    origin = X_BoxC[:3, 3]
    directions = (X_BoxC[:3, :3] @ np.asarray(rays_C, dtype=np.float64)).T
    half = 0.5 * np.asarray(grid.size_m, dtype=np.float64)
    t_enter, t_exit, entry_axis = _slab_intersections(origin, directions, half)
    through_front = (entry_axis == 0) & (origin[0] > half[0]) & (t_exit > t_enter)
    t_exit = np.minimum(t_exit, max_range_m)
    keep = through_front & (t_exit > t_enter)
    if not np.any(keep):
        return 0.0
    t_enter, t_exit, directions = t_enter[keep], t_exit[keep], directions[keep]
    step = grid.voxel_size_m
    num_steps = int(math.ceil(float(np.max(t_exit - t_enter)) / step))
    t = t_enter[:, np.newaxis] + (np.arange(num_steps) + 0.5) * step  # (R, K)
    inside = t < t_exit[:, np.newaxis]
    points = origin + t[..., np.newaxis] * directions[:, np.newaxis, :]
    ijk = np.floor((points + half) / step).astype(np.int64)
    shape = np.asarray(grid.shape)
    np.clip(ijk, 0, shape - 1, out=ijk)
    flat = (ijk[..., 0] * shape[1] + ijk[..., 1]) * shape[2] + ijk[..., 2]
    occlusion = np.where(inside, info.occlusion[flat], 0.0)
    information = np.where(inside, info.information[flat], 0.0)
    # The chance of reaching sample k: no voxel before it stopped the ray.
    reach = np.cumprod(1.0 - occlusion, axis=1)
    reach = np.concatenate([np.ones((reach.shape[0], 1)), reach[:, :-1]], axis=1)
    return float(np.sum(reach * information))


def _slab_intersections(
    origin: np.ndarray, directions: np.ndarray, half: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray parameters where each ray enters and leaves the box ``[-half, half]`` and the axis of
    the entry face (-1 when the ray starts inside)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / directions
        t_low = (-half - origin) * inverse
        t_high = (half - origin) * inverse
    t_near = np.where(np.isnan(t_low), -np.inf, np.minimum(t_low, t_high))
    t_far = np.where(np.isnan(t_high), np.inf, np.maximum(t_low, t_high))
    entry_axis = np.argmax(t_near, axis=1)
    t_enter = np.max(t_near, axis=1)
    t_exit = np.min(t_far, axis=1)
    entry_axis = np.where(t_enter > 0, entry_axis, -1)
    return np.maximum(t_enter, 0.0), t_exit, entry_axis
