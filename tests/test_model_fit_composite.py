"""Composite models (perception/model_shape.py): an item whose envelope box has gaps is fitted as
the union of its solids, so the free space the camera sees through its gaps does not push the
model off the item. The evidence is synthesized as in tests/test_model_fit.py (parallel rays
through the bin's front opening, stopping at the first solid)."""

import math

import numpy as np
import pytest
from test_model_fit import (
    BIN_BOX,
    BIN_SIZE_M,
    OFF_LATTICE_M,
    VOXEL_M,
    X_WBIN,
    ELEVATED_CAMERA_Bin,
    pose_Bin,
    synthesize,
)

from shelfpick.models.catalog import item_by_name, load_catalog
from shelfpick.models.items import shape_solids
from shelfpick.perception import model_shape
from shelfpick.perception.model_fit import fit_model, model_primitive, pose_error

DUMBBELL = item_by_name("fitness_gear_3lb_dumbbell")
SIPPY_CUP = item_by_name("easter_turtle_sippy_cup")
TISSUE_BOX = model_primitive("box", (0.12, 0.115, 0.11))


def resting(primitive, p_xy, yaw_deg=0.0, roll_deg=0.0):
    """``(primitive, X_BinItem)`` of an item whose lowest solid point rests on the bin floor."""
    X = pose_Bin([*(np.asarray(p_xy) + OFF_LATTICE_M), 0.0], yaw_deg, roll_deg)
    # The lowest point of the solid: march a vertical lattice of the envelope down to its surface.
    half = primitive.half_size_m
    axes = [np.linspace(-h, h, 41) for h in half]
    lattice = np.stack([g.reshape(-1) for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    inside = lattice[primitive.signed_distance_M(lattice) <= 1e-9]
    X[2, 3] = -BIN_SIZE_M[2] / 2 - (inside @ X[:3, :3].T)[:, 2].min()
    return primitive, X


def fit_and_error(items, item):
    evidence = synthesize(items, ELEVATED_CAMERA_Bin)
    fit = fit_model(item.shape, item.dims_m, *evidence, VOXEL_M, BIN_BOX)
    X_WItem = X_WBIN.GetAsMatrix4() @ items[0][1]
    return fit, pose_error(fit, X_WItem, item.shape, item.dims_m), evidence


def test_a_dumbbell_is_solid_in_its_heads_and_bar_and_free_in_between():
    primitive = model_primitive(DUMBBELL.shape, DUMBBELL.dims_m)
    assert primitive.kind == model_shape.COMPOSITE and len(primitive.parts) == 3
    L, M, S = DUMBBELL.dims_m
    head_middle, gap = L / 2 - 0.29 * L / 2, [0.0, 0.3 * M, 0.3 * S]
    d = primitive.signed_distance_M(np.array([[head_middle, 0, 0], [0, 0, 0], gap]))
    assert d[0] < -0.01 and d[1] < -0.005  # inside a head, inside the bar
    assert d[2] > 0.005  # in the envelope beside the bar, outside the solid
    samples, weights = model_shape.interior_samples_M(
        primitive.kind, primitive.half_size_m, None, 2000, VOXEL_M, primitive.parts)
    assert np.all(primitive.signed_distance_M(samples) < 0)
    solid_m3 = 2 * (0.29 * L) * M * S + math.pi * (0.23 * M) ** 2 * (L - 2 * 0.29 * L)
    # The sampled volume is the heads' and the bar's, not the envelope's.
    assert weights.sum() * VOXEL_M**3 == pytest.approx(solid_m3, rel=0.15)
    assert solid_m3 < 0.8 * L * M * S


def test_every_composite_shape_is_the_union_of_its_items_solids():
    for catalog_item in load_catalog():
        primitive = model_primitive(catalog_item.shape, catalog_item.dims_m)
        if primitive.kind != model_shape.COMPOSITE:
            continue
        solids = shape_solids(catalog_item.shape, catalog_item.dims_m)
        assert len(primitive.parts) == len(solids) >= 2
        # Every part's origin lies inside the envelope box, and inside the composite.
        for part in primitive.parts:
            assert np.all(np.abs(part.p_MP) <= primitive.half_size_m + 1e-9), catalog_item.name
        origins = np.array([part.p_MP for part in primitive.parts])
        assert np.all(primitive.signed_distance_M(origins) < 0), catalog_item.name


@pytest.mark.parametrize("yaw_deg", [0.0, 35.0])
def test_a_dumbbell_seen_through_its_gap_is_fitted_on_it(yaw_deg):
    items = [resting(model_primitive(DUMBBELL.shape, DUMBBELL.dims_m), (-0.02, 0.03), yaw_deg),
             resting(TISSUE_BOX, (0.0, -0.11))]
    fit, (position_error_m, angle_deg), (target_W, free_W, _) = fit_and_error(items, DUMBBELL)
    assert fit.ok, fit.reason
    assert position_error_m < 0.008 and angle_deg < 10.0
    # The camera did see free space inside the envelope, between the heads.
    X_WModel_true = X_WBIN.GetAsMatrix4() @ items[0][1]
    free_M = (free_W - X_WModel_true[:3, 3]) @ X_WModel_true[:3, :3]
    in_envelope = np.all(np.abs(free_M) < items[0][0].half_size_m - VOXEL_M, axis=1)
    assert np.count_nonzero(in_envelope) >= 10


def test_the_dumbbells_envelope_box_is_pushed_off_it_by_that_free_space():
    # The same evidence fitted with the envelope as a solid box: the reason composites exist.
    items = [resting(model_primitive(DUMBBELL.shape, DUMBBELL.dims_m), (-0.02, 0.03), 35.0),
             resting(TISSUE_BOX, (0.0, -0.11))]
    evidence = synthesize(items, ELEVATED_CAMERA_Bin)
    composite = fit_model(DUMBBELL.shape, DUMBBELL.dims_m, *evidence, VOXEL_M, BIN_BOX)
    envelope = fit_model("box", DUMBBELL.dims_m, *evidence, VOXEL_M, BIN_BOX)
    assert composite.score > envelope.score + 0.05


def test_a_lying_sippy_cup_is_fitted_end_for_end():
    # Its lid and straw at one end: the composite's full turn of yaws finds which end is which.
    primitive = model_primitive(SIPPY_CUP.shape, SIPPY_CUP.dims_m)
    items = [resting(primitive, (0.0, 0.0), 200.0)]
    fit, (position_error_m, _), _ = fit_and_error(items, SIPPY_CUP)
    assert fit.ok, fit.reason
    assert position_error_m < 0.008
    X_BinModel = np.linalg.inv(X_WBIN.GetAsMatrix4()) @ fit.X_WModel
    # The model's +x (toward the lid) points the way the cup's does, not back.
    assert X_BinModel[:3, 0] @ items[0][1][:3, 0] > math.cos(math.radians(20.0))


def test_bad_parts_are_named():
    with pytest.raises(ValueError, match="capsule"):
        model_shape.part_from_solid("capsule", (0.01, 0.02), np.eye(4))
    with pytest.raises(ValueError, match="finite positive"):
        model_shape.part_from_solid("box", (0.01, -0.02, 0.03), np.eye(4))
    with pytest.raises(ValueError, match="at least one part"):
        model_shape.signed_distance_M(model_shape.COMPOSITE, np.ones(3), None, np.zeros((1, 3)))
    with pytest.raises(ValueError, match="no builder for shape 'blob'"):
        shape_solids("blob", (0.1, 0.1, 0.1))
    with pytest.raises(ValueError, match="dims_m must be 3 finite positive"):
        shape_solids("dumbbell", (0.1, 0.1))
