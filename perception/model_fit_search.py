"""The search behind :mod:`shelfpick.perception.model_fit`: the cost of a posed primitive against
voxel evidence, the screening of hypotheses, their refinement and the pose's uncertainty.

Everything here is in the bin frame ``Bin`` (z up), on plain arrays. A pose is a rest rotation
``R_rest`` (which model axis points up, fixed per hypothesis) and ``theta = (x, y, z, yaw,
tilt_x, tilt_y)``: ``R_BinModel = Rx(tilt_x) Ry(tilt_y) Rz(yaw) R_rest``, ``p_BinModel = (x, y,
z)``. The cost (lower is better) is in units of "one target voxel left unexplained":

* target: each target voxel costs ``min(d^2, tau^2) / tau^2``, ``d`` its signed distance to the
  model's surface. Two-sided, as the map's occupied voxels are the seen surface (a shell);
  truncated, so mislabelled voxels (a neighbour's bleed, specks) cost at most one each.
* free: the model's volume in carved space, in voxels, each weighted by how deep it lies in it,
  times ``free_weight``. The depth grid is 0 at every voxel center that is not free and, at a
  free one, the distance (voxels, up to ``max_free_depth_voxels``) to the nearest one that is
  not; interpolated and less half a voxel, it is 0 up to halfway between the last center that
  may be the item's and the first that cannot, so a model touching carved space (the camera
  carves up to every surface it sees past) pays nothing and one pushed into it pays by how far.
  The grid is rasterized once and smooth, so the model's interior is sampled coarsely.
* other: each other item's voxel center inside the model costs ``other_weight`` times its depth
  less half a voxel, up to one (a touching neighbour costs nothing, a mislabelled voxel at most
  one); taken at the centers themselves, as another item is a shell one voxel thick.
* bin: ``bin_weight * sum((leave / voxel)^2)``, ``leave`` how far the model's extent leaves the
  bin's inner box along each bin axis (walls, floor, ceiling).
* support: ``support_weight`` per voxel of the model's bottom above the bin floor: a weak prior
  for where nothing else sets the height (an item stacked on another is held by the others).
* tilt: ``tilt_weight * (tilt_x^2 + tilt_y^2) / tilt_scale^2``, a prior that items rest on a face.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.ndimage

from shelfpick.perception.model_shape import (
    BOX,
    COMPOSITE,
    CYLINDER,
    PRIMITIVE_KINDS,
    SHAPE_KINDS,
    SPHERE,
    Part,
    half_extents_Bin,
    interior_samples_M,
    signed_distance_M,
)

__all__ = [
    "BOX", "COMPOSITE", "CYLINDER", "PRIMITIVE_KINDS", "SHAPE_KINDS", "SPHERE", "Part",
    "half_extents_Bin", "interior_samples_M", "signed_distance_M",
]
NUM_DOFS = 6
X, Y, Z, YAW, TILT_X, TILT_Y = range(NUM_DOFS)
# Points (poses x (target + other voxels + samples)) per numpy batch: bounds the temporaries.
_BATCH_POINTS = 300_000


@dataclasses.dataclass(frozen=True)
class CostWeights:
    """The weights of the cost's terms (see the module docstring); lengths in voxels."""

    surface_tolerance_voxels: float = 2.0
    free_weight: float = 1.0
    max_free_depth_voxels: float = 4.0
    other_weight: float = 1.0
    bin_weight: float = 200.0
    support_weight: float = 0.05
    tilt_weight: float = 20.0
    tilt_scale_deg: float = 10.0


@dataclasses.dataclass(frozen=True)
class Level:
    """One resolution of the evidence: target voxels and model interior samples.

    Attributes:
        target_Bin: (N, 3) target voxel centers (possibly a subset).
        target_scale: Full target count / N, so every level's cost is on the full scale.
        other_Bin: (K, 3) other items' voxel centers near the target (possibly a subset).
        other_scale: Full other count / K.
        samples_M: (S, 3) interior samples in the model frame.
        sample_weights: (S,) each sample's share of the model's volume, in voxels.
    """

    target_Bin: np.ndarray
    target_scale: float
    other_Bin: np.ndarray
    other_scale: float
    samples_M: np.ndarray
    sample_weights: np.ndarray


