"""Fully convolutional networks FCN-32s and FCN-8s on a VGG16 topology (Long et al., CVPR 2015).

This is the paper's ``I_proba = f(I)``: one RGB frame in, per-pixel class scores out. The topology
follows VGG16 as FCN uses it:

* 13 3x3 convolutions in 5 blocks of (2, 2, 3, 3, 3), each block ending in a 2x2 max pool (5 pools,
  total stride 32);
* ``fc6`` and ``fc7`` as convolutions, then a 1x1 ``score`` convolution: 16 convolution layers;
* FCN-32s: one stride-32 transposed convolution (``upscore``, bilinear, fixed as in FCN's nets)
  back to the input size;
* FCN-8s: ``score_pool4`` / ``score_pool3`` 1x1 skips, upsampled 2x, 2x then 8x (bilinear, fixed).

Departures from the ImageNet VGG16, all forced by training from scratch on two CPU cores:

* ``width`` scales every channel count: 1.0 is VGG16's 64..512 and 4096 for fc6/fc7; 0.125 gives
  8..64 and 512.
* ``fc6_kernel_size`` defaults to 3 instead of VGG's 7: at 320x240 the pool5 map is only 10x8 cells,
  so a 7x7 kernel would mostly see padding and would hold most of the parameters.
* ``batch_norm`` (default True) puts a BatchNorm after every convolution before the ReLU: VGG
  without normalization does not train from scratch in the iterations we can afford (the paper
  fine-tuned ImageNet weights and has no BatchNorm; pass ``batch_norm=False`` for the plain
  topology).
* Instead of FCN's "pad 100" trick, the input is zero-padded at the bottom/right to a multiple of 32
  and the scores are cropped back to exactly H x W, so any input size works and every upsampling
  lines up without offset crops.

Inputs are float RGB in [0, 1], shape (B, 3, H, W); the network normalizes them itself (so that the
segmenter and the trainer cannot disagree). ``forward`` returns logits (B, num_classes, H, W);
``predict_proba`` applies the softmax used at inference.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from shelfpick.models.catalog import NUM_CLASSES

# The VGG16 block layout: (number of 3x3 convolutions, channels at width 1.0).
VGG16_BLOCKS: tuple[tuple[int, int], ...] = ((2, 64), (2, 128), (3, 256), (3, 512), (3, 512))
VGG16_FC_CHANNELS = 4096
STRIDE = 32
DEFAULT_WIDTH = 0.125

# ImageNet statistics; any fixed normalization works from scratch, these keep inputs ~zero-mean.
_RGB_MEAN = (0.485, 0.456, 0.406)
_RGB_STD = (0.229, 0.224, 0.225)


def scaled_channels(channels_at_width_1: int, width: float) -> int:
    """Returns ``round(channels * width)``, at least 4 channels."""
    return max(4, int(round(channels_at_width_1 * width)))


def bilinear_kernel(kernel_size: int) -> torch.Tensor:
    """Returns the (k, k) bilinear interpolation filter of FCN's ``upsample_filt``."""
    factor = (kernel_size + 1) // 2
    center = factor - 1 if kernel_size % 2 == 1 else factor - 0.5
    taps = torch.arange(kernel_size, dtype=torch.float32)
    filt_1d = 1.0 - torch.abs(taps - center) / factor
    return filt_1d[:, None] * filt_1d[None, :]


def _make_upsampler(num_classes: int, factor: int) -> nn.ConvTranspose2d:
    """Returns a fixed bilinear ``factor``x upsampling as a ConvTranspose2d.

    As in FCN's reference nets, the deconvolutions are bilinear and not learned (lr_mult 0). Each
    class maps only to itself, so the layer is depthwise (groups = num_classes): FCN's dense
    (C, C, k, k) weight is zero off the diagonal anyway, and the dense stride-32 one alone would
    hold 6.5 M parameters. Kernel 2f, stride f, padding f/2 maps an h-cell map to exactly f*h
    pixels with cell centers aligned.
    """
    upsampler = nn.ConvTranspose2d(
        num_classes, num_classes, kernel_size=2 * factor, stride=factor, padding=factor // 2,
        groups=num_classes, bias=False,
    )
    with torch.no_grad():
        upsampler.weight.copy_(bilinear_kernel(2 * factor).expand(num_classes, 1, -1, -1))
    upsampler.weight.requires_grad_(False)
    return upsampler


