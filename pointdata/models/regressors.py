"""Baselines for the estimation table (paper Table 5): a simple CNN, VGG-19 and DenseNet on I.

Each is an encoder (its first convolution taking the recipe's channel count) + the same three heads
as PointingNet-E (:class:`~pointdata.models.pointingnet_e.EstimationHeads`) and the same loss, so
the table compares encoders. ``width`` divides channel widths (smoke recipes); 1 = torchvision's.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from .pointingnet_e import EstimationHeads


class SimpleCNN(nn.Module):
    """Four conv layers (conv-BN-ReLU-maxpool) then global pooling + the three heads."""

    def __init__(self, in_channels: int = 3, widths: Sequence[int] = (32, 64, 128, 256), *,
                 head_widths=(512, 256, 128), yaw_range_deg=(-125.0, 125.0), pitch_range_deg=(-90.0, 90.0)):
        super().__init__()
        layers, c = [], in_channels
        for w in widths:
            layers += [nn.Conv2d(c, w, 3, padding=1), nn.BatchNorm2d(w), nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            c = w
        self.encoder = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.heads = EstimationHeads(c, head_widths, yaw_range_deg, pitch_range_deg)

    def forward(self, x):
        return self.heads(self.encoder(x))


class VGG19Regressor(nn.Module):
    """torchvision VGG-19 (config E, batch norm optional) features, widths divided by ``width``."""

    def __init__(self, in_channels: int = 3, width: int = 1, batch_norm: bool = True, *, head_widths=(512, 256, 128),
                 yaw_range_deg=(-125.0, 125.0), pitch_range_deg=(-90.0, 90.0)):
        super().__init__()
        from torchvision.models.vgg import cfgs, make_layers

        cfg = [v if v == "M" else max(4, int(v) // width) for v in cfgs["E"]]
        feats = make_layers(cfg, batch_norm=batch_norm)
        first = feats[0]
        feats[0] = nn.Conv2d(in_channels, first.out_channels, 3, padding=1)
        c = [v for v in cfg if v != "M"][-1]
        self.encoder = nn.Sequential(feats, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.heads = EstimationHeads(c, head_widths, yaw_range_deg, pitch_range_deg)

    def forward(self, x):
        return self.heads(self.encoder(x))


class DenseNetRegressor(nn.Module):
    """torchvision DenseNet (121 by default: growth 32, blocks 6-12-24-16), widths divided by ``width``."""

    def __init__(self, in_channels: int = 3, width: int = 1, block_config: Sequence[int] = (6, 12, 24, 16), *,
                 head_widths=(512, 256, 128), yaw_range_deg=(-125.0, 125.0), pitch_range_deg=(-90.0, 90.0)):
        super().__init__()
        from torchvision.models.densenet import DenseNet

        net = DenseNet(growth_rate=max(4, 32 // width), block_config=tuple(block_config),
                       num_init_features=max(8, 64 // width))
        conv0 = net.features.conv0
        net.features.conv0 = nn.Conv2d(in_channels, conv0.out_channels, 7, stride=2, padding=3, bias=False)
        c = net.classifier.in_features
        self.encoder = nn.Sequential(net.features, nn.ReLU(inplace=True), nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.heads = EstimationHeads(c, head_widths, yaw_range_deg, pitch_range_deg)

    def forward(self, x):
        return self.heads(self.encoder(x))
