"""The label map's log-odds arithmetic against OctoMap's, voxel by voxel.

The same scripted sequences of hits and misses go to a target-only
:class:`~shelfpick.perception.label_map.LabelOccupancyMap` (hits as registered points through
``integrate_points``, misses as the carving pass applies them, after the frame's hits) and to an
``octomap.OcTree`` of the same resolution with the same hit and miss probabilities and clamping
thresholds. Every voxel must agree: the same log-odds, and OctoMap holds a node exactly where the
map says the voxel was observed.

Equal to float32 rounding, not to the bit: the map sums a voxel's misses before adding them to its
log-odds (``base + (m + m)``: one float per voxel instead of one per label) where OctoMap adds each
in turn (``(base + m) + m``), and it computes ``logit(p)`` in float32 where OctoMap rounds
``logodds(prob_hit)`` from double. :data:`TOLERANCE` allows a few float32 steps (the step is
2.4e-7 at the clamp 3.48); a parameter changed by 0.01 moves the values by 1e-2 or more, which
:func:`test_a_changed_parameter_is_caught` checks.
"""

import dataclasses

import numpy as np
import pytest

from shelfpick.perception.label_map import LabelMapConfig, LabelOccupancyMap, logit
from shelfpick.perception.map_integrator import integrate_points

octomap = pytest.importorskip("octomap")

VOXEL_SIZE_M = 0.01
TARGET_LABEL = 1
TOLERANCE = 2e-6
# The map's clamps and miss probability (the authors'), and OctoMap's own defaults.
SETTINGS = {
    "map_defaults": {},
    "octomap_defaults": {"p_min": 0.1192, "p_max": 0.971, "p_miss": 0.4},
}


def new_pair(prob_hit, config_fields, tree_fields=None):
    """A 6 x 5 x 4 map of 1 cm voxels (box corner at the world origin, so that each voxel center
    lies inside one OctoMap voxel) and an OcTree set up alike, or with ``tree_fields`` instead."""
    config = LabelMapConfig(
        voxel_size_m=VOXEL_SIZE_M, num_labels=2, target_only=True, **config_fields
    )
    X_WBox = np.eye(4)
    X_WBox[:3, 3] = [0.03, 0.025, 0.02]
    label_map = LabelOccupancyMap(X_WBox, [0.06, 0.05, 0.04], config, TARGET_LABEL)
    tree_config = dataclasses.replace(config, **(tree_fields or {}))
    tree = octomap.OcTree(VOXEL_SIZE_M)
    tree.setProbHit(prob_hit)
    tree.setProbMiss(tree_config.p_miss)
    tree.setClampingThresMin(tree_config.p_min)
    tree.setClampingThresMax(tree_config.p_max)
    return label_map, tree


def run_sequence(label_map, tree, prob_hit, variable=False, steps=80, seed=0):
    """Per step: each voxel hit, or else missed, at its own rates (0 to 0.6 and 0 to 0.8).

    With ``variable``, a hit voxel gets 1 to 4 points of random target probability, leaning to
    high or low by voxel (a tenth at exactly 0.5), and OctoMap the log-odds of their mean
    (computed here in float64); otherwise one point at ``prob_hit`` and OctoMap's binary hit.
    """
    rng = np.random.default_rng(seed)
    num_voxels = label_map.grid.num_voxels
    centers_W = label_map.grid.centers_W(np.arange(num_voxels)).astype(np.float64)
    hit_rate = rng.uniform(0.0, 0.6, size=num_voxels)
    miss_rate = rng.uniform(0.0, 0.8, size=num_voxels)
    leans_high = rng.random(num_voxels) < 0.5
    for _ in range(steps):
        is_hit = rng.random(num_voxels) < hit_rate
        missed = ~is_hit & (rng.random(num_voxels) < miss_rate)
        hit = np.flatnonzero(is_hit)
        counts = rng.integers(1, 5, size=hit.size) if variable else np.ones(hit.size, int)
        voxels = np.repeat(hit, counts)
        p = np.full(voxels.size, prob_hit, dtype=np.float32)
        if variable:
            p = rng.uniform(0.05, 0.6, size=voxels.size).astype(np.float32)
            p[leans_high[voxels]] += np.float32(0.35)
            p[rng.random(voxels.size) < 0.1] = 0.5
        integrate_points(label_map, centers_W[voxels], np.stack([1.0 - p, p], axis=1))
        label_map.add_miss(missed)
        for voxel in hit:
            if variable:
                mean = np.mean(p[voxels == voxel].astype(np.float64))
                tree.updateNode(centers_W[voxel], float(logit(mean)))
            else:
                tree.updateNode(centers_W[voxel], True)
        for voxel in np.flatnonzero(missed):
            tree.updateNode(centers_W[voxel], False)


