"""The place check: the tote's inner box, pixels counted in it, the verdict, the System alone."""

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.sensors import ImageDepth32F

from shelfpick.models.scene_config import OrderedPlace
from shelfpick.perception.camera_model import CameraIntrinsics, SceneBox, look_at, render_boxes
from shelfpick.perception.tote_check import ToteBox, pixels_in_tote
from shelfpick.planning.place_check import place_verdict, tote_center_W
from shelfpick.systems.tote_check import ToteCheckSystem

INTRINSICS = CameraIntrinsics(width=80, height=60, fx=70.0, fy=70.0, cx=39.5, cy=29.5)
PLACE = OrderedPlace(p_WToteBottom_m=[1.0, -0.6, 0.7], size_m=[0.3, 0.4, 0.12],
                     wall_thickness_m=0.01)
TARGET, OTHER, NUM_LABELS = 2, 3, 5
# Looking down into the tote at an angle, as the head does: the walls' inner faces are seen.
X_WC = look_at([1.5, -0.6, 1.3], [1.0, -0.6, 0.75])


def pose(p):
    X = np.eye(4)
    X[:3, 3] = p
    return X


def tote_boxes():
    """The tote's bottom and walls (background)."""
    bottom = SceneBox(pose([1.0, -0.6, 0.705]), (0.3, 0.4, 0.01), 0)
    walls = [
        SceneBox(pose([1.0 + sx * 0.145, -0.6, 0.76]), (0.01, 0.4, 0.12), 0) for sx in (-1, 1)
    ] + [
        SceneBox(pose([1.0, -0.6 + sy * 0.195, 0.76]), (0.3, 0.01, 0.12), 0) for sy in (-1, 1)
    ]
    return [bottom, *walls]


def render(*boxes):
    return render_boxes([*tote_boxes(), *boxes], INTRINSICS, X_WC, num_labels=NUM_LABELS)


def test_the_inner_box_is_the_tote_less_its_walls():
    box = ToteBox.from_tote(PLACE.p_WToteBottom_m, PLACE.size_m, PLACE.wall_thickness_m)
    np.testing.assert_allclose(box.size_m, [0.28, 0.38, 0.11])
    np.testing.assert_allclose(box.center_W, [1.0, -0.6, 0.7 + 0.01 + 0.055])
    np.testing.assert_allclose(tote_center_W(PLACE), [1.0, -0.6, 0.76])


def test_an_empty_tote_shows_only_its_floor_and_an_item_in_it_counts():
    box = ToteBox.from_tote(PLACE.p_WToteBottom_m, PLACE.size_m, PLACE.wall_thickness_m)
    empty = render()
    view = pixels_in_tote(empty.depth, empty.probabilities, INTRINSICS, X_WC, TARGET, box)
    assert view.object_pixels == 0 and view.target_pixels == 0
    item = SceneBox(pose([1.02, -0.58, 0.74]), (0.1, 0.06, 0.05), TARGET)
    frame = render(item)
    view = pixels_in_tote(frame.depth, frame.probabilities, INTRINSICS, X_WC, TARGET, box)
    item_pixels = int(np.count_nonzero(frame.label_image == TARGET))
    assert item_pixels > 50
    assert view.object_pixels == item_pixels and view.target_pixels == item_pixels
    # Another item in the tote is something there, but not the target.
    other = render(SceneBox(pose([1.02, -0.58, 0.74]), (0.1, 0.06, 0.05), OTHER))
    view = pixels_in_tote(other.depth, other.probabilities, INTRINSICS, X_WC, TARGET, box)
    assert view.object_pixels == item_pixels and view.target_pixels == 0
    assert view.other_label == OTHER and view.other_label_pixels == item_pixels


def test_an_item_beside_the_tote_does_not_count():
    box = ToteBox.from_tote(PLACE.p_WToteBottom_m, PLACE.size_m, PLACE.wall_thickness_m)
    beside = render(SceneBox(pose([1.0, -0.85, 0.74]), (0.1, 0.06, 0.05), TARGET))
    assert np.count_nonzero(beside.label_image == TARGET) > 0
    view = pixels_in_tote(beside.depth, beside.probabilities, INTRINSICS, X_WC, TARGET, box)
    assert view.object_pixels == 0 and view.target_pixels == 0


def test_bad_input_names_the_bad_value():
    box = ToteBox.from_tote(PLACE.p_WToteBottom_m, PLACE.size_m, PLACE.wall_thickness_m)
    frame = render()
    with pytest.raises(ValueError, match="target_label must be in"):
        pixels_in_tote(frame.depth, frame.probabilities, INTRINSICS, X_WC, 9, box)
    with pytest.raises(ValueError, match="probability image size"):
        pixels_in_tote(frame.depth, frame.probabilities[:10], INTRINSICS, X_WC, TARGET, box)


