"""Tests for perception/model_fit.py: the target's model fitted to synthetic voxel evidence.

The evidence is made the way a label map sees a bin from one side: parallel rays from a far
camera along ``camera_Bin`` enter through the bin's front opening and stop at the first item or
at the bin's walls; the items' hit voxels are their labels' (the target's, or another label's
for the others), and the voxels along each ray up to 1.5 voxels before its hit are carved (the
integrator's carve margin leaves the voxel before a surface). Only faces turned toward the camera
are seen, and nothing behind another item. Voxels are on the bin's lattice, as the map's grid is,
and the shelf is displaced and yawed in world. One test fuses real views with the integrator.
"""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from shelfpick.models.catalog import item_by_name, load_catalog
from shelfpick.models.shelf import BinBox, bin_inner_box_W
from shelfpick.perception.camera_model import CameraIntrinsics, SceneBox, look_at, render_boxes
from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap
from shelfpick.perception.map_integrator import integrate_frame
from shelfpick.perception.model_fit import (
    PRIMITIVE_OF_SHAPE,
    ModelFit,
    ModelFitConfig,
    fit_model,
    fit_model_to_map,
    map_evidence,
    model_primitive,
    pose_error,
)

VOXEL_M = 0.005
X_WSHELF = RigidTransform(RollPitchYaw(0.0, 0.0, math.radians(4.0)), [0.6, 0.05, 0.0])
BIN_BOX = bin_inner_box_W("bin_E", X_WSHELF)
BIN_SIZE_M = np.asarray(BIN_BOX.size_m, dtype=float)
X_WBIN = BIN_BOX.X_ShelfBin
FRONT_CAMERA_Bin = np.array([1.0, 0.0, 0.0])
ELEVATED_CAMERA_Bin = np.array([1.0, 0.0, 0.5]) / math.hypot(1.0, 0.5)
MAX_CENTER_ERROR_M = 0.008
MAX_ANGLE_ERROR_DEG = 10.0


