"""Tests for the FCN-32s / FCN-8s networks."""

import pytest
import torch

from shelfpick.perception.fcn import (
    FCN8s,
    FCN32s,
    bilinear_kernel,
    count_parameters,
    create_model,
    model_names,
)


@pytest.mark.parametrize("name", ["fcn32s", "fcn8s"])
def test_odd_input_size_gives_full_resolution_scores_and_gradients(name):
    torch.manual_seed(0)
    model = create_model(name, num_classes=40, width=0.125)
    rgb = torch.rand(2, 3, 97, 131)
    logits = model(rgb)
    assert logits.shape == (2, 40, 97, 131)
    logits.mean().backward()
    first_conv = model.backbone.blocks[0][0]
    assert first_conv.weight.grad is not None
    assert first_conv.weight.grad.abs().sum() > 0


def test_vgg16_topology_counts_16_convolutions_and_5_pools():
    model = FCN32s(width=0.125)
    convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    pools = [m for m in model.modules() if isinstance(m, torch.nn.MaxPool2d)]
    deconvs = [m for m in model.modules() if isinstance(m, torch.nn.ConvTranspose2d)]
    assert len(convs) == 16  # 13 + fc6 + fc7 + score
    assert len(pools) == 5
    assert len(deconvs) == 1 and deconvs[0].stride == (32, 32)
    # FCN-8s adds the two skip score layers and two 2x upsamplings.
    model8 = FCN8s(width=0.125)
    assert len([m for m in model8.modules() if isinstance(m, torch.nn.Conv2d)]) == 18
    strides = sorted(m.stride[0] for m in model8.modules()
                     if isinstance(m, torch.nn.ConvTranspose2d))
    assert strides == [2, 2, 8]


def test_width_scales_channels():
    narrow = create_model("fcn8s", width=0.125)
    assert narrow.backbone.blocks[0][0].out_channels == 8
    assert narrow.backbone.block_channels == [8, 16, 32, 64, 64]
    assert narrow.backbone.fc_channels == 512
    wide = create_model("fcn8s", width=0.25)
    assert wide.backbone.block_channels == [16, 32, 64, 128, 128]
    assert count_parameters(wide) > 3 * count_parameters(narrow)


def test_bilinear_upsampling_is_exact_on_constant_maps_and_fixed():
    kernel = bilinear_kernel(4)
    assert torch.allclose(kernel[0], torch.tensor([0.0625, 0.1875, 0.1875, 0.0625]))
    model = FCN32s(num_classes=3, width=0.125)
    upscore = model.upscore
    assert not upscore.weight.requires_grad
    scores = torch.full((1, 3, 4, 5), 2.0)
    up = upscore(scores)
    assert up.shape == (1, 3, 128, 160)
    # Away from the zero-padded border, bilinear interpolation of a constant is the constant.
    assert torch.allclose(up[:, :, 32:96, 32:128], torch.full((1, 3, 64, 96), 2.0))


def test_predict_proba_sums_to_one_and_plain_vgg_variant_runs():
    model = create_model("fcn32s", num_classes=5, width=0.125, batch_norm=False).eval()
    probabilities = model.predict_proba(torch.rand(1, 3, 33, 40))
    assert probabilities.shape == (1, 5, 33, 40)
    assert torch.allclose(probabilities.sum(dim=1), torch.ones(1, 33, 40), atol=1e-5)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())


def test_unknown_name_and_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="fcn32s, fcn8s"):
        create_model("fcn16s")
    assert model_names() == ("fcn32s", "fcn8s")
    with pytest.raises(ValueError, match="width"):
        create_model("fcn8s", width=0)
    with pytest.raises(ValueError, match="num_classes"):
        create_model("fcn8s", num_classes=1)
    with pytest.raises(ValueError, match="fc6_kernel_size"):
        create_model("fcn8s", fc6_kernel_size=4)
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        create_model("fcn8s")(torch.rand(3, 32, 32))