@dataclasses.dataclass(frozen=True)
class Problem:
    """A shape to place and the evidence to place it in (bin frame); ``parts`` are a
    composite's (:mod:`shelfpick.perception.model_shape`)."""

    kind: str
    half_size_m: np.ndarray
    axis: int | None
    voxel_size_m: float
    bin_half_size_m: np.ndarray
    free_depth_grid: np.ndarray
    grid_origin_Bin: np.ndarray
    weights: CostWeights
    levels: dict[str, Level]
    parts: tuple[Part, ...] = ()


# ------------------------------------------------------------------------------------------------
# Rotations.


def _axis_rotations(angles: np.ndarray, axis: int) -> np.ndarray:
    """(P, 3, 3) rotations by ``angles`` (rad) about a coordinate axis."""
    c, s = np.cos(angles), np.sin(angles)
    R = np.zeros(angles.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def rotations_Bin(R_rest: np.ndarray, thetas: np.ndarray) -> np.ndarray:
    """(P, 3, 3) ``R_BinModel`` of (P, 6) poses on one rest rotation."""
    thetas = np.asarray(thetas, dtype=np.float64).reshape(-1, NUM_DOFS)
    return (
        _axis_rotations(thetas[:, TILT_X], 0)
        @ _axis_rotations(thetas[:, TILT_Y], 1)
        @ _axis_rotations(thetas[:, YAW], 2)
        @ R_rest
    )


def rest_rotation(up_axis: int) -> np.ndarray:
    """The rotation that turns model axis ``up_axis`` to the bin's +z (identity for z)."""
    if up_axis == 0:
        return _axis_rotations(np.array(-math.pi / 2), 1)
    if up_axis == 1:
        return _axis_rotations(np.array(math.pi / 2), 0)
    return np.eye(3)


# ------------------------------------------------------------------------------------------------
# Evidence and cost.


def free_depth_grid(
    free_Bin: np.ndarray, anchor_Bin: np.ndarray, lower_Bin: np.ndarray, upper_Bin: np.ndarray,
    voxel_size_m: float, max_depth_voxels: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Rasterizes the free evidence into the depth grid (see the module docstring), its nodes on
    the evidence's lattice.

    Args:
        free_Bin: (M, 3) carved-free voxel centers.
        anchor_Bin: (3,) one voxel center of the lattice (a target voxel).
        lower_Bin: (3,) lower corner of the region that matters.
        upper_Bin: (3,) upper corner.
        voxel_size_m: The lattice spacing.
        max_depth_voxels: Depths are capped here.

    Returns:
        ``(grid (nx, ny, nz) float32, origin_Bin (3,))``: node ``(i, j, k)`` is at
        ``origin_Bin + (i, j, k) * voxel_size_m``; evidence outside the region is dropped.
    """
    origin = anchor_Bin - np.ceil((anchor_Bin - lower_Bin) / voxel_size_m) * voxel_size_m
    shape = np.floor((upper_Bin - origin) / voxel_size_m).astype(int) + 1
    ijk = np.rint((free_Bin - origin) / voxel_size_m).astype(np.int64)
    ijk = ijk[np.all((ijk >= 0) & (ijk < shape), axis=1)]
    free = np.zeros(tuple(shape), dtype=bool)
    free[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    # Taxicab distance (in voxels) to the nearest node that is not free: exact along the axes,
    # where the depth matters (a face pushed into free space), and ten times cheaper than the
    # Euclidean transform.
    depth = scipy.ndimage.distance_transform_cdt(free, metric="taxicab").astype(np.float32)
    np.minimum(depth, max_depth_voxels, out=depth)
    return depth, origin


def pose_costs(problem: Problem, level: str, R_rest: np.ndarray, thetas: np.ndarray) -> np.ndarray:
    """(P,) cost of (P, 6) poses on one rest rotation (lower is better)."""
    thetas = np.asarray(thetas, dtype=np.float64).reshape(-1, NUM_DOFS)
    data = problem.levels[level]
    per_pose = data.target_Bin.shape[0] + data.other_Bin.shape[0] + data.samples_M.shape[0]
    chunk = max(1, _BATCH_POINTS // max(per_pose, 1))
    costs = [
        _chunk_costs(problem, data, R_rest, thetas[start : start + chunk])
        for start in range(0, thetas.shape[0], chunk)
    ]
    return np.concatenate(costs)


def _chunk_costs(problem: Problem, data: Level, R_rest: np.ndarray, thetas: np.ndarray):
    weights = problem.weights
    voxel = problem.voxel_size_m
    R = rotations_Bin(R_rest, thetas)
    p = thetas[:, :3]
    # Row vectors: (t - p) R = (R^T (t - p))^T, the target in each model frame.
    target_M = (data.target_Bin[np.newaxis] - p[:, np.newaxis]) @ R
    d = signed_distance_M(problem.kind, problem.half_size_m, problem.axis, target_M,
                          problem.parts)
    tau = weights.surface_tolerance_voxels * voxel
    target_cost = np.minimum(d**2, tau**2).sum(axis=1) / tau**2 * data.target_scale
    # Samples in the bin frame, then in the grid's node coordinates.
    samples_Bin = data.samples_M[np.newaxis] @ np.transpose(R, (0, 2, 1)) + p[:, np.newaxis]
    nodes = ((samples_Bin - problem.grid_origin_Bin) / voxel).reshape(-1, 3).T
    depth = scipy.ndimage.map_coordinates(
        problem.free_depth_grid, nodes, order=1, mode="constant", cval=0.0, prefilter=False
    ).reshape(thetas.shape[0], -1)
    # Half a voxel of depth is the voxelization's own uncertainty of where the surface is.
    free_cost = weights.free_weight * (np.maximum(depth - 0.5, 0.0) @ data.sample_weights)
    other_cost = 0.0
    if data.other_Bin.shape[0]:
        other_M = (data.other_Bin[np.newaxis] - p[:, np.newaxis]) @ R
        other_depth = -signed_distance_M(
            problem.kind, problem.half_size_m, problem.axis, other_M, problem.parts
        )
        other_cost = weights.other_weight * data.other_scale * np.sum(
            np.clip(other_depth / voxel - 0.5, 0.0, 1.0), axis=1
        )
    extent = half_extents_Bin(problem.kind, problem.half_size_m, problem.axis, R)
    leave = np.maximum(np.abs(p) + extent - problem.bin_half_size_m, 0.0) / voxel
    bin_cost = weights.bin_weight * np.sum(leave**2, axis=1)
    # Items rest on something: where nothing else decides the height (the top unseen under the
    # bin's ceiling), a model on the floor beats one hovering.
    height = np.maximum(p[:, 2] - extent[:, 2] + problem.bin_half_size_m[2], 0.0) / voxel
    support_cost = weights.support_weight * height
    tilt = np.radians(weights.tilt_scale_deg)
    tilt_cost = weights.tilt_weight * (thetas[:, TILT_X] ** 2 + thetas[:, TILT_Y] ** 2) / tilt**2
    return target_cost + free_cost + other_cost + bin_cost + support_cost + tilt_cost


def build_problem(
    kind, half_size_m, axis, target_Bin, free_Bin, other_Bin, voxel, bin_half, weights, caps,
    parts: tuple[Part, ...] = (),
) -> tuple[Problem, np.ndarray, np.ndarray]:
    """The search problem (evidence levels, free-depth grid) and the seen target's extent.

    Args:
        kind, half_size_m, axis: The shape (``parts``: a composite's).
        target_Bin, free_Bin, other_Bin: (N, 3), (M, 3), (K, 3) evidence voxel centers.
        voxel: The voxel size.
        bin_half: (3,) half size of the bin's inner box.
        weights: The cost's weights.
        caps: ``(max_target_points, max_model_samples)`` of the medium level; the coarse one
            takes 300 of each, the full one 4 and 2 times as many.

    Returns:
        ``(problem, lower_Bin, upper_Bin)``: the problem and the seen target's robust extent.
    """
    # Robust extent of the seen target (a few stray voxels must not stretch it).
    if target_Bin.shape[0] >= 50:
        lower, upper = np.percentile(target_Bin, [1.0, 99.0], axis=0)
    else:
        lower, upper = target_Bin.min(axis=0), target_Bin.max(axis=0)
    # The model stays within its diameter of the seen extent, and inside the bin.
    reach = 2.0 * float(np.linalg.norm(half_size_m)) + 2.0 * voxel
    room = np.asarray(bin_half) + 2.0 * voxel
    region = np.maximum(lower - reach, -room), np.minimum(upper + reach, room)
    grid, origin = free_depth_grid(
        free_Bin, target_Bin[0], *region, voxel, weights.max_free_depth_voxels
    )
    other_Bin = other_Bin[np.all((other_Bin >= region[0]) & (other_Bin <= region[1]), axis=1)]
    max_points, max_samples = caps
    levels = {}
    for name, points_cap, samples_cap in (
        ("coarse", 300, 300),
        ("medium", max_points, max_samples),
        ("full", 4 * max_points, 2 * max_samples),
    ):
        target, other = subset(target_Bin, points_cap), subset(other_Bin, points_cap)
        samples, sample_weights = interior_samples_M(
            kind, half_size_m, axis, samples_cap, voxel, parts
        )
        levels[name] = Level(
            target, target_Bin.shape[0] / target.shape[0],
            other, other_Bin.shape[0] / max(other.shape[0], 1),
            samples, sample_weights,
        )
    problem = Problem(
        kind, half_size_m, axis, voxel, np.asarray(bin_half, dtype=np.float64), grid, origin,
        weights, levels, tuple(parts),
    )
    return problem, lower, upper


# ------------------------------------------------------------------------------------------------
# Search.


@dataclasses.dataclass(frozen=True)
class Candidate:
    """A pose hypothesis: which model axis is up, its rest rotation, its pose and its cost."""

    up_axis: int
    R_rest: np.ndarray
    theta: np.ndarray
    cost: float


def screen(
    problem: Problem,
    rests: list[tuple[int, np.ndarray, np.ndarray]],
    target_lower_Bin: np.ndarray,
    target_upper_Bin: np.ndarray,
) -> list[Candidate]:
    """The best starting position of each (rest, yaw) hypothesis, best first.

    A model larger than the target's extent along a bin axis can sit flush with either end of it
    (the seen part is its front, top or side) or centered on it; each combination is scored.

    Args:
        problem: The problem (its ``coarse`` level is used).
        rests: ``(up_axis, R_rest, yaws (Y,) rad)`` per resting pose.
        target_lower_Bin: (3,) lower corner of the target voxels' extent.
        target_upper_Bin: (3,) upper corner.
    """
    candidates = []
    for up_axis, R_rest, yaws in rests:
        thetas = np.zeros((len(yaws), NUM_DOFS))
        thetas[:, YAW] = yaws
        extent = half_extents_Bin(
            problem.kind, problem.half_size_m, problem.axis, rotations_Bin(R_rest, thetas)
        )
        starts = []
        for yaw, half in zip(yaws, extent, strict=True):
            per_axis = [
                _axis_starts(
                    target_lower_Bin[i], target_upper_Bin[i], half[i],
                    problem.bin_half_size_m[i], problem.voxel_size_m, vertical=i == Z,
                )
                for i in range(3)
            ]
            grids = np.meshgrid(*per_axis, indexing="ij")
            positions = np.stack([g.reshape(-1) for g in grids], axis=1)
            starts.append(np.column_stack([positions, np.full(len(positions), yaw)]))
        all_thetas = np.zeros((sum(len(s) for s in starts), NUM_DOFS))
        all_thetas[:, : YAW + 1] = np.concatenate(starts)
        costs = pose_costs(problem, "coarse", R_rest, all_thetas)
        # The best start of each yaw.
        for rows in np.split(np.arange(len(costs)), np.cumsum([len(s) for s in starts])[:-1]):
            best = rows[np.argmin(costs[rows])]
            candidates.append(Candidate(up_axis, R_rest, all_thetas[best], float(costs[best])))
    return sorted(candidates, key=lambda c: c.cost)


def _axis_starts(
    lower: float, upper: float, half: float, bin_half: float, voxel: float, vertical: bool
):
    """Start positions along one bin axis: flush with either end of the seen extent or centered
    on it, and vertically also resting on the floor (a thin item's voxels overhang it)."""
    middle = 0.5 * (lower + upper)
    if upper - lower + voxel >= 2.0 * half:
        options = [middle]
    else:
        options = [upper + 0.5 * voxel - half, middle, lower - 0.5 * voxel + half]
    # Keep inside the bin where the model fits (the bin term would push it back anyway).
    room = max(bin_half - half, 0.0)
    if vertical and lower - voxel <= -room:
        options.append(-room)
    return np.unique(np.clip(options, -room, room))


def pattern_search(
    problem: Problem, level: str, candidate: Candidate, active: np.ndarray, steps: np.ndarray,
    min_steps: np.ndarray, give_up_cost: float = math.inf, known: tuple[np.ndarray, ...] = (),
    patience: int = 8, max_iterations: int = 80,
) -> Candidate:
    """Hooke-Jeeves style descent: try +-step on every active dof at once (one batch), move to the
    best of those or of their combination; halve the steps when nothing improves.

    A hypothesis still costing more than ``give_up_cost`` after ``patience`` iterations is
    abandoned as it stands (a worse hypothesis than one already refined wanders for long), and
    one converging within a voxel and 3 degrees of a ``known`` pose (a refined one on the same
    rest: neighbouring yaws often fall into the same optimum) stops there.
    """
    theta = candidate.theta.copy()
    cost = float(pose_costs(problem, level, candidate.R_rest, theta)[0])
    steps = np.where(active, steps, 0.0).astype(np.float64)
    dofs = np.flatnonzero(active)
    tolerance = np.array([problem.voxel_size_m] * 3 + [math.radians(3.0)] * 3)
    for iteration in range(max_iterations):
        if np.all(steps[dofs] < min_steps[dofs]):
            break
        if iteration >= patience and cost > give_up_cost:
            break
        converging = np.all(steps[dofs] <= 0.5 * tolerance[dofs])
        if converging and any(np.all(np.abs(_wrapped(theta - k)) < tolerance) for k in known):
            break
        moves = np.zeros((2 * dofs.size, NUM_DOFS))
        moves[np.arange(dofs.size), dofs] = steps[dofs]
        moves[dofs.size + np.arange(dofs.size), dofs] = -steps[dofs]
        trials = theta + moves
        trial_costs = pose_costs(problem, level, candidate.R_rest, trials)
        best = int(np.argmin(trial_costs))
        improving = trial_costs < cost
        if improving.sum() > 1:
            # The pattern move: every improving single move at once.
            combined = theta + moves[improving].sum(axis=0)
            combined_cost = float(pose_costs(problem, level, candidate.R_rest, combined)[0])
            if combined_cost < trial_costs[best]:
                theta, cost = combined, combined_cost
                continue
        if trial_costs[best] < cost:
            theta, cost = trials[best], float(trial_costs[best])
        else:
            steps *= 0.5
    return Candidate(candidate.up_axis, candidate.R_rest, theta, cost)


def _wrapped(delta_theta: np.ndarray) -> np.ndarray:
    """A pose difference with its yaw wrapped to the hypotheses' half-turn period."""
    delta = delta_theta.copy()
    delta[YAW] = (delta[YAW] + math.pi / 2) % math.pi - math.pi / 2
    return delta


def profile_covariance(
    problem: Problem, level: str, candidate: Candidate, active: np.ndarray,
    base_steps: np.ndarray, nll_per_cost: float,
) -> np.ndarray:
    """(6, 6) pose covariance from the cost's profiles through the optimum.

    The cost times ``nll_per_cost`` is read as a negative log-likelihood; along each direction it
    is evaluated at ``+-{0.5, 1, 2, 4, 8, 16} * base_steps`` and the variance is the second
    moment of ``exp(-nll)`` (trapezoid rule). Unlike a Hessian at the minimum this stays right
    where the cost is flat-bottomed (a face's edge seen between voxel centers) or one-sided (the
    bin's floor). The position is profiled along the model's own axes, the directions an
    occluded item slides along (its hidden end), and rotated into the bin frame; the angles
    along their dofs. Each is profiled with the rest held (conditional variances); a direction
    that nothing constrains reaches the profile's end, 16 steps.
    """
    scales = np.array([0.5, 1.0, 2.0, 4.0, 8.0, 16.0])
    offsets = np.concatenate([-scales[::-1], [0.0], scales])
    R_BinModel = rotations_Bin(candidate.R_rest, candidate.theta)[0]
    directions = np.zeros((6, NUM_DOFS))
    directions[:3, :3] = R_BinModel.T  # row k: model axis k in the bin frame
    directions[3:, 3:] = np.eye(3)
    # The position is always free; an angle only where it is no symmetry.
    profiled = [X, Y, Z] + [k for k in (YAW, TILT_X, TILT_Y) if active[k]]
    thetas = np.concatenate([
        candidate.theta + np.outer(offsets * base_steps[k], directions[k]) for k in profiled
    ])
    costs = pose_costs(problem, level, candidate.R_rest, thetas).reshape(len(profiled), -1)
    variances = np.zeros(NUM_DOFS)
    for row, k in enumerate(profiled):
        density = np.exp(-nll_per_cost * (costs[row] - costs[row].min()))
        x = offsets * base_steps[k]
        variances[k] = _trapezoid(density * x**2, x) / _trapezoid(density, x)
    covariance = np.diag(variances)
    covariance[:3, :3] = R_BinModel @ np.diag(variances[:3]) @ R_BinModel.T
    return covariance


def _trapezoid(y: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum((y[1:] + y[:-1]) * np.diff(x)) / 2.0)


# ------------------------------------------------------------------------------------------------
# Hypotheses and symmetries.


def subset(points: np.ndarray, max_points: int) -> np.ndarray:
    """Every k-th point, at most about ``max_points`` (voxels come in grid order, so a stride
    keeps their spread)."""
    return points[:: max(1, math.ceil(points.shape[0] / max_points))]


def rest_hypotheses(kind: str, axis: int | None, yaw_step_deg: float):
    """``(up_axis, R_rest, yaws)`` of each resting hypothesis, with the yaws it needs: a box's
    yaw period is 180 degrees (its flips), a lying cylinder's too; a standing cylinder and a
    sphere need one. A composite is not symmetric like its envelope (a cup's straw at one end,
    a brush's handle on top): each of its 6 faces down, a full turn of yaws."""
    half_turn = np.arange(0.0, math.pi - 1e-9, math.radians(yaw_step_deg))
    if kind == COMPOSITE:
        full_turn = np.arange(0.0, 2.0 * math.pi - 1e-9, math.radians(yaw_step_deg))
        flip = _axis_rotations(np.array(math.pi), 0)
        return [
            (up, R, full_turn)
            for up in (2, 1, 0)
            for R in (rest_rotation(up), flip @ rest_rotation(up))
        ]
    if kind == SPHERE:
        return [(2, np.eye(3), np.zeros(1))]
    if kind == CYLINDER:
        lying_up = (axis + 1) % 3
        return [
            (axis, rest_rotation(axis), np.zeros(1)),
            (lying_up, rest_rotation(lying_up), half_turn),
        ]
    return [(up, rest_rotation(up), half_turn) for up in (2, 1, 0)]


def active_dofs(kind: str, axis: int | None, up_axis: int, refine_tilt: bool) -> np.ndarray:
    """(6,) which dofs a hypothesis refines: no yaw where it is a symmetry, tilt on request."""
    active = np.zeros(NUM_DOFS, dtype=bool)
    active[[X, Y, Z]] = True
    active[YAW] = not (kind == SPHERE or (kind == CYLINDER and up_axis == axis))
    active[[TILT_X, TILT_Y]] = refine_tilt and kind != SPHERE
    return active


def box_symmetries(size_m, tolerance_m: float = 1e-6) -> list[np.ndarray]:
    """The proper rotations (signed axis permutations) that map a box of ``size_m`` to itself,
    sides within ``tolerance_m`` counting as equal."""
    size = np.asarray(size_m, dtype=np.float64)
    symmetries = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        for signs in np.ndindex(2, 2, 2):
            G = np.zeros((3, 3))
            G[np.arange(3), perm] = np.where(np.array(signs) == 1, -1.0, 1.0)
            if np.linalg.det(G) > 0 and np.allclose(np.abs(G) @ size, size, atol=tolerance_m):
                symmetries.append(G)
    return symmetries


def symmetric_angle_rad(
    kind: str, size_m, axis: int | None, R_A: np.ndarray, R_B: np.ndarray,
    tolerance_m: float = 1e-6,
) -> float:
    """The smallest rotation between two orientations of a primitive, up to its symmetries: a
    box's (:func:`box_symmetries`), any turn about a cylinder's axis and its end-for-end flip,
    every rotation of a sphere."""
    if kind == SPHERE:
        return 0.0
    if kind == CYLINDER:
        return math.acos(min(abs(float(R_A[:, axis] @ R_B[:, axis])), 1.0))
    cosines = [(np.trace(R_A.T @ R_B @ G) - 1.0) / 2.0 for G in box_symmetries(size_m, tolerance_m)]
    return math.acos(float(np.clip(max(cosines), -1.0, 1.0)))
