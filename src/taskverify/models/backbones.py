"""The detector's backbones, built to train from scratch (no weights are ever downloaded).

* ``small`` (quick profile): six 3x3 conv + GroupNorm + ReLU layers, stride 8, 128
  channels, trained from scratch on a CPU in minutes at a reduced internal resolution
  (stride 8 at half resolution gives the feature grid of stride 16 at full resolution).
* ``zf`` (paper profile): the Zeiler-Fergus five-conv network of the paper's Faster R-CNN
  (96 7x7/2, pool, 256 5x5/2, pool, 384, 384, 256 3x3), stride 16.

:mod:`taskverify.models.detector` builds the Faster R-CNN around them.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import torch
from torch import nn
from torchvision.ops import Conv2dNormActivation

from taskverify.errors import InputError

BACKBONES = ("small", "zf")


class SmallBackbone(nn.Module):
    """Compact backbone for the quick profile: stride 8, ``out_channels`` features.

    Six 3x3 conv layers (strides 2, 2, 2, 1, 1, 1) with GroupNorm and ReLU. Stride 8
    because the quick profile runs at half resolution: at 160 x 200 pixels a stride-16
    grid (10 x 13) has cells larger than many objects. GroupNorm rather than BatchNorm
    because detection batches are a few images: it behaves the same in training and
    evaluation and for any batch size. He-initialised: it has no pretrained weights to
    start from.

    Parameters
    ----------
    widths : sequence of int
        Channels of each layer; the last is ``out_channels``.
    strides : sequence of int
        Stride of each layer (their product is the backbone's stride).
    groups : int
        GroupNorm groups.

    Shapes: input (B, 3, H, W) float, output (B, widths[-1], ~H / S, ~W / S) with S the
    product of ``strides`` (8 by default).
    """

    def __init__(
        self,
        widths: Sequence[int] = (32, 48, 64, 96, 128, 128),
        strides: Sequence[int] = (2, 2, 2, 1, 1, 1),
        groups: int = 8,
    ):
        super().__init__()
        if len(widths) != len(strides):
            raise ValueError(f"expected as many widths as strides, got {widths}, {strides}")
        layers, c_in = [], 3
        for w, s in zip(widths, strides, strict=True):
            layers.append(
                Conv2dNormActivation(
                    c_in, w, kernel_size=3, stride=s, norm_layer=partial(nn.GroupNorm, groups)
                )
            )
            c_in = w
        self.body = nn.Sequential(*layers)
        self.out_channels = int(widths[-1])
        he_init(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


class ZFBackbone(nn.Module):
    """The Zeiler-Fergus conv layers of the paper's Faster R-CNN (py-faster-rcnn's ZF).

    conv1 96 7x7/2, ReLU, LRN, max-pool 3x3/2; conv2 256 5x5/2, ReLU, LRN, max-pool 3x3/2;
    conv3 384 3x3, conv4 384 3x3, conv5 256 3x3, each with ReLU. Stride 16, 256 channels.

    The paper's conv layers came pretrained; with no downloaded weights they are
    He-initialised here instead, since N(0, 0.01) through five unnormalised ReLU layers
    shrinks the activations about 400-fold and would not train from scratch. The paper's
    N(0, 0.01) applies to the layers it calls new (RPN and detection heads), see
    :func:`build_detector`.

    Shapes: input (B, 3, H, W), output (B, 256, ~H / 16, ~W / 16).
    """

    def __init__(self):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(3, 96, 7, stride=2, padding=3),
            nn.ReLU(inplace=True),
            nn.LocalResponseNorm(3, alpha=5e-5, beta=0.75),
            nn.MaxPool2d(3, stride=2, padding=1),
            nn.Conv2d(96, 256, 5, stride=2, padding=2),
            nn.ReLU(inplace=True),
            nn.LocalResponseNorm(3, alpha=5e-5, beta=0.75),
            nn.MaxPool2d(3, stride=2, padding=1),
            nn.Conv2d(256, 384, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(384, 384, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(384, 256, 3, padding=1),
            nn.ReLU(inplace=True),
        )
        self.out_channels = 256
        he_init(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


def build_backbone(name: str, widths: Sequence[int] | None = None) -> nn.Module:
    """A backbone by name (``small``, with layer ``widths``, or ``zf``), freshly initialised."""
    if name == "small":
        if not widths:
            return SmallBackbone()
        if len(widths) != 6 or any(int(w) < 8 or int(w) % 8 for w in widths):
            raise InputError(
                None,
                f"the small backbone needs 6 layer widths, multiples of 8, got {list(widths)}",
                "train.detector_widths",
            )
        return SmallBackbone([int(w) for w in widths])
    if name == "zf":
        return ZFBackbone()
    raise InputError(None, f"unknown detector backbone {name!r}; known: {BACKBONES}")


def he_init(module: nn.Module) -> None:
    """He-normal weights (fan in) and zero biases for every conv and linear layer."""
    # fan_in keeps the forward activations' scale (needed without normalisation, as in ZF
    # and the MLP box head, whose 6272 -> 256 layer fan_out would amplify 7-fold).
    for m in module.modules():
        if isinstance(m, nn.Conv2d | nn.Linear):
            nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def normal_init(module: nn.Module, std: float) -> None:
    """N(0, ``std``) weights and zero biases for every conv and linear layer."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d | nn.Linear):
            nn.init.normal_(m.weight, std=std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