def pose_Bin(p_Bin, yaw_deg=0.0, roll_deg=0.0, pitch_deg=0.0) -> np.ndarray:
    """A 4x4 pose in the bin frame."""
    X = np.eye(4)
    X[:3, :3] = RotationMatrix(
        RollPitchYaw(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
    ).matrix()
    X[:3, 3] = p_Bin
    return X


def resting_z(primitive, X_BinItem) -> float:
    """The z of the item's center that puts its lowest point on the bin floor."""
    if primitive.kind == "sphere":
        return -BIN_SIZE_M[2] / 2 + primitive.half_size_m[0]
    R = X_BinItem[:3, :3]
    corners = surface_points_M(primitive, 0.004)[0] @ R.T
    return -BIN_SIZE_M[2] / 2 - corners[:, 2].min()


def surface_points_M(primitive, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on the primitive's surface and their outward normals, in the model frame."""
    half = primitive.half_size_m
    points, normals = [], []
    if primitive.kind == "box":
        for axis in range(3):
            a, b = [i for i in range(3) if i != axis]
            u = np.arange(-half[a], half[a] + 1e-9, spacing_m)
            v = np.arange(-half[b], half[b] + 1e-9, spacing_m)
            uu, vv = (g.reshape(-1) for g in np.meshgrid(u, v, indexing="ij"))
            for sign in (-1.0, 1.0):
                face = np.zeros((uu.size, 3))
                face[:, a], face[:, b], face[:, axis] = uu, vv, sign * half[axis]
                normal = np.zeros((uu.size, 3))
                normal[:, axis] = sign
                points.append(face)
                normals.append(normal)
        return np.concatenate(points), np.concatenate(normals)
    axis = primitive.axis
    a, b = [i for i in range(3) if i != axis]
    radius, length_half = half[a], half[axis]
    angles = np.arange(0.0, 2 * math.pi, spacing_m / radius)
    heights = np.arange(-length_half, length_half + 1e-9, spacing_m)
    aa, hh = (g.reshape(-1) for g in np.meshgrid(angles, heights, indexing="ij"))
    side = np.zeros((aa.size, 3))
    side[:, a], side[:, b], side[:, axis] = radius * np.cos(aa), radius * np.sin(aa), hh
    side_normal = np.zeros_like(side)
    side_normal[:, a], side_normal[:, b] = np.cos(aa), np.sin(aa)
    points.append(side)
    normals.append(side_normal)
    grid = np.arange(-radius, radius + 1e-9, spacing_m)
    ua, ub = (g.reshape(-1) for g in np.meshgrid(grid, grid, indexing="ij"))
    inside = ua**2 + ub**2 <= radius**2
    for sign in (-1.0, 1.0):
        cap = np.zeros((int(inside.sum()), 3))
        cap[:, a], cap[:, b], cap[:, axis] = ua[inside], ub[inside], sign * length_half
        normal = np.zeros_like(cap)
        normal[:, axis] = sign
        points.append(cap)
        normals.append(normal)
    return np.concatenate(points), np.concatenate(normals)


GRID_SHAPE = tuple(int(n) for n in np.ceil(BIN_SIZE_M / VOXEL_M - 1e-6))


def voxel_codes(points_Bin: np.ndarray) -> np.ndarray:
    """Sorted unique flat indices of the bin-grid voxels holding points (inside the bin)."""
    ijk = np.floor((points_Bin + BIN_SIZE_M / 2) / VOXEL_M).astype(np.int64)
    ijk = ijk[np.all((ijk >= 0) & (ijk < GRID_SHAPE), axis=1)]
    return np.unique(np.ravel_multi_index(ijk.T, GRID_SHAPE))


def code_centers_W(codes: np.ndarray) -> np.ndarray:
    ijk = np.stack(np.unravel_index(codes, GRID_SHAPE), axis=1)
    centers_Bin = (ijk + 0.5) * VOXEL_M - BIN_SIZE_M / 2
    return X_WBIN.multiply(centers_Bin.T).T.reshape(-1, 3)


def ray_hits_Bin(items, camera_Bin, spacing_m):
    """Casts parallel rays (a far camera along ``camera_Bin``) through the bin's front opening.

    Returns:
        ``(origins (R, 3), direction (3,), t_hit (R,), hit_item (R,))``: each ray's entry point
        on the bin's front plane, the rays' direction, the distance to the first surface and
        the index of the item it is on (-1 for the bin's own walls, floor or back).
    """
    half = BIN_SIZE_M / 2
    direction = -camera_Bin / np.linalg.norm(camera_Bin)
    # Entry points: a fine lattice on the front plane x = +half_x.
    ys = np.arange(-half[1], half[1], spacing_m) + spacing_m / 2
    zs = np.arange(-half[2], half[2], spacing_m) + spacing_m / 2
    yy, zz = (g.reshape(-1) for g in np.meshgrid(ys, zs, indexing="ij"))
    origins = np.column_stack([np.full(yy.size, half[0]), yy, zz])
    # Where each ray leaves the bin's inner box (the slab method from inside).
    with np.errstate(divide="ignore"):
        exits = np.where(direction > 0, (half - origins) / direction,
                         np.where(direction < 0, (-half - origins) / direction, np.inf))
    t_exit = exits.min(axis=1)
    t = np.zeros(origins.shape[0])
    hit_item = np.full(origins.shape[0], -1)
    marching = np.ones(origins.shape[0], dtype=bool)
    for _ in range(300):
        points = origins[marching] + t[marching, None] * direction
        distances = np.stack([
            primitive.signed_distance_M((points - X[:3, 3]) @ X[:3, :3]) for primitive, X in items
        ])
        nearest = distances.min(axis=0)
        index = np.flatnonzero(marching)
        # Within an eighth of a voxel is a hit: grazing rays then end in a few steps.
        hit = nearest < VOXEL_M / 8
        hit_item[index[hit]] = distances.argmin(axis=0)[hit]
        t[index[~hit]] += nearest[~hit]
        marching[index[hit]] = False
        marching[index[~hit]] = t[index[~hit]] < t_exit[index[~hit]]
        if not marching.any():
            break
    return origins, direction, np.minimum(t, t_exit), hit_item


def synthesize_codes(items, camera_Bin=FRONT_CAMERA_Bin, bleed_voxels: int = 0):
    """Evidence of ``items[0]`` (the target) among the others, seen from ``camera_Bin``.

    Args:
        items: ``(primitive, X_BinItem)`` pairs, the target first.
        camera_Bin: Unit direction from the scene toward the camera (with a +x part: the
            camera looks in through the bin's front opening).
        bleed_voxels: Neighbour voxels within this many voxels of the target's seen voxels are
            labelled as the target (a segmenter's bleed across a touching edge).

    Returns:
        ``(target, free, other)`` flat voxel indices of the bin's grid.
    """
    origins, direction, t_hit, hit_item = ray_hits_Bin(items, camera_Bin, VOXEL_M / 2)
    hits = origins + t_hit[:, None] * direction
    target = voxel_codes(hits[hit_item == 0])
    other = voxel_codes(hits[hit_item > 0])
    target = np.setdiff1d(target, other)
    if bleed_voxels and other.size and target.size:
        ijk_target = np.stack(np.unravel_index(target, GRID_SHAPE), axis=1)
        ijk_other = np.stack(np.unravel_index(other, GRID_SHAPE), axis=1)
        gap = np.abs(ijk_other[:, None, :] - ijk_target[None]).max(axis=2).min(axis=1)
        bleed = other[gap <= bleed_voxels]
        target, other = np.union1d(target, bleed), np.setdiff1d(other, bleed)
    # Carved: along each ray up to the carve margin (1.5 voxels) before its hit, walls included.
    # (Every other ray each way: one ray per voxel column is enough to carve it.)
    step = VOXEL_M / 2
    carving = np.flatnonzero(np.all(np.round(origins[:, 1:] / (VOXEL_M / 2)) % 2 == 0, axis=1))
    counts = np.zeros(origins.shape[0], dtype=int)
    counts[carving] = np.maximum(np.floor((t_hit[carving] - 1.5 * VOXEL_M) / step) + 1, 0)
    ray_index = np.repeat(np.arange(origins.shape[0]), counts)
    ts = (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)) * step
    carved = origins[ray_index] + ts[:, None] * direction
    free = np.setdiff1d(voxel_codes(carved), np.union1d(target, other))
    return target, free, other


def synthesize(items, camera_Bin=FRONT_CAMERA_Bin, bleed_voxels: int = 0):
    """:func:`synthesize_codes` as world voxel centers ``(target_W, free_W, other_W)``."""
    return tuple(code_centers_W(c) for c in synthesize_codes(items, camera_Bin, bleed_voxels))


# ------------------------------------------------------------------------------------------------
# Scenes.

# Item positions off the voxel lattice, so that faces cut voxels anywhere (the floor is on it).
OFF_LATTICE_M = np.array([0.0033, -0.0017])


def item(shape, dims_m, p_xy, yaw_deg=0.0, roll_deg=0.0, pitch_deg=0.0):
    """``(primitive, X_BinItem)`` of an item resting on the bin floor."""
    primitive = model_primitive(shape, dims_m)
    p_xy = np.asarray(p_xy) + OFF_LATTICE_M
    X_BinItem = pose_Bin([p_xy[0], p_xy[1], 0.0], yaw_deg, roll_deg, pitch_deg)
    X_BinItem[2, 3] = resting_z(primitive, X_BinItem)
    return primitive, X_BinItem


def fit_scene(items, camera_Bin=FRONT_CAMERA_Bin, bleed_voxels=0, config=None):
    """Synthesizes the evidence of ``items[0]`` and fits its model.

    Returns:
        ``(fit, errors, evidence)``: the fit, ``pose_error``'s (m, deg) and the evidence arrays.
    """
    primitive, X_BinItem = items[0]
    evidence = synthesize(items, camera_Bin, bleed_voxels)
    fit = fit_model(primitive.source_shape, dims_of(primitive), *evidence, VOXEL_M, BIN_BOX,
                    config)
    X_WItem = X_WBIN.GetAsMatrix4() @ X_BinItem
    return fit, pose_error(fit, X_WItem, primitive.source_shape, dims_of(primitive)), evidence


def dims_of(primitive) -> tuple[float, float, float]:
    """Catalog dims (longest first) that make ``primitive`` again."""
    return tuple(sorted(primitive.size_m, reverse=True))


def assert_accurate(fit: ModelFit, errors, evidence):
    """Within the issue's tolerances, inside the bin, and clear of carved and other voxels."""
    position_error_m, angle_error_deg = errors
    assert fit.ok, fit.reason
    assert position_error_m <= MAX_CENTER_ERROR_M, f"center off by {1000 * position_error_m} mm"
    assert angle_error_deg <= MAX_ANGLE_ERROR_DEG, f"orientation off by {angle_error_deg} deg"
    _, free_W, other_W = evidence
    # No carved or other voxel center lies a voxel deep inside the model.
    assert not fit.contains_W(free_W, margin_m=-VOXEL_M).any()
    assert not fit.contains_W(other_W, margin_m=-VOXEL_M).any()
    corners_Bin = X_WBIN.inverse().multiply(fit.corners_W().T).T
    if fit.shape == "box":
        assert np.all(np.abs(corners_Bin) <= BIN_SIZE_M / 2 + VOXEL_M)


BARKELY = ("box", (0.19, 0.12, 0.04))
COFFEE = ("cylinder", (0.14, 0.104, 0.104))
TOWELS = ("cylinder", (0.285, 0.12, 0.12))
HOOKS = ("box", (0.165, 0.105, 0.05))


# ------------------------------------------------------------------------------------------------
# Fits.


def test_box_lying_rotated_by_30_degrees():
    fit, errors, evidence = fit_scene([item(*BARKELY, (0.0, 0.0), yaw_deg=30.0)])
    assert_accurate(fit, errors, evidence)
    assert fit.up_axis == 2  # lying on its largest face


def test_box_standing_on_its_end():
    fit, errors, evidence = fit_scene(
        [item(*BARKELY, (0.0, 0.03), yaw_deg=20.0, pitch_deg=90.0)], ELEVATED_CAMERA_Bin
    )
    assert_accurate(fit, errors, evidence)
    assert fit.up_axis == 0  # the longest axis is vertical


def test_cylinder_standing():
    fit, errors, evidence = fit_scene([item(*COFFEE, (0.02, -0.03), pitch_deg=90.0)])
    assert_accurate(fit, errors, evidence)
    assert fit.up_axis == 0 and fit.yaw_std_deg < 0.01  # its yaw is a symmetry


def test_cylinder_lying():
    towels = item(*TOWELS, (0.0, 0.0), yaw_deg=60.0)
    fit, errors, evidence = fit_scene([towels], ELEVATED_CAMERA_Bin)
    assert_accurate(fit, errors, evidence)
    assert fit.up_axis != 0


def test_front_only_view_is_completed_by_the_known_dims():
    # Only the 0.12 x 0.04 end face is seen (the camera looks along the box's length): the
    # shell's centroid sits at the front, half the box's length from its center. The face is at
    # the bin's middle, so the bin would hold the box in front of it as well as behind it: only
    # the carved space in front of the face says which.
    target = item(*BARKELY, (-0.095, 0.0))
    fit, errors, evidence = fit_scene([target])
    assert_accurate(fit, errors, evidence)
    seen_Bin = X_WBIN.inverse().multiply(evidence[0].T).T
    assert np.ptp(seen_Bin[:, 0]) <= 2 * VOXEL_M  # one face
    center_Bin = target[1][:3, 3]
    assert np.linalg.norm(seen_Bin.mean(axis=0) - center_Bin) > 0.08
    # The model reaches back its whole length from the face, into unobserved space.
    corners_Bin = X_WBIN.inverse().multiply(fit.corners_W().T).T
    assert corners_Bin[:, 0].max() == pytest.approx(seen_Bin[:, 0].max(), abs=VOXEL_M)
    assert np.ptp(corners_Bin[:, 0]) == pytest.approx(0.19, abs=0.01)


def test_touching_neighbour_neither_pulls_nor_is_entered():
    # A taller box touches the target's side. Then the segmenter bleeds: it labels the band of
    # the neighbour's seen surface within 8 voxels of the target's voxels as the target.
    target = item(*BARKELY, (0.0, 0.0))
    neighbour = item("box", (0.16, 0.105, 0.08), (0.0, 0.06 + 0.0525))
    fit, errors, evidence = fit_scene([target, neighbour], ELEVATED_CAMERA_Bin)
    assert_accurate(fit, errors, evidence)
    assert evidence[2].shape[0] > 200
    bled_fit, bled_errors, bled_evidence = fit_scene(
        [target, neighbour], ELEVATED_CAMERA_Bin, bleed_voxels=8
    )
    assert_accurate(bled_fit, bled_errors, bled_evidence)
    # The bleed drags the shell's centroid toward the neighbour (+y); not the fit.
    to_Bin = X_WBIN.inverse()
    centroid_shift_m = to_Bin.multiply(bled_evidence[0].mean(axis=0))[1] - to_Bin.multiply(
        evidence[0].mean(axis=0))[1]
    fit_shift_m = to_Bin.multiply(bled_fit.center_W)[1] - to_Bin.multiply(fit.center_W)[1]
    assert centroid_shift_m > 0.01
    assert abs(fit_shift_m) < 0.2 * centroid_shift_m


def test_neighbours_voxels_rule_out_the_hidden_part_going_into_it():
    # The box lies across the bin; a tall box in front hides its -y half, a box touching its +y
    # end has its front flush with the target's. The seen half could be either end of the box:
    # the neighbour's voxels say it is not the -y end (the rest would lie inside the neighbour).
    target = item(*BARKELY, (0.0, 0.0), yaw_deg=90.0)
    occluder = item("box", (0.10, 0.08, 0.12), (0.102, -0.06))
    neighbour = item("box", (0.16, 0.105, 0.08), (0.0, 0.095 + 0.0525), yaw_deg=90.0)
    fit, errors, evidence = fit_scene([target, occluder, neighbour], ELEVATED_CAMERA_Bin)
    assert_accurate(fit, errors, evidence)
    assert fit.position_std_m.max() < VOXEL_M
    target_W, free_W, other_W = evidence
    # The same evidence without the other items' voxels leaves both ends possible.
    blind = fit_model(*BARKELY, target_W, free_W, np.zeros((0, 3)), VOXEL_M, BIN_BOX)
    assert blind.position_std_m.max() > 0.01


def test_occluded_cylinder_without_its_top_has_an_unsure_height():
    # A box in front hides the coffee can's lower half, and the bin's ceiling hides its top.
    target = item(*COFFEE, (-0.08, 0.0), pitch_deg=90.0)
    occluder = item(*HOOKS, (-0.08 + 0.052 + 0.06, 0.0), yaw_deg=90.0)
    fit, errors, evidence = fit_scene([target, occluder], ELEVATED_CAMERA_Bin)
    assert_accurate(fit, errors, evidence)
    std_x, _, std_z = fit.position_std_m
    assert std_z > 3 * std_x


def test_near_square_box_has_an_unsure_yaw():
    tissue, _, _ = fit_scene([item("box", (0.12, 0.115, 0.11), (0.0, 0.0), yaw_deg=25.0)])
    oblong, _, _ = fit_scene([item(*BARKELY, (0.0, 0.0), yaw_deg=25.0)])
    assert tissue.yaw_std_deg > 5 * oblong.yaw_std_deg
    assert oblong.position_std_m.min() >= VOXEL_M / math.sqrt(12.0) - 1e-9


def test_leaning_box_needs_the_tilt_refinement():
    book = item("box", (0.205, 0.17, 0.006), (0.0, 0.0), roll_deg=15.0)
    fit, errors, evidence = fit_scene([book], ELEVATED_CAMERA_Bin)
    assert_accurate(fit, errors, evidence)
    assert errors[1] <= 4.0
    flat_fit, flat_errors, _ = fit_scene(
        [book], ELEVATED_CAMERA_Bin, config=ModelFitConfig(refine_tilt=False)
    )
    assert flat_errors[1] > 10.0


def test_sphere():
    fit, errors, evidence = fit_scene([item("sphere", (0.073,) * 3, (0.05, 0.05))],
                                      ELEVATED_CAMERA_Bin)
    assert_accurate(fit, errors, evidence)
    assert fit.shape == "sphere"


def test_fit_from_a_label_map():
    target = item(*COFFEE, (0.0, 0.04), yaw_deg=35.0)
    neighbour = item(*HOOKS, (0.0, 0.04 - 0.052 - 0.0525))
    target_codes, free_codes, other_codes = synthesize_codes([target, neighbour],
                                                             ELEVATED_CAMERA_Bin)
    # A stray target voxel far from the can (a speck) must not reach the fit.
    speck = np.ravel_multi_index((80, 55, 40), GRID_SHAPE)
    label_map = LabelOccupancyMap(X_WBIN, BIN_SIZE_M, LabelMapConfig(VOXEL_M, num_labels=4))
    TARGET, OTHER = 2, 3
    for codes, label in ((np.append(target_codes, speck), TARGET), (other_codes, OTHER)):
        delta = np.full((codes.size, label_map.num_channels), -2.0, np.float32)
        delta[:, label] = 2.0
        label_map.add_hit_log_odds(codes, delta)
    label_map.add_miss(free_codes)
    label_map.miss_count[free_codes] = 1

    evidence = map_evidence(label_map, TARGET)
    for points_W, codes in (
        (evidence.target_points_W, target_codes),
        (evidence.free_points_W, np.setdiff1d(free_codes, speck)),
        (evidence.other_points_W, other_codes),
    ):
        found, inside = label_map.grid.points_to_voxels(points_W)
        assert inside.all() and np.array_equal(np.sort(found), codes)
    catalog_item = dataclasses.replace(item_by_name("folgers_classic_roast_coffee"), label=TARGET)
    fit = fit_model_to_map(label_map, catalog_item, BIN_BOX)
    X_WItem = X_WBIN.GetAsMatrix4() @ target[1]
    errors = pose_error(fit, X_WItem, catalog_item.shape, catalog_item.dims_m)
    assert_accurate(fit, errors, synthesize([target, neighbour], ELEVATED_CAMERA_Bin))
    # Without a bin box the map's clip box (here the same bin) bounds the model.
    fit_clip = fit_model_to_map(label_map, catalog_item)
    assert np.allclose(fit_clip.center_W, fit.center_W, atol=1e-3)


def bin_walls_W(thickness_m=0.02) -> list[SceneBox]:
    """The bin's floor, ceiling, back and side walls as background boxes (its front is open)."""
    walls = []
    for axis, sign in ((2, -1), (2, 1), (0, -1), (1, -1), (1, 1)):
        size = BIN_SIZE_M + 2 * thickness_m
        size[axis] = thickness_m
        center_Bin = np.zeros(3)
        center_Bin[axis] = sign * (BIN_SIZE_M[axis] + thickness_m) / 2
        walls.append(SceneBox(X_WBIN.GetAsMatrix4() @ pose_Bin(center_Bin), tuple(size), 0))
    return walls


def test_fit_from_views_fused_by_the_integrator():
    # The real pipeline's map: three exact views through the bin's opening, fused with carving.
    X_WBin = X_WBIN.GetAsMatrix4()
    X_BinTarget = pose_Bin([-0.03, 0.02, -BIN_SIZE_M[2] / 2 + 0.02], 25.0)
    X_BinNeighbour = pose_Bin([0.02, -0.11, -BIN_SIZE_M[2] / 2 + 0.04])  # 6 mm beside it
    boxes = bin_walls_W() + [
        SceneBox(X_WBin @ X_BinTarget, BARKELY[1], 1),
        SceneBox(X_WBin @ X_BinNeighbour, (0.12, 0.06, 0.08), 2),
    ]
    intrinsics = CameraIntrinsics.from_fov_y(320, 240, math.radians(45.0))
    label_map = LabelOccupancyMap(X_WBIN, BIN_SIZE_M, LabelMapConfig(VOXEL_M, num_labels=3))
    for p_BinCamera in ([0.7, 0.0, 0.25], [0.7, 0.05, 0.15], [0.7, -0.05, 0.3]):
        X_WC = look_at(X_WBin[:3, :3] @ p_BinCamera + X_WBin[:3, 3], X_WBin[:3, 3])
        frame = render_boxes(boxes, intrinsics, X_WC, num_labels=3, true_label_probability=0.9)
        integrate_frame(label_map, frame.depth, frame.probabilities, intrinsics, X_WC)
    barkely = dataclasses.replace(item_by_name("barkely_hide_bones"), label=1)
    fit = fit_model_to_map(label_map, barkely, BIN_BOX)
    errors = pose_error(fit, X_WBin @ X_BinTarget, barkely.shape, barkely.dims_m)
    evidence = map_evidence(label_map, 1)
    assert_accurate(fit, errors, (evidence.target_points_W, evidence.free_points_W,
                                  evidence.other_points_W))
    # The map-only centroid is far off: the views see the box's top and front only.
    centroid_error_m = np.linalg.norm(evidence.target_points_W.mean(axis=0) - fit.center_W)
    assert centroid_error_m > 3 * errors[0]


# ------------------------------------------------------------------------------------------------
# Shapes, inputs, refusals.


def test_every_catalog_shape_kind_has_a_primitive():
    kinds = {catalog_item.shape for catalog_item in load_catalog()}
    assert kinds <= set(PRIMITIVE_OF_SHAPE)
    for catalog_item in load_catalog():
        primitive = model_primitive(catalog_item.shape, catalog_item.dims_m)
        # The primitive's bounding box is the item's (the cylinders' round cross-section is the
        # mean of its two dims, as models/items.py builds it).
        assert sorted(primitive.size_m, reverse=True) == pytest.approx(
            sorted(catalog_item.dims_m, reverse=True), abs=0.006
        )
    assert model_primitive("cup", (0.14, 0.11, 0.11)).axis == 0
    assert model_primitive("ring", (0.098, 0.094, 0.053)).axis == 2
    assert model_primitive("dumbbell", (0.155, 0.075, 0.065)).kind == "composite"
    assert model_primitive("sphere", (0.073,) * 3).kind == "sphere"


def evidence_of_a_box():
    return synthesize([item(*BARKELY, (0.0, 0.0), yaw_deg=30.0)])


def test_bad_inputs_raise_naming_the_bad_value():
    target_W, free_W, other_W = evidence_of_a_box()
    with pytest.raises(ValueError, match="'blob'"):
        fit_model("blob", BARKELY[1], target_W, free_W, other_W, VOXEL_M, BIN_BOX)
    with pytest.raises(ValueError, match="dims_m"):
        fit_model("box", (0.19, -0.12, 0.04), target_W, free_W, other_W, VOXEL_M, BIN_BOX)
    bad = target_W.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="target_points_W is not finite at row 3"):
        fit_model("box", BARKELY[1], bad, free_W, other_W, VOXEL_M, BIN_BOX)
    with pytest.raises(ValueError, match="free_points_W must be an \\(N, 3\\)"):
        fit_model("box", BARKELY[1], target_W, free_W[:, :2], other_W, VOXEL_M, BIN_BOX)
    for voxel_size_m in (0.0, -0.005, math.nan):
        with pytest.raises(ValueError, match=f"voxel_size_m must be finite and > 0, got "
                                             f"{voxel_size_m}"):
            fit_model("box", BARKELY[1], target_W, free_W, other_W, voxel_size_m, BIN_BOX)
    shelf_frame_box = BinBox("bin_E", X_WBIN, BIN_SIZE_M)
    with pytest.raises(ValueError, match="expressed_in='shelf'"):
        fit_model("box", BARKELY[1], target_W, free_W, other_W, VOXEL_M, shelf_frame_box)
    with pytest.raises(ValueError, match="yaw_step_deg"):
        fit_model("box", BARKELY[1], target_W, free_W, other_W, VOXEL_M, BIN_BOX,
                  ModelFitConfig(yaw_step_deg=0.0))


