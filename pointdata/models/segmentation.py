"""Segmentation models (set S): PointingNet-S and the paper's Table 3 baselines.

All output one logit per pixel at the input's size (``out_dim`` channels), trained with
BCE-with-logits. Readings of the paper are in docs/models.md.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from . import register
from .backbones import encoder as make_encoder


def conv_bn(cin: int, cout: int, k: int | tuple[int, int] = 3, dilation: int = 1) -> nn.Sequential:
    kh, kw = (k, k) if isinstance(k, int) else k
    pad = (dilation * (kh - 1) // 2, dilation * (kw - 1) // 2)
    return nn.Sequential(nn.Conv2d(cin, cout, (kh, kw), padding=pad, dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class ResConv(nn.Module):
    """Two 3x3 conv-BN-ReLU with an identity skip (2 conv layers)."""

    def __init__(self, c: int):
        super().__init__()
        self.a = conv_bn(c, c)
        self.b = nn.Sequential(nn.Conv2d(c, c, 3, padding=1, bias=False), nn.BatchNorm2d(c))

    def forward(self, x):
        return F.relu(self.b(self.a(x)) + x)


ARM_PRIOR = 0.02  # about the share of arm pixels in the synthetic and the paper's images


def head_prior(conv: nn.Conv2d, prior: float = ARM_PRIOR) -> nn.Conv2d:
    """Start the logit head at the class prior (bias log(p / (1 - p)), RetinaNet's trick for rare positives).

    With a zero bias every pixel starts at p = 0.5, and the first epochs are spent learning that almost
    every pixel is background (the models predicted all background for several epochs). Returns ``conv``."""
    import math

    nn.init.normal_(conv.weight, std=0.01)
    nn.init.constant_(conv.bias, math.log(prior / (1 - prior)))
    return conv


def _up(x, ref):
    return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=False)


class PointingNetS(nn.Module):
    """Encoder -> four parallel convolutions on the latent (11x1, 1x11, atrous 2, atrous 3) with skips
    between them -> concatenation -> decoder with skips from the encoder stages -> 1x1 logits."""

    def __init__(self, in_channels=3, out_dim=1, encoder="wide_resnet101_2", branch_channels=256,
                 decoder_channels=(256, 128, 64, 32), decoder_convs=12, pretrained="", output_stride=32):
        super().__init__()
        self.encoder = make_encoder(encoder, in_channels, pretrained, output_stride)
        ch = self.encoder.channels  # strides 2, 4, 8, 16, 32 (2, 4, 8, 8, 8 at output_stride 8)
        c_lat, b = ch[4], branch_channels
        self.reduce = conv_bn(c_lat, b, 1)
        # branch i sees the latent plus the output of branch i-1 ("skip connections between the convolutions")
        self.branches = nn.ModuleList([conv_bn(b, b, (11, 1)), conv_bn(b, b, (1, 11)),
                                       conv_bn(b, b, 3, dilation=2), conv_bn(b, b, 3, dilation=3)])
        self.fuse = conv_bn(4 * b + b, decoder_channels[0], 1)
        stages = []
        cin = decoder_channels[0]
        skips = [ch[3], ch[2], ch[1], ch[0]]
        if decoder_convs < 2 or decoder_convs % 2:
            raise ValueError("decoder_convs (per decoder stage) must be even and >= 2")
        for cs, cout in zip(skips, decoder_channels):
            # per stage: a conv fusing the upsampled path with the encoder skip, residual pairs, a closing conv
            layers = ([conv_bn(cin + cs, cout, 3)] + [ResConv(cout) for _ in range((decoder_convs - 2) // 2)]
                      + [conv_bn(cout, cout, 3)])
            stages.append(nn.Sequential(*layers))
            cin = cout
        self.decoder = nn.ModuleList(stages)
        self.head = head_prior(nn.Conv2d(cin, out_dim, 1))

    def forward(self, x):
        size = x.shape[-2:]
        f = self.encoder(x)
        z = self.reduce(f[4])
        outs, prev = [], 0
        for br in self.branches:
            prev = br(z + prev)
            outs.append(prev)
        y = self.fuse(torch.cat([*outs, z], 1))
        for stage, skip in zip(self.decoder, [f[3], f[2], f[1], f[0]]):
            y = stage(torch.cat([_up(y, skip), skip], 1))
        return F.interpolate(self.head(y), size=size, mode="bilinear", align_corners=False)


@register("pointingnet-s", task="segmentation", family="segmentation")
def pointingnet_s(*, in_channels: int = 3, out_dim: int = 1, encoder: str = "wide_resnet101_2",
                  branch_channels: int = 256, decoder_channels: tuple = (256, 128, 64, 32), decoder_convs: int = 12,
                  pretrained: str = "", output_stride: int = 32):
    """PointingNet-S: WideResNet-101 encoder, 4 parallel convolutions, skip decoder (4 x 12 = 48 conv layers by default).

    ``output_stride`` 16 / 8 dilates the encoder's last stages (the branches then see a larger latent; the
    decoder stages whose skip has the latent's size do not upsample)."""
    return PointingNetS(in_channels, out_dim, encoder, branch_channels, tuple(decoder_channels), decoder_convs,
                        pretrained, output_stride)


class AutoEncoder(nn.Module):
    """Conv encoder (stride 2^depth) and transposed-conv decoder, no skip connections."""

    def __init__(self, in_channels=3, out_dim=1, width=32, depth=4):
        super().__init__()
        enc, dec, c = [], [], in_channels
        for i in range(depth):
            enc += [conv_bn(c, width * 2 ** i), nn.MaxPool2d(2)]
            c = width * 2 ** i
        for i in reversed(range(depth)):
            cout = width * 2 ** max(i - 1, 0)
            dec += [nn.ConvTranspose2d(c, cout, 2, stride=2), nn.BatchNorm2d(cout), nn.ReLU(inplace=True), conv_bn(cout, cout)]
            c = cout
        self.enc, self.dec, self.head = nn.Sequential(*enc), nn.Sequential(*dec), head_prior(nn.Conv2d(c, out_dim, 1))
        self.depth = depth

    def forward(self, x):
        size = x.shape[-2:]
        m = 2 ** self.depth
        h, w = (size[0] + m - 1) // m * m, (size[1] + m - 1) // m * m
        x = F.pad(x, (0, w - size[1], 0, h - size[0]))
        return self.head(self.dec(self.enc(x)))[..., : size[0], : size[1]]


@register("autoencoder", task="segmentation", family="segmentation")
def autoencoder(*, in_channels: int = 3, out_dim: int = 1, width: int = 32, depth: int = 4):
    """Autoencoder baseline (encode the image, decode the mask; no skips)."""
    return AutoEncoder(in_channels, out_dim, width, depth)


class UNet(nn.Module):
    def __init__(self, in_channels=3, out_dim=1, width=64, depth=4):
        super().__init__()
        w = [width * 2 ** i for i in range(depth + 1)]
        self.down = nn.ModuleList([nn.Sequential(conv_bn(in_channels, w[0]), conv_bn(w[0], w[0]))] +
                                  [nn.Sequential(conv_bn(w[i], w[i + 1]), conv_bn(w[i + 1], w[i + 1])) for i in range(depth)])
        self.up = nn.ModuleList([nn.ConvTranspose2d(w[i + 1], w[i], 2, stride=2) for i in reversed(range(depth))])
        self.dec = nn.ModuleList([nn.Sequential(conv_bn(2 * w[i], w[i]), conv_bn(w[i], w[i])) for i in reversed(range(depth))])
        self.head = head_prior(nn.Conv2d(w[0], out_dim, 1))

    def forward(self, x):
        skips = []
        for i, d in enumerate(self.down):
            x = d(x if i == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        x = skips.pop()
        for up, dec in zip(self.up, self.dec):
            s = skips.pop()
            x = dec(torch.cat([_up(up(x), s), s], 1))
        return self.head(x)


@register("unet", task="segmentation", family="segmentation")
def unet(*, in_channels: int = 3, out_dim: int = 1, width: int = 64, depth: int = 4):
    """U-Net (Ronneberger et al. 2015)."""
    return UNet(in_channels, out_dim, width, depth)


class UNetPP(nn.Module):
    """U-Net++ (Zhou et al. 2018): nested dense skip pathways X[i][j]."""

    def __init__(self, in_channels=3, out_dim=1, width=32, depth=4):
        super().__init__()
        w = [width * 2 ** i for i in range(depth + 1)]
        self.depth = depth
        self.nodes = nn.ModuleDict()
        for i in range(depth + 1):
            self.nodes[f"{i}_0"] = nn.Sequential(conv_bn(in_channels if i == 0 else w[i - 1], w[i]), conv_bn(w[i], w[i]))
        for j in range(1, depth + 1):
            for i in range(depth + 1 - j):
                cin = w[i] * j + w[i + 1]
                self.nodes[f"{i}_{j}"] = nn.Sequential(conv_bn(cin, w[i]), conv_bn(w[i], w[i]))
        self.head = head_prior(nn.Conv2d(w[0], out_dim, 1))

    def forward(self, x):
        X = {}
        for i in range(self.depth + 1):
            X[(i, 0)] = self.nodes[f"{i}_0"](x if i == 0 else F.max_pool2d(X[(i - 1, 0)], 2))
        for j in range(1, self.depth + 1):
            for i in range(self.depth + 1 - j):
                ins = [X[(i, k)] for k in range(j)] + [_up(X[(i + 1, j - 1)], X[(i, 0)])]
                X[(i, j)] = self.nodes[f"{i}_{j}"](torch.cat(ins, 1))
        return self.head(X[(0, self.depth)])


@register("unetpp", task="segmentation", family="segmentation")
def unetpp(*, in_channels: int = 3, out_dim: int = 1, width: int = 32, depth: int = 4):
    """U-Net++ (nested skip pathways)."""
    return UNetPP(in_channels, out_dim, width, depth)


class FPN(nn.Module):
    """Feature Pyramid Network segmentation (Kirillov et al. panoptic FPN head) over an encoder."""

    def __init__(self, in_channels=3, out_dim=1, encoder="resnet34", pyramid=256, seg=128, pretrained=""):
        super().__init__()
        self.encoder = make_encoder(encoder, in_channels, pretrained)
        ch = self.encoder.channels
        self.lateral = nn.ModuleList([nn.Conv2d(c, pyramid, 1) for c in ch[1:]])  # strides 4..32
        self.smooth = nn.ModuleList([conv_bn(pyramid, seg) for _ in ch[1:]])
        self.head = nn.Sequential(conv_bn(seg, seg), head_prior(nn.Conv2d(seg, out_dim, 1)))

    def forward(self, x):
        size = x.shape[-2:]
        f = self.encoder(x)[1:]
        p = [None] * len(f)
        p[-1] = self.lateral[-1](f[-1])
        for i in range(len(f) - 2, -1, -1):
            p[i] = self.lateral[i](f[i]) + _up(p[i + 1], f[i])
        y = sum(_up(s(pi), p[0]) for s, pi in zip(self.smooth, p))
        return F.interpolate(self.head(y), size=size, mode="bilinear", align_corners=False)


@register("fpn", task="segmentation", family="segmentation")
def fpn(*, in_channels: int = 3, out_dim: int = 1, encoder: str = "resnet34", pyramid: int = 256, seg: int = 128,
        pretrained: str = ""):
    """FPN (Lin et al. 2017) with a panoptic-FPN segmentation head."""
    return FPN(in_channels, out_dim, encoder, pyramid, seg, pretrained)


class ASPP(nn.Module):
    def __init__(self, cin: int, c: int, rates=(6, 12, 18)):
        super().__init__()
        self.branches = nn.ModuleList([conv_bn(cin, c, 1)] + [conv_bn(cin, c, 3, dilation=r) for r in rates])
        self.pool = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(cin, c, 1), nn.ReLU(inplace=True))
        self.project = conv_bn(c * (len(rates) + 2), c, 1)

    def forward(self, x):
        outs = [b(x) for b in self.branches] + [self.pool(x).expand(-1, -1, *x.shape[-2:])]
        return self.project(torch.cat(outs, 1))


class DeepLabV3Plus(nn.Module):
    """DeepLabV3+ (Chen et al. 2018): ASPP on the stride-32 features, decoder with the stride-4 features."""

    def __init__(self, in_channels=3, out_dim=1, encoder="resnet101", aspp=256, low=48, rates=(6, 12, 18), pretrained=""):
        super().__init__()
        self.encoder = make_encoder(encoder, in_channels, pretrained)
        ch = self.encoder.channels
        self.aspp = ASPP(ch[4], aspp, tuple(rates))
        self.low = conv_bn(ch[1], low, 1)
        self.dec = nn.Sequential(conv_bn(aspp + low, aspp), conv_bn(aspp, aspp), head_prior(nn.Conv2d(aspp, out_dim, 1)))

    def forward(self, x):
        size = x.shape[-2:]
        f = self.encoder(x)
        low = self.low(f[1])
        y = self.dec(torch.cat([_up(self.aspp(f[4]), low), low], 1))
        return F.interpolate(y, size=size, mode="bilinear", align_corners=False)


@register("deeplabv3plus", task="segmentation", family="segmentation")
def deeplabv3plus(*, in_channels: int = 3, out_dim: int = 1, encoder: str = "resnet101", aspp: int = 256, low: int = 48,
                  rates: tuple = (6, 12, 18), pretrained: str = ""):
    """DeepLabV3+ with a ResNet-101 encoder (the paper's setting)."""
    return DeepLabV3Plus(in_channels, out_dim, encoder, aspp, low, tuple(rates), pretrained)


class FCN(nn.Module):
    """A fully convolutional head (torchvision FCN style: 3x3 conv, dropout, 1x1) on the stride-32 features."""

    def __init__(self, in_channels=3, out_dim=1, encoder="resnet101", head=512, pretrained=""):
        super().__init__()
        self.encoder = make_encoder(encoder, in_channels, pretrained)
        c = self.encoder.channels[4]
        self.head = nn.Sequential(conv_bn(c, head), nn.Dropout(0.1), head_prior(nn.Conv2d(head, out_dim, 1)))

    def forward(self, x):
        return F.interpolate(self.head(self.encoder(x)[4]), size=x.shape[-2:], mode="bilinear", align_corners=False)


@register("fcn", task="segmentation", family="segmentation")
def fcn(*, in_channels: int = 3, out_dim: int = 1, encoder: str = "resnet101", head: int = 512, pretrained: str = ""):
    """FCN head on an encoder: the paper's ResNet-101 and DenseNet-201 segmentation rows."""
    return FCN(in_channels, out_dim, encoder, head, pretrained)