def octomap_log_odds(tree, points_W):
    """Each point's log-odds in the tree, NaN where the tree holds no node."""
    values = np.full(len(points_W), np.nan)
    for index, point in enumerate(points_W):
        try:
            values[index] = tree.search(point).getLogOdds()
        except octomap.NullPointerException:
            pass
    return values


def compare(label_map, tree):
    """(largest |log-odds difference| where both hold the voxel, voxels observed by one only)."""
    centers_W = label_map.grid.centers_W(np.arange(label_map.grid.num_voxels))
    theirs = octomap_log_odds(tree, centers_W.astype(np.float64))
    ours = label_map.log_odds[:, 0].astype(np.float64)
    held = ~np.isnan(theirs)
    return (
        float(np.max(np.abs(ours[held] - theirs[held]), initial=0.0)),
        int(np.count_nonzero(held != label_map.observed)),
    )


@pytest.mark.parametrize("settings", sorted(SETTINGS))
@pytest.mark.parametrize("variable", [False, True], ids=["binary_hits", "mean_probabilities"])
def test_every_voxel_agrees_with_octomap(settings, variable):
    prob_hit = 0.7  # OctoMap's default
    label_map, tree = new_pair(prob_hit, SETTINGS[settings])
    run_sequence(label_map, tree, prob_hit, variable)
    largest, mismatched = compare(label_map, tree)
    assert mismatched == 0
    assert largest <= TOLERANCE
    # The sequences reach both clamps, and leave voxels between them and never observed.
    log_odds = label_map.log_odds[:, 0]
    config = label_map.config
    assert np.any(log_odds == config.log_odds_min) and np.any(log_odds == config.log_odds_max)
    assert np.any((log_odds > config.log_odds_min) & (log_odds < config.log_odds_max))


def test_a_voxel_observed_at_even_odds_is_held_and_one_never_observed_is_not():
    label_map, tree = new_pair(0.7, {})
    centers_W = label_map.grid.centers_W(np.arange(3)).astype(np.float64)
    # Voxel 0: one point at p = 0.5; voxel 1: two points whose mean is 0.5; voxel 2: never.
    p = np.array([0.5, 0.25, 0.75], dtype=np.float32)
    integrate_points(label_map, centers_W[[0, 1, 1]], np.stack([1.0 - p, p], axis=1))
    for voxel in (0, 1):
        tree.updateNode(centers_W[voxel], float(logit(0.5)))
    np.testing.assert_array_equal(label_map.log_odds[:3, 0], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(label_map.observed[:3], [True, True, False])
    np.testing.assert_array_equal(octomap_log_odds(tree, centers_W), [0.0, 0.0, np.nan])
    assert compare(label_map, tree) == (0.0, 0)


@pytest.mark.parametrize(
    "tree_fields", [{"p_miss": 0.41}, {"p_min": 0.1192}, {"p_max": 0.971}], ids=str
)
def test_a_changed_parameter_is_caught(tree_fields):
    label_map, tree = new_pair(0.7, {}, tree_fields)
    run_sequence(label_map, tree, 0.7)
    largest, _ = compare(label_map, tree)
    assert largest > 1000 * TOLERANCE