def _conv_unit(in_channels: int, out_channels: int, kernel_size: int, batch_norm: bool) -> list:
    layers: list[nn.Module] = [
        nn.Conv2d(in_channels, out_channels, kernel_size, padding=kernel_size // 2,
                  bias=not batch_norm)
    ]
    if batch_norm:
        layers.append(nn.BatchNorm2d(out_channels))
    layers.append(nn.ReLU(inplace=True))
    return layers


class _VggFcnBackbone(nn.Module):
    """VGG16 blocks 1-5 plus fc6/fc7 as convolutions; returns pool3, pool4 and fc7 features."""

    def __init__(self, width: float, fc6_kernel_size: int, batch_norm: bool, dropout: float):
        super().__init__()
        blocks = []
        in_channels = 3
        self.block_channels: list[int] = []
        for num_convs, channels_at_1 in VGG16_BLOCKS:
            out_channels = scaled_channels(channels_at_1, width)
            layers: list[nn.Module] = []
            for _ in range(num_convs):
                layers += _conv_unit(in_channels, out_channels, 3, batch_norm)
                in_channels = out_channels
            layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
            blocks.append(nn.Sequential(*layers))
            self.block_channels.append(out_channels)
        self.blocks = nn.ModuleList(blocks)
        fc_channels = scaled_channels(VGG16_FC_CHANNELS, width)
        fc_layers = _conv_unit(in_channels, fc_channels, fc6_kernel_size, batch_norm)
        if dropout > 0:
            fc_layers.append(nn.Dropout2d(dropout))
        fc_layers += _conv_unit(fc_channels, fc_channels, 1, batch_norm)
        if dropout > 0:
            fc_layers.append(nn.Dropout2d(dropout))
        self.fc67 = nn.Sequential(*fc_layers)
        self.fc_channels = fc_channels

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        pools = []
        for block in self.blocks:
            x = block(x)
            pools.append(x)
        fc7 = self.fc67(x)
        return pools[2], pools[3], fc7


