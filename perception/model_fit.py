"""The target's pose from the map and the item's known shape: a model fit with an uncertainty.

The item database (the catalog's stand-in shape and outer dimensions, which an order comes with)
is a shape prior: this fits the item's primitive to the label map's evidence and reports an
oriented pose. Target voxels (the target's occupied shell) must lie on the model's surface;
voxels observed free (carved) and other items' voxels must stay outside it; the model must stay
inside the bin's inner box. So a partial view (only a front face seen) is completed by the known
dimensions: the hidden part extends into space nobody observed, never into carved space or
another item, and a touching neighbour neither pulls the model (its voxels explain nothing) nor
lets it grow into it (its voxels are a penalty).

Shapes. The catalog's kinds map to shapes (:mod:`shelfpick.perception.model_shape`), posed like
the item's body frame (:mod:`shelfpick.models.items`: at the bounding box's center, longest
dimension along x, shortest along z):

* ``box`` (size ``dims_m``): ``box`` and ``slab`` (folded cloth).
* ``composite``: the items whose envelope box has gaps, as the union of the solids
  ``models/items.py`` builds for the shape and dims (``shape_solids``): ``brush`` (sleeve +
  handle on top), ``bear`` (torso + head), ``scissors``, ``dumbbell`` (two heads on a bar),
  ``three_spheres`` (balls on a card) and ``sippy_cup`` (body with handles across y). The
  camera sees carved space through their gaps; inside the envelope it costs only where a part
  is. Their pose is the envelope's, and so are their size and symmetries in the reports.
* ``cylinder`` along the model's x: ``cylinder``, ``bottle``, ``cup`` (radius
  ``(middle + shortest) / 4``, length ``longest``, as ``models/items.py`` builds them); along z:
  ``ring`` and ``bowl`` (radius ``(longest + middle) / 4``, length ``shortest``).
* ``sphere``: ``sphere`` (radius ``longest / 2``).

Method (the cost and the search are in :mod:`shelfpick.perception.model_fit_search`): resting
hypotheses (a box on each of its 3 face pairs, a composite on each of its 6 faces, a cylinder
standing or lying, a sphere) times yaws every ``yaw_step_deg`` are screened on a subset of the
evidence, the best few refined by a pattern search over position, yaw and a small tilt, the best
polished on more of the evidence.
The uncertainty is each dof's profile of the cost (read as a negative log-likelihood), plus the
spread of the hypotheses nearly as good, plus the voxel grid's quantization.

Arrays are in meters; ``*_W`` in world, ``*_Bin`` in the bin frame (z up), ``*_M`` in the model's.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.math import RigidTransform

from shelfpick.models.catalog import BACKGROUND_LABEL, CatalogItem
from shelfpick.models.items import shape_solids
from shelfpick.models.shelf import BinBox
from shelfpick.perception import model_fit_search as search
from shelfpick.perception.camera_model import as_pose_matrix, invert_pose
from shelfpick.perception.label_map import NO_LABEL, LabelOccupancyMap
from shelfpick.perception.model_shape import part_from_solid
from shelfpick.perception.target_segment import target_segment_mask

# Catalog shape kind -> (primitive, cylinder axis in the model frame).
PRIMITIVE_OF_SHAPE: dict[str, tuple[str, int | None]] = {
    "box": (search.BOX, None),
    "slab": (search.BOX, None),
    "brush": (search.COMPOSITE, None),
    "bear": (search.COMPOSITE, None),
    "scissors": (search.COMPOSITE, None),
    "dumbbell": (search.COMPOSITE, None),
    "three_spheres": (search.COMPOSITE, None),
    "sippy_cup": (search.COMPOSITE, None),
    "cylinder": (search.CYLINDER, 0),
    "bottle": (search.CYLINDER, 0),
    "cup": (search.CYLINDER, 0),
    "ring": (search.CYLINDER, 2),
    "bowl": (search.CYLINDER, 2),
    "sphere": (search.SPHERE, None),
}
"""Which primitive stands in for each catalog shape kind (see the module docstring)."""

# A pose error of a refused fit.
_NO_ERROR = (math.nan, math.nan)


@dataclasses.dataclass(frozen=True)
class ModelPrimitive:
    """The primitive fitted for one item.

    Attributes:
        kind: ``box``, ``cylinder``, ``sphere`` or ``composite``.
        size_m: (3,) extents along the model's x, y, z (a composite's envelope).
        axis: The cylinder's axis of revolution in the model frame (0 = x, 2 = z); None otherwise.
        source_shape: The catalog shape kind it stands in for.
        parts: A composite's solids in the model frame; empty otherwise.
    """

    kind: str
    size_m: tuple[float, float, float]
    axis: int | None
    source_shape: str
    parts: tuple[search.Part, ...] = ()

    @property
    def half_size_m(self) -> np.ndarray:
        return 0.5 * np.asarray(self.size_m, dtype=np.float64)

    def signed_distance_M(self, points_M) -> np.ndarray:
        """Signed distance (m, < 0 inside) of (..., 3) model-frame points to the surface."""
        return search.signed_distance_M(
            self.kind, self.half_size_m, self.axis, points_M, self.parts
        )


def model_primitive(shape: str, dims_m) -> ModelPrimitive:
    """The primitive standing in for a catalog shape kind with outer dims (longest, middle,
    shortest).

    Raises:
        ValueError: naming an unknown shape kind or bad dims.
    """
    if shape not in PRIMITIVE_OF_SHAPE:
        raise ValueError(
            f"unknown shape {shape!r}: expected one of {', '.join(sorted(PRIMITIVE_OF_SHAPE))}"
        )
    dims = np.asarray(dims_m, dtype=np.float64)
    if dims.shape != (3,) or not np.all(np.isfinite(dims)) or not np.all(dims > 0):
        raise ValueError(f"dims_m must be 3 finite positive lengths, got {np.ravel(dims_m)}")
    longest, middle, shortest = (float(d) for d in dims)
    kind, axis = PRIMITIVE_OF_SHAPE[shape]
    if kind == search.COMPOSITE:
        parts = tuple(
            part_from_solid(solid.kind, solid.params, solid.X_BG.GetAsMatrix4())
            for solid in shape_solids(shape, dims)
        )
        return ModelPrimitive(kind, (longest, middle, shortest), None, shape, parts)
    if kind == search.BOX:
        size = (longest, middle, shortest)
    elif kind == search.SPHERE:
        size = (longest, longest, longest)
    elif axis == 0:
        diameter = 0.5 * (middle + shortest)
        size = (longest, diameter, diameter)
    else:
        diameter = 0.5 * (longest + middle)
        size = (diameter, diameter, shortest)
    return ModelPrimitive(kind, size, axis, shape)


@dataclasses.dataclass(frozen=True)
class ModelFitConfig:
    """Settings of the fit.

    Attributes:
        yaw_step_deg: Spacing of the screened yaws (the refinement covers the gaps).
        refine_tilt: Also refine a tilt about the bin's two horizontal axes (leaning items).
        num_refined: Screened hypotheses that are refined, for a box's (3 rests times half a
            turn of yaws); a shape with more (a composite's 6 rests times a full turn) refines
            as large a share of its own.
        min_target_voxels: Fewer target voxels refuse the fit (``reason``).
        min_explained_fraction: A best fit explaining fewer target voxels is refused.
        max_bin_leave_voxels: A best fit leaving the bin by more is refused.
        surface_noise_voxels: Standard deviation of a target voxel's distance to the surface,
            for the uncertainty (voxelization alone gives 0.29).
        alternative_score_scale: Refined hypotheses whose score is within about this of the
            best's add their spread to the uncertainty (weight ``exp(-score gap / scale)``,
            the gap counted over at least 200 voxels).
        max_target_points: Target (and other items') voxels used while refining and for the
            uncertainty (a stride subset); the final polish takes 4 times as many, the
            explained fraction all.
        max_model_samples: Interior samples of the model while refining (twice as many for
            the polish).
        weights: The cost's weights.
    """

    yaw_step_deg: float = 15.0
    refine_tilt: bool = True
    num_refined: int = 4
    min_target_voxels: int = 20
    min_explained_fraction: float = 0.5
    max_bin_leave_voxels: float = 2.0
    surface_noise_voxels: float = 0.5
    alternative_score_scale: float = 0.01
    max_target_points: int = 500
    max_model_samples: int = 600
    weights: search.CostWeights = dataclasses.field(default_factory=search.CostWeights)

    def validate(self) -> None:
        """Raises ValueError naming the first bad field and its value."""
        for name in (
            "yaw_step_deg", "surface_noise_voxels", "max_bin_leave_voxels",
            "alternative_score_scale",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"ModelFitConfig.{name} must be finite and > 0, got {value!r}")
        for name in ("num_refined", "min_target_voxels", "max_target_points", "max_model_samples"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"ModelFitConfig.{name} must be an integer >= 1, got {value!r}")
        if not 0.0 <= self.min_explained_fraction <= 1.0:
            raise ValueError(
                "ModelFitConfig.min_explained_fraction must be in [0, 1], got "
                f"{self.min_explained_fraction!r}"
            )


@dataclasses.dataclass(frozen=True)
class ModelFit:
    """A fitted model of the target, or a refused fit (``reason`` set).

    Attributes:
        primitive: The fitted primitive (its kind, size and catalog shape).
        X_WModel: (4, 4) pose of the model frame (the item's body frame convention); None when
            the fit was refused before fitting (too few voxels).
        score: ``1 - cost / num_target_voxels``: about 0.98 for a perfect fit at voxel
            resolution, lower with unexplained voxels and overlaps; NaN when not fitted.
        position_std_m: (3,) standard deviation of the center along the world axes.
        yaw_std_deg: Standard deviation of the yaw about the bin's vertical, plus the
            orientation spread (symmetry-aware angle) of the other hypotheses that explain the
            evidence nearly as well (a near-square box's quarter turn); about 0 where yaw is a
            symmetry of the fitted model (a standing cylinder, a sphere).
        num_target_voxels: Target voxels given.
        explained_fraction: Target voxels inside the model or within one voxel of its surface.
        up_axis: The model axis that points (most nearly) up; -1 when not fitted.
        reason: Why the fit is refused; None for a fit to use.
    """

    primitive: ModelPrimitive
    X_WModel: np.ndarray | None
    score: float
    position_std_m: np.ndarray
    yaw_std_deg: float
    num_target_voxels: int
    explained_fraction: float
    up_axis: int = -1
    reason: str | None = None

    @property
    def ok(self) -> bool:
        """Whether the fit can be used (not refused)."""
        return self.reason is None

    @property
    def shape(self) -> str:
        """The shape kind: ``box``, ``cylinder``, ``sphere`` or ``composite``."""
        return self.primitive.kind

    @property
    def size_m(self) -> np.ndarray:
        """(3,) extents of the model along its own x, y, z."""
        return np.asarray(self.primitive.size_m, dtype=np.float64)

    @property
    def center_W(self) -> np.ndarray | None:
        """(3,) the model's center in world, None when not fitted."""
        return None if self.X_WModel is None else self.X_WModel[:3, 3].copy()

    def corners_W(self) -> np.ndarray | None:
        """(8, 3) corners of the model's box (for a cylinder or sphere, its bounding box in the
        model frame), in world; None when not fitted."""
        if self.X_WModel is None:
            return None
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        corners_M = signs * self.primitive.half_size_m
        return corners_M @ self.X_WModel[:3, :3].T + self.X_WModel[:3, 3]

    def contains_W(self, points_W, margin_m: float = 0.0) -> np.ndarray:
        """(N,) whether world points lie inside the model grown by ``margin_m`` (shrunk when
        negative); all False when not fitted."""
        points_W = np.asarray(points_W, dtype=np.float64).reshape(-1, 3)
        if self.X_WModel is None:
            return np.zeros(points_W.shape[0], dtype=bool)
        X_ModelW = invert_pose(self.X_WModel)
        points_M = points_W @ X_ModelW[:3, :3].T + X_ModelW[:3, 3]
        return self.primitive.signed_distance_M(points_M) <= margin_m


@dataclasses.dataclass(frozen=True)
class MapEvidence:
    """The map's evidence about the target, as plain arrays.

    Attributes:
        target_points_W: (N, 3) centers of the target's occupied voxels (its shell, specks
            removed).
        free_points_W: (M, 3) centers of voxels observed free (carved and occupied by no label).
        other_points_W: (K, 3) centers of voxels occupied by other items.
        voxel_size_m: The voxel edge length.
    """

    target_points_W: np.ndarray
    free_points_W: np.ndarray
    other_points_W: np.ndarray
    voxel_size_m: float


def map_evidence(
    label_map: LabelOccupancyMap, target_label: int, include_background: bool = False
) -> MapEvidence:
    """Extracts the fit's evidence from a label occupancy map.

    Args:
        label_map: The fused map.
        target_label: The target's label.
        include_background: Count background-labelled voxels as other items'. Off by default,
            as in :mod:`shelfpick.perception.target_segment`: inside a bin the background is its
            floor and walls (which the bin box already bounds), and a background voxel among the
            target's is a segmentation error on the target's surface.

    Returns:
        The :class:`MapEvidence`.
    """
    shell = target_segment_mask(label_map, target_label, solid_completion=False).reshape(-1)
    labels = label_map.label_flat()
    free = (label_map.miss_count > 0) & (labels == NO_LABEL)
    other = (labels != NO_LABEL) & (labels != target_label)
    if not include_background:
        other &= labels != BACKGROUND_LABEL
    grid = label_map.grid
    return MapEvidence(
        target_points_W=grid.centers_W(np.flatnonzero(shell)),
        free_points_W=grid.centers_W(np.flatnonzero(free)),
        other_points_W=grid.centers_W(np.flatnonzero(other)),
        voxel_size_m=grid.voxel_size_m,
    )


def fit_model_to_map(
    label_map: LabelOccupancyMap,
    item: CatalogItem,
    bin_box: BinBox | None = None,
    config: ModelFitConfig | None = None,
) -> ModelFit:
    """Fits ``item``'s model to its evidence in ``label_map`` (its label is ``item.label``).

    Args:
        label_map: The fused map.
        item: The target's catalog entry.
        bin_box: The bin's inner box in world (:func:`shelfpick.models.shelf.bin_inner_box_W`);
            None uses the map's clip box.
        config: The fit's settings.
    """
    evidence = map_evidence(label_map, item.label)
    return fit_model(
        item.shape, item.dims_m, evidence.target_points_W, evidence.free_points_W,
        evidence.other_points_W, evidence.voxel_size_m,
        bin_box if bin_box is not None else map_clip_box(label_map), config,
    )


def map_clip_box(label_map: LabelOccupancyMap) -> BinBox:
    """The map's clip box as a bin box in world."""
    return BinBox(
        name="map_clip_box",
        X_ShelfBin=RigidTransform(label_map.grid.X_WBox),
        size_m=np.asarray(label_map.grid.size_m, dtype=np.float64),
        expressed_in="world",
    )


def fit_model(
    shape: str,
    dims_m,
    target_points_W,
    free_points_W,
    other_points_W,
    voxel_size_m: float,
    bin_box: BinBox,
    config: ModelFitConfig | None = None,
) -> ModelFit:
    """Fits the primitive of a catalog shape to voxel evidence (see the module docstring).

    Args:
        shape: The catalog shape kind (``CatalogItem.shape``).
        dims_m: The outer dims (longest, middle, shortest) (``CatalogItem.dims_m``).
        target_points_W: (N, 3) target voxel centers in world.
        free_points_W: (M, 3) carved-free voxel centers (M may be 0).
        other_points_W: (K, 3) other items' voxel centers (K may be 0).
        voxel_size_m: The voxel edge length.
        bin_box: The bin's inner box in world (``expressed_in == "world"``).
        config: The fit's settings.

    Returns:
        The :class:`ModelFit`; refused (``reason`` set) with too few target voxels, a best model
        that explains too few of them or that cannot stay inside the bin.

    Raises:
        ValueError: naming a bad shape, dims, voxel size, array (wrong shape, not finite) or bin
            box.
    """
    config = config if config is not None else ModelFitConfig()
    config.validate()
    primitive = model_primitive(shape, dims_m)
    voxel_size_m = _checked_voxel_size(voxel_size_m)
    target_W = _checked_points(target_points_W, "target_points_W")
    free_W = _checked_points(free_points_W, "free_points_W")
    other_W = _checked_points(other_points_W, "other_points_W")
    X_WBin, bin_size_m = _checked_bin_box(bin_box)
    num_target = target_W.shape[0]
    if num_target < config.min_target_voxels:
        return _refused(
            primitive,
            num_target,
            f"too few target voxels: {num_target} < min_target_voxels {config.min_target_voxels}",
        )
    X_BinW = invert_pose(X_WBin)
    target_Bin, free_Bin, other_Bin = (
        points_W @ X_BinW[:3, :3].T + X_BinW[:3, 3] for points_W in (target_W, free_W, other_W)
    )
    problem, lower, upper = search.build_problem(
        primitive.kind, primitive.half_size_m, primitive.axis, target_Bin, free_Bin, other_Bin,
        voxel_size_m, 0.5 * bin_size_m, config.weights,
        (config.max_target_points, config.max_model_samples), primitive.parts,
    )
    best, refined = _search(problem, primitive, lower, upper, num_target, config)
    return _result(problem, primitive, best, refined, target_Bin, X_WBin, config)


def _checked_voxel_size(voxel_size_m) -> float:
    try:
        value = float(voxel_size_m)
    except (TypeError, ValueError) as error:
        raise ValueError(f"voxel_size_m must be a number, got {voxel_size_m!r}") from error
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"voxel_size_m must be finite and > 0, got {voxel_size_m!r}")
    return value


def _checked_points(points, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.size == 0:
        return np.zeros((0, 3))
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must be an (N, 3) array, got shape {array.shape}")
    finite = np.all(np.isfinite(array), axis=1)
    if not finite.all():
        row = int(np.flatnonzero(~finite)[0])
        raise ValueError(f"{name} is not finite at row {row}: {array[row].tolist()}")
    return array


def _checked_bin_box(bin_box: BinBox) -> tuple[np.ndarray, np.ndarray]:
    if getattr(bin_box, "expressed_in", None) != "world":
        raise ValueError(
            "bin_box must be expressed in world (shelfpick.models.shelf.bin_inner_box_W), got "
            f"expressed_in={getattr(bin_box, 'expressed_in', None)!r}"
        )
    X_WBin = as_pose_matrix(bin_box.X_ShelfBin, "bin_box.X_ShelfBin")
    size = np.asarray(bin_box.size_m, dtype=np.float64)
    if size.shape != (3,) or not np.all(np.isfinite(size)) or not np.all(size > 0):
        raise ValueError(f"bin_box.size_m must be 3 finite positive lengths, got {size.tolist()}")
    return X_WBin, size


def _refused(primitive: ModelPrimitive, num_target: int, reason: str) -> ModelFit:
    nan = math.nan
    return ModelFit(primitive, None, nan, np.full(3, nan), nan, num_target, 0.0, reason=reason)


def _search(problem, primitive, lower, upper, num_target, config):
    """Screens, refines the best few on the medium level, polishes the best on the full one.

    Returns:
        ``(best, refined)``: the polished best candidate and every refined one (full-level cost).
    """
    kind, axis, voxel = primitive.kind, primitive.axis, problem.voxel_size_m
    rests = search.rest_hypotheses(kind, axis, config.yaw_step_deg)
    screened = search.screen(problem, rests, lower, upper)
    steps = np.array([1.5 * voxel] * 3 + list(np.radians([0.4 * config.yaw_step_deg, 4, 4])))
    min_steps = np.array([0.1 * voxel] * 3 + [math.radians(0.2)] * 3)
    refined = []
    give_up_cost = math.inf
    box_rests = search.rest_hypotheses(search.BOX, None, config.yaw_step_deg)
    share = max(1.0, sum(len(y) for *_, y in rests) / sum(len(y) for *_, y in box_rests))
    for candidate in screened[: math.ceil(config.num_refined * share)]:
        active = search.active_dofs(kind, axis, candidate.up_axis, config.refine_tilt)
        known = tuple(c.theta for c in refined if np.array_equal(c.R_rest, candidate.R_rest))
        result = search.pattern_search(
            problem, "medium", candidate, active, steps, 2.5 * min_steps, give_up_cost, known
        )
        refined.append(result)
        # A hypothesis much worse than the best refined one is not worth refining to the end.
        give_up_cost = min(give_up_cost, result.cost + 0.1 * num_target + 5.0)
    refined.sort(key=lambda c: c.cost)
    active = search.active_dofs(kind, axis, refined[0].up_axis, config.refine_tilt)
    # The medium level stops at 2.5 times the final resolution; the polish goes on from there.
    best = search.pattern_search(problem, "full", refined[0], active, 0.2 * steps, min_steps)
    others = [
        dataclasses.replace(c, cost=float(search.pose_costs(problem, "full", c.R_rest, c.theta)[0]))
        for c in refined[1:]
    ]
    return best, [best] + others


def _result(problem, primitive, best, refined, target_Bin, X_WBin, config) -> ModelFit:
    """The :class:`ModelFit` of the polished best candidate (``target_Bin``: every target
    voxel)."""
    num_target, voxel = target_Bin.shape[0], problem.voxel_size_m
    X_BinModel = np.eye(4)
    X_BinModel[:3, :3] = R_BinModel = search.rotations_Bin(best.R_rest, best.theta)[0]
    X_BinModel[:3, 3] = best.theta[:3]
    d = primitive.signed_distance_M((target_Bin - best.theta[:3]) @ R_BinModel)
    explained = float(np.mean(d <= voxel))
    covariance = _covariance(problem, primitive, best, refined, num_target, config)
    position_cov_W = X_WBin[:3, :3] @ covariance[:3, :3] @ X_WBin[:3, :3].T
    extent = search.half_extents_Bin(primitive.kind, problem.half_size_m, primitive.axis,
                                     R_BinModel)[0]
    leave = float(np.max(np.abs(best.theta[:3]) + extent - problem.bin_half_size_m))
    reason = None
    if explained < config.min_explained_fraction:
        reason = (
            f"the best model explains {explained:.0%} of the target voxels "
            f"(< min_explained_fraction {config.min_explained_fraction:.0%})"
        )
    elif leave > config.max_bin_leave_voxels * voxel:
        reason = f"the best model leaves the bin by {1000 * leave:.0f} mm"
    return ModelFit(
        primitive=primitive,
        X_WModel=X_WBin @ X_BinModel,
        score=1.0 - best.cost / num_target,
        position_std_m=np.sqrt(np.maximum(np.diag(position_cov_W), 0.0)),
        yaw_std_deg=math.degrees(math.sqrt(max(covariance[search.YAW, search.YAW], 0.0))),
        num_target_voxels=num_target,
        explained_fraction=explained,
        up_axis=int(np.argmax(np.abs(R_BinModel[2]))),
        reason=reason,
    )


def _covariance(problem, primitive, best, refined, num_target, config) -> np.ndarray:
    """(6, 6) pose covariance in the bin frame: each dof's profile variance, the spread of the
    refined hypotheses nearly as good, and the voxel grid's quantization."""
    tau = config.weights.surface_tolerance_voxels
    # The cost per target voxel is d^2 / tau^2; a Gaussian's nll is d^2 / (2 sigma^2).
    nll_per_cost = tau**2 / (2.0 * config.surface_noise_voxels**2)
    active = search.active_dofs(primitive.kind, primitive.axis, best.up_axis, config.refine_tilt)
    base_steps = np.array([problem.voxel_size_m] * 3 + [math.radians(1.0)] * 3)
    covariance = search.profile_covariance(
        problem, "medium", best, active, base_steps, nll_per_cost
    )
    # A hypothesis is as plausible as its score is close to the best's, whatever the voxel count
    # (a face's voxels err together: two hypotheses differ by more than independent errors);
    # with few voxels, a cost gap of a couple of voxels means nothing.
    scale = config.alternative_score_scale * max(num_target, 200)
    weights = np.array([math.exp(-(c.cost - best.cost) / scale) for c in refined])
    weights /= weights.sum()
    R_best = search.rotations_Bin(best.R_rest, best.theta)[0]
    for weight, candidate in zip(weights[1:], refined[1:], strict=True):
        if weight < 1e-6:
            continue
        offset = candidate.theta[:3] - best.theta[:3]
        covariance[:3, :3] += weight * np.outer(offset, offset)
        R = search.rotations_Bin(candidate.R_rest, candidate.theta)[0]
        angle = search.symmetric_angle_rad(
            primitive.kind, primitive.size_m, primitive.axis, R_best, R
        )
        covariance[search.YAW, search.YAW] += weight * angle**2
    # Every voxel of a face shares where the face cuts its layer of voxels, so no number of
    # voxels averages that quantization (v / sqrt(12)) away; the yaw is as unsure as a face's
    # two ends are.
    quantization_m = problem.voxel_size_m / math.sqrt(12.0)
    covariance[:3, :3] += quantization_m**2 * np.eye(3)
    if active[search.YAW]:
        horizontal = np.delete(2.0 * problem.half_size_m, best.up_axis)
        covariance[search.YAW, search.YAW] += 2.0 * (quantization_m / horizontal.max()) ** 2
    return covariance


def pose_error(
    fit: ModelFit, X_WItem_true, shape: str, dims_m, equal_dims_tolerance_m: float = 0.0
) -> tuple[float, float]:
    """Position (m) and orientation (deg) error of a fit against the item's true pose.

    The orientation error is the smallest rotation from the fitted orientation to any orientation
    of the item's primitive that looks the same: a box's 180-degree flips about its axes (and the
    axis swaps of equal sides), any rotation about a cylinder's axis (so only the axis direction
    counts, either way along it), anything for a sphere. The item's own asymmetries that the
    primitive cannot see (a bottle's neck, a cup's opening) are not counted.

    Args:
        fit: The fit.
        X_WItem_true: The item body's true pose (RigidTransform or 4x4), from measurement only.
        shape: The item's catalog shape kind.
        dims_m: Its dims (longest, middle, shortest).
        equal_dims_tolerance_m: A box's sides that differ by less count as equal, so their
            swap is a symmetry too (a toothbrush's 29 x 26 mm section at 5 mm voxels); 0
            counts only exact symmetries.

    Returns:
        ``(position_error_m, orientation_error_deg)``; NaNs for a fit without a pose.

    Raises:
        ValueError: naming a bad shape, dims, pose or tolerance.
    """
    primitive = model_primitive(shape, dims_m)
    X_true = as_pose_matrix(X_WItem_true, "X_WItem_true")
    if not (math.isfinite(equal_dims_tolerance_m) and equal_dims_tolerance_m >= 0):
        raise ValueError(
            f"equal_dims_tolerance_m must be finite and >= 0, got {equal_dims_tolerance_m!r}"
        )
    if fit.X_WModel is None:
        return _NO_ERROR
    angle = search.symmetric_angle_rad(
        primitive.kind, primitive.size_m, primitive.axis, fit.X_WModel[:3, :3], X_true[:3, :3],
        max(equal_dims_tolerance_m, 1e-6),
    )
    return float(np.linalg.norm(fit.X_WModel[:3, 3] - X_true[:3, 3])), math.degrees(angle)