def test_too_few_voxels_refuse_the_fit_with_a_reason():
    target_W, free_W, other_W = evidence_of_a_box()
    fit = fit_model("box", BARKELY[1], target_W[:7], free_W, other_W, VOXEL_M, BIN_BOX)
    assert not fit.ok and fit.X_WModel is None and fit.center_W is None
    assert "too few target voxels: 7" in fit.reason
    assert fit.num_target_voxels == 7
    assert all(math.isnan(e) for e in pose_error(fit, np.eye(4), *BARKELY))


def test_a_model_that_explains_too_little_is_refused():
    # A 0.19 m box's evidence fitted as a 4 cm cube: most of the shell stays unexplained.
    target_W, free_W, other_W = evidence_of_a_box()
    fit = fit_model("box", (0.04, 0.04, 0.04), target_W, free_W, other_W, VOXEL_M, BIN_BOX)
    assert not fit.ok and "explains" in fit.reason and fit.explained_fraction < 0.5
    assert fit.X_WModel is not None  # the best effort is kept for display


def test_a_model_that_cannot_stay_inside_the_bin_is_refused():
    # 0.5 m long and 0.2 m wide: no yaw fits it in a 0.414 x 0.299 bin.
    long_box = ("box", (0.5, 0.2, 0.04))
    lenient = ModelFitConfig(min_explained_fraction=0.0)
    fit = fit_model(*long_box, *evidence_of_a_box(), VOXEL_M, BIN_BOX, lenient)
    assert not fit.ok and "leaves the bin by" in fit.reason