class _FcnBase(nn.Module):
    """Shared input handling: normalization, padding to a multiple of 32 and cropping back."""

    arch_name = ""

    def __init__(self, num_classes: int, width: float, fc6_kernel_size: int, batch_norm: bool,
                 dropout: float):
        super().__init__()
        if num_classes < 2:
            raise ValueError(f"num_classes must be >= 2, got {num_classes}")
        if not width > 0:
            raise ValueError(f"width must be > 0, got {width}")
        if fc6_kernel_size < 1 or fc6_kernel_size % 2 == 0:
            raise ValueError(
                f"fc6_kernel_size must be a positive odd number, got {fc6_kernel_size}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout}")
        self.num_classes = num_classes
        self.width = width
        self.backbone = _VggFcnBackbone(width, fc6_kernel_size, batch_norm, dropout)
        self.register_buffer("rgb_mean", torch.tensor(_RGB_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("rgb_std", torch.tensor(_RGB_STD).view(1, 3, 1, 1), persistent=False)

    def _scores_padded(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        """Returns logits (B, num_classes, H, W) for float RGB (B, 3, H, W) in [0, 1]."""
        if rgb.dim() != 4 or rgb.shape[1] != 3:
            raise ValueError(f"expected input of shape (B, 3, H, W), got {tuple(rgb.shape)}")
        height, width = rgb.shape[-2:]
        x = (rgb - self.rgb_mean) / self.rgb_std
        pad_bottom = (-height) % STRIDE
        pad_right = (-width) % STRIDE
        if pad_bottom or pad_right:
            x = F.pad(x, (0, pad_right, 0, pad_bottom))
        scores = self._scores_padded(x)
        return scores[:, :, :height, :width]

    @torch.no_grad()
    def predict_proba(self, rgb: torch.Tensor) -> torch.Tensor:
        """Returns softmax probabilities (B, num_classes, H, W)."""
        return torch.softmax(self.forward(rgb), dim=1)


class FCN32s(_FcnBase):
    """FCN-32s: VGG16 backbone, a 1x1 score layer and one stride-32 bilinear-initialized deconv."""

    arch_name = "fcn32s"

    def __init__(self, num_classes: int = NUM_CLASSES, width: float = DEFAULT_WIDTH,
                 fc6_kernel_size: int = 3, batch_norm: bool = True, dropout: float = 0.0):
        super().__init__(num_classes, width, fc6_kernel_size, batch_norm, dropout)
        self.score_fr = nn.Conv2d(self.backbone.fc_channels, num_classes, kernel_size=1)
        self.upscore = _make_upsampler(num_classes, 32)

    def _scores_padded(self, x: torch.Tensor) -> torch.Tensor:
        _, _, fc7 = self.backbone(x)
        return self.upscore(self.score_fr(fc7))


class FCN8s(_FcnBase):
    """FCN-8s: FCN-32s plus pool4 and pool3 skips fused at strides 16 and 8, then 8x upsampling."""

    arch_name = "fcn8s"

    def __init__(self, num_classes: int = NUM_CLASSES, width: float = DEFAULT_WIDTH,
                 fc6_kernel_size: int = 3, batch_norm: bool = True, dropout: float = 0.0):
        super().__init__(num_classes, width, fc6_kernel_size, batch_norm, dropout)
        pool3_channels = self.backbone.block_channels[2]
        pool4_channels = self.backbone.block_channels[3]
        self.score_fr = nn.Conv2d(self.backbone.fc_channels, num_classes, kernel_size=1)
        self.score_pool4 = nn.Conv2d(pool4_channels, num_classes, kernel_size=1)
        self.score_pool3 = nn.Conv2d(pool3_channels, num_classes, kernel_size=1)
        # Zero-initialized skips start the net as FCN-32s-like, as FCN's training recipe does.
        for skip in (self.score_pool4, self.score_pool3):
            nn.init.zeros_(skip.weight)
            nn.init.zeros_(skip.bias)
        self.upscore2 = _make_upsampler(num_classes, 2)
        self.upscore_pool4 = _make_upsampler(num_classes, 2)
        self.upscore8 = _make_upsampler(num_classes, 8)

    def _scores_padded(self, x: torch.Tensor) -> torch.Tensor:
        pool3, pool4, fc7 = self.backbone(x)
        fuse_pool4 = self.upscore2(self.score_fr(fc7)) + self.score_pool4(pool4)
        fuse_pool3 = self.upscore_pool4(fuse_pool4) + self.score_pool3(pool3)
        return self.upscore8(fuse_pool3)


_REGISTRY: dict[str, Callable[..., _FcnBase]] = {"fcn32s": FCN32s, "fcn8s": FCN8s}


def model_names() -> tuple[str, ...]:
    """Returns the registered network names."""
    return tuple(_REGISTRY)


def create_model(name: str, num_classes: int = NUM_CLASSES, width: float = DEFAULT_WIDTH,
                 **kwargs) -> _FcnBase:
    """Builds a registered network.

    Args:
        name: ``fcn32s`` or ``fcn8s``.
        num_classes: Number of output classes (40: background + 39 items).
        width: Channel-width multiplier (1.0 = VGG16).
        **kwargs: ``fc6_kernel_size``, ``batch_norm``, ``dropout``.

    Raises:
        ValueError: for an unknown name (listing the known ones) or bad sizes.
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(_REGISTRY)}")
    return _REGISTRY[name](num_classes=num_classes, width=width, **kwargs)


def count_parameters(model: nn.Module) -> int:
    """Returns the number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