def test_the_verdict_needs_enough_pixels_and_says_what_it_saw():
    placed, detail, record = place_verdict([120.0, 100.0, 7.0, 15.0], 40)
    assert placed and detail == ""
    assert record == {"object_pixels": 120, "target_pixels": 100, "other_label": 7,
                      "other_label_pixels": 15, "min_pixels": 40, "grip_fit_target": False,
                      "by_grip": False, "rode_along_label": -1,
                      "rode_along": False}
    placed, detail, _ = place_verdict([700.0, 0.0, 33.0, 205.0], 40)
    assert not placed and "another item is there" in detail and "only 0 of them" in detail
    placed, detail, record = place_verdict([3.0, 0.0, -1.0, 0.0], 40)
    assert not placed
    assert "sees 3 pixels" in detail and "40 needed" in detail


def test_a_grip_that_fit_the_target_vouches_unless_another_item_is_named():
    # The extension cord in the tote (benchmark scene_020): the FCN calls most of it background
    # and 164 of its 1184 pixels the glue sticks; the grip had stopped at the fitted cord's width.
    seen = [1184.0, 0.0, 6.0, 164.0]
    placed, _, _ = place_verdict(seen, 40)
    assert not placed
    placed, detail, record = place_verdict(seen, 40, grip_fit_target=True)
    assert placed and detail == "" and record["by_grip"] and record["grip_fit_target"]
    # The outlet plugs pulled along instead of the pencils (scene_026): most pixels are theirs.
    placed, detail, record = place_verdict([1802.0, 0.0, 31.0, 1591.0], 40, grip_fit_target=True)
    assert not placed and not record["by_grip"]
    assert "the grip fit the target, but 1591 pixels are labelled item 31" in detail
    # An empty tote is empty whatever the grip felt.
    placed, _, _ = place_verdict([10.0, 0.0, -1.0, 0.0], 40, grip_fit_target=True)
    assert not placed
    assert place_verdict(seen, 40, grip_fit_target=True, max_other_fraction=0.1)[0] is False


def test_an_item_seen_lying_on_the_target_and_then_in_the_tote_rode_along():
    # The tee shirt in the tote with the baseball that lay on it (benchmark scene_008): 1703
    # pixels the target, 484 the baseball (label 29).
    seen = [2659.0, 1703.0, 29.0, 484.0]
    assert place_verdict(seen, 40)[0]
    placed, detail, record = place_verdict(seen, 40, grip_fit_target=True, rode_along_label=29)
    assert not placed and record["rode_along_label"] == 29 and record["rode_along"]
    assert "484 pixels labelled item 29" in detail and "rode along" in detail
    # Another item's label on part of the target is no such sign: only the one that lay on it.
    assert place_verdict(seen, 40, rode_along_label=15)[0]
    # Nor a few of its pixels.
    assert place_verdict([2659.0, 1703.0, 29.0, 39.0], 40, rode_along_label=29)[0]



def test_another_items_label_on_most_of_what_lies_in_the_tote_rode_along_too():
    # The glue sticks in the tote under the tissue box that came with them (benchmark scene_012
    # with the fine-tuned FCN): 116 pixels the target, 1827 of 2149 the tissue box (label 22).
    # The map had seen nothing lying on the target, so only the share tells.
    placed, detail, record = place_verdict([2149.0, 116.0, 22.0, 1827.0], 40)
    assert not placed and record["rode_along"] and record["rode_along_label"] == 22
    assert "1827 of the 2149 pixels" in detail and "another item rode along" in detail
    # The largest clean share in every committed sweep: 476 of 1185 pixels another label's
    # (benchmark scene_001): still a clean place.
    assert place_verdict([1185.0, 581.0, 5.0, 476.0], 40)[0]
    # Most of the pixels another label's, but the target seen more: not a sign either.
    assert place_verdict([2000.0, 1001.0, 5.0, 999.0], 40, max_other_fraction=0.4)[0]
    # The fraction is the config's.
    assert not place_verdict([1185.0, 581.0, 5.0, 600.0], 40, max_other_fraction=0.5)[0]

def test_the_system_counts_its_inputs_frame():
    dut = ToteCheckSystem(INTRINSICS, TARGET, PLACE)
    context = dut.CreateDefaultContext()
    item = SceneBox(pose([1.02, -0.58, 0.74]), (0.1, 0.06, 0.05), TARGET)
    frame = render(item)
    depth = ImageDepth32F(INTRINSICS.width, INTRINSICS.height)
    depth.mutable_data[:, :, 0] = frame.depth
    dut.GetInputPort("depth_image").FixValue(context, depth)
    dut.GetInputPort("probabilities").FixValue(context, frame.probabilities)
    dut.GetInputPort("X_WC").FixValue(context, RigidTransform(X_WC))
    counts = dut.GetOutputPort("pixels_in_tote").Eval(context)
    item_pixels = np.count_nonzero(frame.label_image == TARGET)
    np.testing.assert_array_equal(counts, [item_pixels, item_pixels, -1, 0])
    # Before the segmenter's first frame: nothing seen.
    dut.GetInputPort("probabilities").FixValue(context, np.zeros((0, 0, NUM_LABELS), np.float32))
    np.testing.assert_array_equal(dut.GetOutputPort("pixels_in_tote").Eval(context),
                                  [0, 0, -1, 0])