# ------------------------------------------------------------------------------------------------
# The symmetry-aware pose error.


def fit_at(X_WModel, shape, dims_m) -> ModelFit:
    return ModelFit(
        primitive=model_primitive(shape, dims_m),
        X_WModel=np.asarray(X_WModel, dtype=float),
        score=1.0,
        position_std_m=np.zeros(3),
        yaw_std_deg=0.0,
        num_target_voxels=100,
        explained_fraction=1.0,
    )


def rotated(X, R) -> np.ndarray:
    X = np.array(X, dtype=float)
    X[:3, :3] = X[:3, :3] @ R
    return X


def test_pose_error_counts_a_box_flip_as_no_error():
    X_true = X_WBIN.GetAsMatrix4() @ pose_Bin([0.01, 0.02, -0.05], 30.0)
    for R in (RotationMatrix.MakeZRotation(math.pi), RotationMatrix.MakeXRotation(math.pi),
              RotationMatrix.MakeYRotation(math.pi)):
        _, angle_deg = pose_error(fit_at(rotated(X_true, R.matrix()), *BARKELY), X_true, *BARKELY)
        assert angle_deg == pytest.approx(0.0, abs=1e-6)
    X_fit = rotated(X_true, RotationMatrix.MakeZRotation(math.radians(190.0)).matrix())
    X_fit[:3, 3] += [0.003, 0.0, -0.004]
    position_m, angle_deg = pose_error(fit_at(X_fit, *BARKELY), X_true, *BARKELY)
    assert position_m == pytest.approx(0.005)
    assert angle_deg == pytest.approx(10.0)
    # A quarter turn is a symmetry of a cube, not of an oblong box.
    quarter = rotated(X_true, RotationMatrix.MakeZRotation(math.pi / 2).matrix())
    assert pose_error(fit_at(quarter, *BARKELY), X_true, *BARKELY)[1] == pytest.approx(90.0)
    cube = ("box", (0.1, 0.1, 0.1))
    assert pose_error(fit_at(quarter, *cube), X_true, *cube)[1] == pytest.approx(0.0, abs=1e-6)
    # A toothbrush's near-square section: its quarter roll is a symmetry only with a tolerance.
    brush = ("box", (0.213, 0.029, 0.026))
    rolled = rotated(X_true, RotationMatrix.MakeXRotation(math.pi / 2).matrix())
    assert pose_error(fit_at(rolled, *brush), X_true, *brush)[1] == pytest.approx(90.0)
    lenient = pose_error(fit_at(rolled, *brush), X_true, *brush, equal_dims_tolerance_m=0.005)
    assert lenient[1] == pytest.approx(0.0, abs=1e-6)


def test_pose_error_of_a_cylinder_counts_only_its_axis():
    X_true = pose_Bin([0.0, 0.0, 0.0], 40.0)
    # Any spin about its axis (x for a catalog cylinder) and an end-for-end flip look the same.
    spun = rotated(X_true, RotationMatrix.MakeXRotation(math.radians(70.0)).matrix())
    flipped = rotated(X_true, RotationMatrix.MakeZRotation(math.pi).matrix())
    for X_fit in (spun, flipped):
        assert pose_error(fit_at(X_fit, *COFFEE), X_true, *COFFEE)[1] == pytest.approx(0, abs=1e-6)
    tilted = rotated(X_true, RotationMatrix.MakeYRotation(math.radians(20.0)).matrix())
    assert pose_error(fit_at(tilted, *COFFEE), X_true, *COFFEE)[1] == pytest.approx(20.0)
    # A ring's axis is its z: a spin about x is an error there.
    ring = ("ring", (0.098, 0.094, 0.053))
    assert pose_error(fit_at(spun, *ring), X_true, *ring)[1] == pytest.approx(70.0)
