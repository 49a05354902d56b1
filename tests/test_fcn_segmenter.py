"""FcnSegmenter alone with a Context: shapes, normalization, argmax, caching."""

import numpy as np
import pytest
import torch
from pydrake.systems.sensors import ImageRgba8U

from shelfpick.perception.fcn import create_model
from shelfpick.systems.fcn_segmenter import FcnSegmenter


class _FakePredictor:
    """Class k's score is the red channel's distance to 6 k: a known argmax per pixel."""

    def __init__(self, num_classes=40):
        self.num_classes = num_classes

    def predict(self, rgb):
        assert rgb.shape[2] == 3 and rgb.dtype == np.uint8
        red = rgb[:, :, 0].astype(np.float32)
        scores = -np.abs(red[:, :, None] - 6.0 * np.arange(self.num_classes))
        exp = np.exp(scores - scores.max(axis=2, keepdims=True))
        return (exp / exp.sum(axis=2, keepdims=True)).astype(np.float32)


def _color(width, height, red):
    image = ImageRgba8U(width, height)
    image.mutable_data[:, :, 0] = red
    image.mutable_data[:, :, 3] = 255
    return image


def test_probabilities_and_labels_from_an_injected_predictor():
    segmenter = FcnSegmenter(predictor=_FakePredictor())
    context = segmenter.CreateDefaultContext()
    red = np.zeros((3, 5), dtype=np.uint8)
    red[0, :] = 12  # class 2
    red[1, :] = 60  # class 10
    red[2, 4] = 234  # class 39
    segmenter.get_input_port().FixValue(context, _color(5, 3, red))
    probabilities = segmenter.GetOutputPort("probabilities").Eval(context)
    assert probabilities.shape == (3, 5, 40) and probabilities.dtype == np.float32
    np.testing.assert_allclose(probabilities.sum(axis=2), 1.0, atol=1e-5)
    labels = segmenter.GetOutputPort("label_image").Eval(context)
    assert (labels.width(), labels.height()) == (5, 3)
    np.testing.assert_array_equal(labels.data[0, :, 0], 2)
    np.testing.assert_array_equal(labels.data[1, :, 0], 10)
    assert labels.data[2, 4, 0] == 39 and labels.data[2, 0, 0] == 0


def test_network_runs_once_per_color_image_and_only_on_demand():
    segmenter = FcnSegmenter(predictor=_FakePredictor())
    context = segmenter.CreateDefaultContext()
    segmenter.get_input_port().FixValue(context, _color(4, 4, 30))
    assert segmenter.predictions == 0  # nobody asked yet
    segmenter.GetOutputPort("probabilities").Eval(context)
    segmenter.GetOutputPort("label_image").Eval(context)
    segmenter.GetOutputPort("probabilities").Eval(context)
    assert segmenter.predictions == 1
    segmenter.get_input_port().FixValue(context, _color(4, 4, 36))
    assert segmenter.GetOutputPort("label_image").Eval(context).data[0, 0, 0] == 6
    assert segmenter.predictions == 2


def test_the_same_frame_given_again_reuses_the_prediction():
    # A sensor holding its last frame rewrites its state each tick: the cache is recomputed but
    # the network is not run again on identical pixels.
    segmenter = FcnSegmenter(predictor=_FakePredictor())
    context = segmenter.CreateDefaultContext()
    segmenter.get_input_port().FixValue(context, _color(4, 4, 30))
    first = segmenter.GetOutputPort("probabilities").Eval(context).copy()
    segmenter.get_input_port().FixValue(context, _color(4, 4, 30))  # a new, equal image
    np.testing.assert_array_equal(segmenter.GetOutputPort("probabilities").Eval(context), first)
    assert segmenter.predictions == 1
    segmenter.get_input_port().FixValue(context, _color(4, 4, 31))
    assert not np.array_equal(segmenter.GetOutputPort("probabilities").Eval(context), first)
    assert segmenter.predictions == 2


