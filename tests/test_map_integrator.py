"""Hand-computed integration cases on a tiny scene.

The camera sits at the world origin looking along +x (camera z = world x, so a voxel's z-depth is
its world x). 21 x 21 pixels, f = 200 px, principal point (10, 10). The clip box spans x in
[0.50, 0.60), y and z in [-0.025, 0.025) with 1 cm voxels: a (10, 5, 5) grid whose voxel (i, j, k)
is centered at (0.505 + 0.01 i, -0.02 + 0.01 j, -0.02 + 0.01 k). A uniform depth of 0.517 puts
every return in the layer i = 1; the center voxel (1, 2, 2) is seen by the 3 x 3 center pixels.
"""

import numpy as np
import pytest

from shelfpick.perception.camera_model import (
    CameraIntrinsics,
    depth_image_to_points_W,
    look_at,
    project_points_W,
    register_frame,
)
from shelfpick.perception.label_map import NO_LABEL, LabelMapConfig, LabelOccupancyMap, logit
from shelfpick.perception.map_integrator import (
    frame_hit_log_odds,
    integrate_frame,
    integrate_points,
)

LO = float(np.float32(logit(0.12)))
HI = float(np.float32(logit(0.97)))
MISS = float(logit(0.4))
NUM_LABELS = 6
INTRINSICS = CameraIntrinsics(width=21, height=21, fx=200.0, fy=200.0, cx=10.0, cy=10.0)
X_WC = look_at([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
SHAPE = (10, 5, 5)


def voxel(i, j, k):
    return np.ravel_multi_index((i, j, k), SHAPE)


CENTER = voxel(1, 2, 2)


def make_map(target_label=None, **config):
    X_WBox = np.eye(4)
    X_WBox[:3, 3] = [0.55, 0.0, 0.0]
    return LabelOccupancyMap(
        X_WBox,
        [0.10, 0.05, 0.05],
        LabelMapConfig(voxel_size_m=0.01, num_labels=NUM_LABELS, **config),
        target_label,
    )


def probabilities_of(label, p=0.7):
    """A probability row with ``p`` on ``label`` and the rest shared by the others."""
    row = np.full(NUM_LABELS, (1.0 - p) / (NUM_LABELS - 1), dtype=np.float32)
    row[label] = p
    return row


def image_of(row):
    return np.broadcast_to(row, (21, 21, NUM_LABELS)).copy()


def depth_of(value):
    return np.full((21, 21), value, dtype=np.float32)


def test_repeated_observations_follow_the_rule_and_stop_at_the_clamps():
    label_map = make_map()
    expected_label_3 = []
    for _ in range(6):
        update = integrate_frame(
            label_map, depth_of(0.517), image_of(probabilities_of(3)), INTRINSICS, X_WC
        )
        expected_label_3.append(label_map.log_odds[CENTER, 3])
    # logit(0.7) = 0.847 per frame until logit(0.97) = 3.476.
    step = logit(0.7)
    np.testing.assert_allclose(
        expected_label_3, [step, 2 * step, 3 * step, 4 * step, HI, HI], rtol=1e-5
    )
    # The other labels had p = 0.06: logit = -2.75 clamps at logit(0.12) = -1.99 at once.
    np.testing.assert_allclose(label_map.log_odds[CENTER, [0, 1, 2, 4, 5]], LO)
    assert label_map.hit_count[CENTER] == 6
    # 19 x 19 pixels land in the box, all in the 25 voxels of layer i = 1.
    assert update.points_in_box == 361
    assert update.voxels_hit == 25
    assert label_map.frames_integrated == 6


def test_two_points_in_one_voxel_update_it_once_with_their_mean():
    label_map = make_map()
    points_W = np.array([[0.511, 0.001, 0.001], [0.518, 0.004, -0.004]], dtype=np.float32)
    rows = np.stack([probabilities_of(3, 0.6), probabilities_of(3, 0.8)])
    update = integrate_points(label_map, points_W, rows)
    assert update.voxels_hit == 1
    assert label_map.log_odds[CENTER, 3] == pytest.approx(logit(0.7), rel=1e-5)
    # Not logit(0.6) + logit(0.8) = 1.79.
    assert label_map.hit_count[CENTER] == 1


def test_a_return_behind_an_occupied_voxel_carves_it():
    label_map = make_map()
    integrate_frame(label_map, depth_of(0.517), image_of(probabilities_of(3)), INTRINSICS, X_WC)
    update = integrate_frame(
        label_map, depth_of(0.577), image_of(probabilities_of(3)), INTRINSICS, X_WC
    )
    # Every label of the center voxel takes logit(0.4), clamped below.
    assert label_map.log_odds[CENTER, 3] == pytest.approx(logit(0.7) + MISS, rel=1e-5)
    np.testing.assert_allclose(label_map.log_odds[CENTER, [0, 1, 2, 4, 5]], LO)
    assert label_map.miss_count[CENTER] == 1
    # Layers i = 0..6 are in front of 0.577 - 0.01 and carved; the layer i = 7 is hit.
    assert update.voxels_carved == 7 * 25
    assert label_map.miss_count[voxel(6, 4, 0)] == 1
    assert label_map.miss_count[voxel(7, 2, 2)] == 0
    assert label_map.hit_count[voxel(7, 2, 2)] == 1


def test_a_same_frame_return_protects_a_voxel_from_carving():
    label_map = make_map()
    integrate_frame(label_map, depth_of(0.517), image_of(probabilities_of(3)), INTRINSICS, X_WC)
    depth = depth_of(0.577)
    # Voxel (1, 3, 2) is centered at y = 0.01, which projects to pixel u = 6 (depth 0.577: free),
    # but pixel u = 7 returns at y = 0.0078, x = 0.517: inside that voxel.
    depth[10, 7] = 0.517
    integrate_frame(label_map, depth, image_of(probabilities_of(3)), INTRINSICS, X_WC)
    protected = voxel(1, 3, 2)
    assert label_map.miss_count[protected] == 0
    assert label_map.hit_count[protected] == 2
    assert label_map.log_odds[protected, 3] == pytest.approx(2 * logit(0.7), rel=1e-5)
    # Its mirror image (1, 1, 2) had no return and is carved.
    mirror = voxel(1, 1, 2)
    assert label_map.miss_count[mirror] == 1
    assert label_map.log_odds[mirror, 3] == pytest.approx(logit(0.7) + MISS, rel=1e-5)


def test_label_3_once_then_5_three_times_ends_as_5():
    label_map = make_map()
    point_W = np.array([[0.515, 0.0, 0.0]], dtype=np.float32)
    labels = []
    for label in (3, 5, 5, 5):
        integrate_points(label_map, point_W, probabilities_of(label, 0.8)[np.newaxis])
        labels.append(int(label_map.label_flat()[CENTER]))
    # logit(0.8) = 1.386, logit(0.04) = -3.18. After frame 2: l3 = 1.386 - 3.18 = -1.79 and
    # l5 = -1.99 + 1.386 = -0.61: no label above 0. Frame 3: l5 = 0.78.
    assert labels == [3, NO_LABEL, 5, 5]
    assert label_map.log_odds[CENTER, 5] == pytest.approx(LO + 3 * logit(0.8), rel=1e-5)
    assert label_map.log_odds[CENTER, 3] == pytest.approx(LO)


@pytest.mark.parametrize("value", [np.nan, np.inf, 0.0, -0.5, 0.7])
def test_no_return_changes_nothing(value):
    label_map = make_map(max_depth_m=0.65)
    update = integrate_frame(
        label_map, depth_of(value), image_of(probabilities_of(3)), INTRINSICS, X_WC
    )
    assert update.points_in_box == 0
    assert np.all(label_map.log_odds == 0.0)
    for counts in (label_map.hit_count, label_map.miss_count):
        assert not counts.any()


def test_points_outside_the_clip_box_change_no_log_odds():
    label_map = make_map()
    # Returns at 0.45 are in front of the box: its voxels are hidden behind them, not hit.
    update = integrate_frame(
        label_map, depth_of(0.45), image_of(probabilities_of(3)), INTRINSICS, X_WC
    )
    assert update.points_in_box == 0 and update.voxels_carved == 0
    assert np.all(label_map.log_odds == 0.0)
    assert not label_map.hit_count.any() and not label_map.miss_count.any()
    outside_W = np.array([[0.3, 0.0, 0.0], [0.55, 0.2, 0.0], [np.nan, 0.0, 0.0]])
    integrate_points(label_map, outside_W, np.tile(probabilities_of(3), (3, 1)))
    assert np.all(label_map.log_odds == 0.0)


def test_carving_bookkeeping():
    label_map = make_map()
    update = integrate_frame(
        label_map, depth_of(0.517), image_of(probabilities_of(3)), INTRINSICS, X_WC
    )
    column = [voxel(i, 2, 2) for i in range(10)]
    # i = 0 (0.505) is in front of 0.517 - 0.01: free. The rest is at or behind the surface.
    np.testing.assert_array_equal(label_map.miss_count[column], [1] + [0] * 9)
    assert update.voxels_carved == np.count_nonzero(label_map.miss_count)


def test_target_only_map_uses_the_target_probability():
    label_map = make_map(target_only=True, target_label=5)
    row = probabilities_of(3, 0.6)
    row[5] = 0.3
    row /= row.sum()
    integrate_frame(label_map, depth_of(0.517), image_of(row), INTRINSICS, X_WC)
    assert label_map.log_odds[CENTER, 0] == pytest.approx(logit(row[5]), rel=1e-5)
    integrate_frame(label_map, depth_of(0.577), image_of(row), INTRINSICS, X_WC)
    assert label_map.log_odds[CENTER, 0] == pytest.approx(max(logit(row[5]) + MISS, LO), rel=1e-5)


def test_hit_counting_can_be_left_out():
    label_map = make_map(count_hits=False)
    integrate_frame(label_map, depth_of(0.517), image_of(probabilities_of(3)), INTRINSICS, X_WC)
    assert not label_map.hit_count.any()
    assert label_map.log_odds[CENTER, 3] == pytest.approx(logit(0.7), rel=1e-5)


@pytest.mark.parametrize("count_hits", [True, False])
def test_observed_marks_hit_and_carved_voxels_even_at_even_odds(count_hits):
    label_map = make_map(count_hits=count_hits)
    # Every label at p = 1/6 except label 2 at exactly 0.5: its log-odds stay 0 where hit.
    row = probabilities_of(2, 0.5)
    integrate_frame(label_map, depth_of(0.517), image_of(row), INTRINSICS, X_WC)
    hit = [voxel(1, j, k) for j in range(5) for k in range(5)]
    carved = [voxel(0, j, k) for j in range(5) for k in range(5)]
    assert np.all(label_map.log_odds[hit, 2] == 0.0)
    np.testing.assert_array_equal(np.flatnonzero(label_map.observed), sorted(hit + carved))
    # Points that fall in the clip box as registered points mark their voxels too.
    integrate_points(label_map, np.array([[0.555, 0.0, 0.0]]), row[np.newaxis, :])
    assert label_map.observed[voxel(5, 2, 2)] and label_map.observed.sum() == 51


def test_frame_path_matches_registered_points_path():
    rng = np.random.default_rng(7)
    depth = rng.uniform(0.505, 0.595, size=(21, 21)).astype(np.float32)
    logits = rng.normal(size=(21, 21, NUM_LABELS))
    probabilities = (np.exp(logits) / np.exp(logits).sum(axis=2, keepdims=True)).astype(
        np.float32
    )
    by_frame = make_map(carve_free_space=False)
    integrate_frame(by_frame, depth, probabilities, INTRINSICS, X_WC)
    registered = register_frame(depth, probabilities, INTRINSICS, X_WC)
    by_points = make_map()
    integrate_points(by_points, registered.points_W, registered.probabilities)
    np.testing.assert_array_equal(by_frame.hit_count, by_points.hit_count)
    np.testing.assert_allclose(by_frame.log_odds, by_points.log_odds, rtol=1e-5, atol=1e-6)
    assert by_frame.hit_count.sum() > 100


def test_frame_hit_log_odds_are_the_hits_of_integrate_frame_unapplied():
    rng = np.random.default_rng(11)
    depth = rng.uniform(0.505, 0.595, size=(21, 21)).astype(np.float32)
    logits = rng.normal(size=(21, 21, NUM_LABELS))
    probabilities = (np.exp(logits) / np.exp(logits).sum(axis=2, keepdims=True)).astype(np.float32)
    by_frame = make_map(carve_free_space=False)
    by_frame.add_miss(np.arange(0, 250, 3))
    by_updates = by_frame.copy()
    voxels, delta = frame_hit_log_odds(by_updates, depth, probabilities, INTRINSICS, X_WC)
    # Nothing applied yet.
    np.testing.assert_array_equal(by_updates.log_odds, by_frame.log_odds)
    assert by_updates.voxel_slots(1)[1] >= 0  # stamps retired, nothing applied
    integrate_frame(by_frame, depth, probabilities, INTRINSICS, X_WC)
    by_updates.add_hit_log_odds(voxels, delta)
    np.testing.assert_array_equal(by_updates.log_odds, by_frame.log_odds)
    np.testing.assert_array_equal(np.sort(voxels), np.flatnonzero(by_frame.hit_count))
    assert delta.shape == (voxels.size, NUM_LABELS) and voxels.size > 20


def test_bad_input_is_named():
    label_map = make_map()
    depth = depth_of(0.517)
    good = image_of(probabilities_of(3))
    with pytest.raises(ValueError, match=r"\(H, W, N\)"):
        integrate_frame(label_map, depth, good[:, :, 0], INTRINSICS, X_WC)
    with pytest.raises(ValueError, match="num_labels=6"):
        integrate_frame(label_map, depth, good[:, :, :5], INTRINSICS, X_WC)
    with pytest.raises(ValueError, match="probability image size"):
        integrate_frame(label_map, depth, good[:20], INTRINSICS, X_WC)
    with pytest.raises(ValueError, match="depth image shape"):
        integrate_frame(label_map, depth[:20], good, INTRINSICS, X_WC)
    bad_pose = X_WC.copy()
    bad_pose[2, 3] = np.nan
    with pytest.raises(ValueError, match="X_WC must be finite"):
        integrate_frame(label_map, depth, good, INTRINSICS, bad_pose)
    with pytest.raises(ValueError, match="point_probabilities"):
        integrate_points(label_map, np.zeros((2, 3)), np.zeros((3, NUM_LABELS)))
    assert label_map.frames_integrated == 0


def reference_integrate(label_map, log_odds, depth, probabilities, X_WC):
    """The rule written out voxel by voxel (float64), for comparison with the vectorized one."""
    config = label_map.config
    grid = label_map.grid
    lo, hi = logit(config.p_min), logit(config.p_max)
    points_W, pixels = depth_image_to_points_W(depth, INTRINSICS, X_WC)
    voxels, inside = grid.points_to_voxels(points_W)
    rows_of_voxel = {}
    for voxel_index, pixel in zip(voxels, pixels[inside], strict=True):
        rows_of_voxel.setdefault(int(voxel_index), []).append(
            probabilities.reshape(-1, NUM_LABELS)[pixel].astype(np.float64)
        )
    for voxel_index, rows in rows_of_voxel.items():
        mean = np.clip(np.mean(rows, axis=0), 1e-6, 1 - 1e-6)
        log_odds[voxel_index] = np.clip(log_odds[voxel_index] + logit(mean), lo, hi)
    margin_m = config.carve_margin_voxels * grid.voxel_size_m
    for voxel_index in range(grid.num_voxels):
        if voxel_index in rows_of_voxel:
            continue
        pixel_uv, z = project_points_W(grid.centers_W([voxel_index]), INTRINSICS, X_WC)
        u, v = np.floor(pixel_uv[0] + 0.5).astype(int)
        if z[0] <= 0 or not (0 <= u < INTRINSICS.width and 0 <= v < INTRINSICS.height):
            continue
        measured = depth[v, u]
        if np.isfinite(measured) and measured > 0 and z[0] < measured - margin_m:
            log_odds[voxel_index] = np.maximum(log_odds[voxel_index] + logit(0.4), lo)
    return log_odds


def test_matches_the_rule_written_voxel_by_voxel():
    rng = np.random.default_rng(3)
    label_map = make_map()
    reference = np.zeros((label_map.grid.num_voxels, NUM_LABELS))
    for _ in range(3):
        X_WC = look_at(rng.uniform(-0.02, 0.02, 3), [1.0, *rng.uniform(-0.05, 0.05, 2)])
        depth = rng.uniform(0.49, 0.62, size=(21, 21)).astype(np.float32)
        depth[rng.random((21, 21)) < 0.1] = np.nan
        logits = 2.0 * rng.normal(size=(21, 21, NUM_LABELS))
        probabilities = np.exp(logits) / np.exp(logits).sum(axis=2, keepdims=True)
        probabilities = probabilities.astype(np.float32)
        integrate_frame(label_map, depth, probabilities, INTRINSICS, X_WC)
        reference_integrate(label_map, reference, depth, probabilities, X_WC)
    np.testing.assert_allclose(label_map.log_odds, reference, rtol=1e-5, atol=1e-5)
    assert label_map.miss_count.sum() > 50 and label_map.hit_count.sum() > 50
