"""Tests of the top pinch, upright and tilted about its closing axis: the tilted hand fits under a
ceiling the upright one does not, keeps its pads vertical, and leans its wrist toward the
opening or the bin's middle."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.grasp_candidates import TOP, GraspCandidatesConfig, grasp_candidates
from shelfpick.planning.grasp_layout import TargetBox
from shelfpick.planning.top_pinch import tilt_direction_Bin

BIN = "bin_H"  # a low bin: 0.227 m from floor to ceiling
X_WBase = RigidTransform(RollPitchYaw(0, 0, np.pi), [1.15, 0.0, 0.0])


def item_by_the_wall(height_m: float, gap_m: float = 0.010) -> TargetBox:
    """A 0.10 x 0.06 m box ``height_m`` tall on bin_H's floor, ``gap_m`` from its + side wall
    (too little room for a finger beside it)."""
    box = bin_inner_box_W(BIN, RigidTransform())
    half = box.half_size_m
    p_Bin = np.array([0.0, half[1] - 0.03 - gap_m, -half[2] + height_m / 2])
    return TargetBox(X_WItem=box.X_ShelfBin @ RigidTransform(p_Bin),
                     size_m=np.array([0.10, 0.06, height_m]))


def top_pinches_across_the_depth(candidates, arm="left"):
    """The top pinches across the bin's depth by their tilt in degrees (0: upright)."""
    def tilt(name: str) -> int:
        return int(name.split("tilted ")[1].split(" deg")[0]) if "tilted" in name else 0

    return {
        tilt(c.name): c for c in candidates
        if c.kind == TOP and c.arm == arm and "the bin's depth" in c.name
    }


def test_the_tilted_top_pinch_fits_where_the_upright_one_meets_the_ceiling():
    candidates = grasp_candidates(item_by_the_wall(0.06), RigidTransform(), BIN, X_WBase)
    pinches = top_pinches_across_the_depth(candidates)
    assert sorted(pinches) == [0, 30, 45]
    upright, tilted = pinches[0], pinches[45]
    # 17 mm too high upright, 4 mm too high at 30 degrees; at 45 it fits.
    assert "would reach 0.017 m past the bin's ceiling" in upright.refused
    assert "would reach 0.004 m past the bin's ceiling" in pinches[30].refused
    assert tilted.refused == ""
    assert tilted.score < upright.score  # tried after the upright one where both fit
    R = tilted.decision.X_WToolGrasp.rotation().matrix()
    # The pads stay vertical: the closing axis (tool y) is horizontal, along the bin's depth.
    assert abs(R[2, 1]) == pytest.approx(0.0, abs=1e-9)
    assert abs(R[0, 1]) == pytest.approx(1.0)
    # The fingers point down, 45 degrees off the vertical, and away from the bin's middle: the
    # wrist behind them leans toward the middle (the item is by the + wall).
    z_W = R[:, 2]
    assert z_W[2] == pytest.approx(-np.cos(np.deg2rad(45.0)))
    assert z_W[1] == pytest.approx(np.sin(np.deg2rad(45.0)))


def test_an_item_too_tall_for_both_is_refused_by_both():
    candidates = grasp_candidates(item_by_the_wall(0.08), RigidTransform(), BIN, X_WBase)
    pinches = top_pinches_across_the_depth(candidates)
    assert all("no room above the item" in c.refused for c in pinches.values())


def test_no_tilt_lays_out_only_the_upright_pinch():
    config = GraspCandidatesConfig(top_tilts_deg=[])
    candidates = grasp_candidates(item_by_the_wall(0.03), RigidTransform(), BIN, X_WBase,
                                  config=config)
    assert not any("tilted" in c.name for c in candidates)
    with pytest.raises(ValueError, match=r"top_tilts_deg must hold angles in \(0, 60\], got 75"):
        GraspCandidatesConfig(top_tilts_deg=[30.0, 75.0]).validate()


def test_the_wrist_leans_toward_the_opening_or_the_middle():
    across_the_width = np.array([0.0, 1.0, 0.0])
    np.testing.assert_allclose(
        tilt_direction_Bin(across_the_width, np.array([0.0, 0.1, 0.0])), [1.0, 0.0, 0.0]
    )
    across_the_depth = np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(
        tilt_direction_Bin(across_the_depth, np.array([0.0, 0.1, 0.0])), [0.0, -1.0, 0.0]
    )
    np.testing.assert_allclose(
        tilt_direction_Bin(across_the_depth, np.array([0.0, -0.1, 0.0])), [0.0, 1.0, 0.0]
    )