def test_untrained_checkpoint_gives_normalized_probabilities(tmp_path):
    torch.manual_seed(0)
    network = create_model("fcn8s", num_classes=40, width=0.125)
    path = tmp_path / "tiny.pt"
    torch.save(
        {
            "model_state": network.state_dict(),
            "config": {"model": "fcn8s", "width": 0.125, "num_classes": 40,
                       "image_size": {"width": 64, "height": 48}},
        },
        path,
    )
    segmenter = FcnSegmenter(checkpoint_path=path, num_threads=1)
    context = segmenter.CreateDefaultContext()
    rng = np.random.default_rng(0)
    image = ImageRgba8U(64, 48)
    image.mutable_data[:] = rng.integers(0, 256, size=(48, 64, 4), dtype=np.uint8)
    segmenter.get_input_port().FixValue(context, image)
    probabilities = segmenter.GetOutputPort("probabilities").Eval(context)
    assert probabilities.shape == (48, 64, 40)
    assert np.all(probabilities >= 0)
    np.testing.assert_allclose(probabilities.sum(axis=2), 1.0, atol=1e-4)
    labels = segmenter.GetOutputPort("label_image").Eval(context).data[:, :, 0]
    np.testing.assert_array_equal(labels, probabilities.argmax(axis=2))


def test_bad_predictor_and_wrong_shapes_raise():
    with pytest.raises(ValueError, match="predict"):
        FcnSegmenter(predictor=object())
    segmenter = FcnSegmenter(predictor=_FakePredictor(num_classes=7))
    context = segmenter.CreateDefaultContext()
    segmenter.get_input_port().FixValue(context, _color(4, 4, 30))
    with pytest.raises(ValueError, match=r"shape \(4, 4, 7\), expected \(4, 4, 40\)"):
        segmenter.GetOutputPort("probabilities").Eval(context)
    empty = FcnSegmenter(predictor=_FakePredictor())
    empty_context = empty.CreateDefaultContext()
    empty.get_input_port().FixValue(empty_context, ImageRgba8U())
    with pytest.raises(ValueError, match="empty color_image"):
        empty.GetOutputPort("label_image").Eval(empty_context)


def test_allowed_labels_restrict_both_outputs():
    # Red 60 is class 10's; with only class 2 (and the background) allowed, the mass the network
    # put on 10 and its neighbours is gone and the best allowed label wins.
    dut = FcnSegmenter(predictor=_FakePredictor(), allowed_labels=[2])
    context = dut.CreateDefaultContext()
    red = np.full((2, 3), 60, dtype=np.uint8)
    red[1, :] = 18  # class 3's; of the allowed, class 2 (12) is nearer than the background (0)
    dut.get_input_port().FixValue(context, _color(3, 2, red))
    probabilities = dut.GetOutputPort("probabilities").Eval(context)
    np.testing.assert_allclose(probabilities.sum(axis=2), 1.0, atol=1e-5)
    outside = np.ones(40, dtype=bool)
    outside[[0, 2]] = False
    assert np.all(probabilities[:, :, outside] == 0)
    labels = dut.GetOutputPort("label_image").Eval(context).data[:, :, 0]
    np.testing.assert_array_equal(labels[1], 2)
    unrestricted = FcnSegmenter(predictor=_FakePredictor())
    plain_context = unrestricted.CreateDefaultContext()
    unrestricted.get_input_port().FixValue(plain_context, _color(3, 2, red))
    plain = unrestricted.GetOutputPort("label_image").Eval(plain_context).data[:, :, 0]
    np.testing.assert_array_equal(plain[0], 10)
    np.testing.assert_array_equal(plain[1], 3)
    np.testing.assert_array_equal(labels[0], 2)  # 60 is nearer 12 than 0


def test_an_allowed_label_out_of_range_is_named():
    with pytest.raises(ValueError, match="got 40"):
        FcnSegmenter(predictor=_FakePredictor(), allowed_labels=[3, 40])
