"""PointingNet-E (paper, "Pointing Estimation"): ConvNeXt encoder with skip pathways + three FC heads.

Output of every estimation model here: (N, 5) = x_m, y_m, z_m (fingertip in the camera frame O_c,
metres), yaw_deg, pitch_deg (CONVENTIONS.md). Our reading of the paper (docs/models-estimation.md):

- "eight-layers ConvNeXt encoder": torchvision's ConvNeXt ``features`` is exactly eight modules
  (stem, stage 1, downsample, stage 2, downsample, stage 3, downsample, stage 4); those are the layers.
- "the output of layer i is passed to layer i+1 and also concatenated with the output of layer i+2
  after down-sampling": for k = 2..7, z_k = fuse_k(cat(f_k(z_{k-1}), avgpool2(z_{k-2}))), fuse_k a 1x1
  convolution back to f_k's width, initialised to pass f_k through (so pretrained weights start
  exactly as torchvision's). Each pair (k-2, k) differs by exactly one stride-2 step.
- the first convolution takes the recipe's channel count (7 for C = I + D + B); from pretrained RGB
  weights, extra input channels start as the mean of the RGB filters.
- "three different FC-NN blocks ... four FC layers having ReLU activation functions in between ...
  only the FC-NNs of the angles have a Sigmoid at the output": each head is
  Linear-ReLU-Linear-ReLU-Linear-ReLU-Linear on the pooled, layer-normed encoder output; the angle
  heads' sigmoid is mapped affinely onto the recipe's yaw / pitch range, the position head is linear
  (plus a fixed offset, (2.75, 0, 0) m by default: the middle of the paper's distance range).
- loss = RMSE(position, metres) + lambda * MAE(yaw + pitch, radians): :func:`estimation_loss`.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

OUTPUTS = ("x_m", "y_m", "z_m", "yaw_deg", "pitch_deg")
# the norm of the stem, the downsampling layers and the pooled features (torchvision ConvNeXt's ``norm_layer``):
# "layer" is torchvision's LayerNorm2d (and what pretrained weights hold); "batch" is BatchNorm2d, which a
# from-scratch micro ConvNeXt needs to learn pitch at smoke scale (docs/models-estimation.md, Table 5)
NORMS = ("layer", "batch")


def check_norm(norm: str, *, pretrained: bool) -> None:
    """``norm`` is one of :data:`NORMS`, and "layer" when the ConvNeXt starts from pretrained weights."""
    from . import ModelError

    if norm not in NORMS:
        raise ModelError(f"norm is one of {', '.join(NORMS)}, not {norm!r}", item="model.params.norm")
    if norm != "layer" and pretrained:
        raise ModelError(f"norm = {norm!r} needs random init: the pretrained ConvNeXt weights hold LayerNorms",
                         item="model.params.norm")


def block_settings(variant: str | Sequence[Sequence[int]]):
    from torchvision.models.convnext import CNBlockConfig

    presets = {
        "tiny": [(96, 3), (192, 3), (384, 9), (768, 3)],
        "small": [(96, 3), (192, 3), (384, 27), (768, 3)],
        "base": [(128, 3), (256, 3), (512, 27), (1024, 3)],
        "micro": [(16, 1), (32, 1), (64, 1), (128, 1)],  # smoke recipes: trains on 2 CPU cores in seconds
    }
    spec = presets[variant] if isinstance(variant, str) else [tuple(s) for s in variant]
    if isinstance(variant, str) and variant not in presets:
        raise ValueError(f"unknown ConvNeXt variant {variant!r}; known: {', '.join(presets)}")
    if len(spec) != 4:
        raise ValueError("a ConvNeXt has four stages: give four (width, blocks) pairs")
    return [CNBlockConfig(w, spec[i + 1][0] if i < 3 else None, n) for i, (w, n) in enumerate(spec)]


def _features_widths(features: nn.Sequential, in_channels: int) -> list[int]:
    with torch.no_grad():
        x = torch.zeros(1, in_channels, 64, 64)
        widths = []
        for layer in features:
            x = layer(x)
            widths.append(x.shape[1])
    return widths


class Head(nn.Module):
    """Four fully connected layers with ReLU in between."""

    def __init__(self, in_features: int, widths: Sequence[int], out: int):
        super().__init__()
        dims = [in_features, *widths]
        if len(widths) != 3:
            raise ValueError("a head has four FC layers: give three hidden widths")
        layers: list[nn.Module] = []
        for a, b in zip(dims[:-1], dims[1:]):
            layers += [nn.Linear(a, b), nn.ReLU(inplace=True)]
        layers.append(nn.Linear(dims[-1], out))
        self.net = nn.Sequential(*layers)

    def forward(self, x):
        return self.net(x)


class EstimationHeads(nn.Module):
    """Yaw (sigmoid onto yaw_range_deg), pitch (sigmoid onto pitch_range_deg), position (linear)."""

    def __init__(self, in_features: int, widths: Sequence[int] = (512, 256, 128),
                 yaw_range_deg: Sequence[float] = (-125.0, 125.0), pitch_range_deg: Sequence[float] = (-90.0, 90.0),
                 position_offset_m: Sequence[float] = (2.75, 0.0, 0.0)):
        super().__init__()
        self.yaw = Head(in_features, widths, 1)
        self.pitch = Head(in_features, widths, 1)
        self.position = Head(in_features, widths, 3)
        self.register_buffer("yaw_range", torch.tensor([float(v) for v in yaw_range_deg]))
        self.register_buffer("pitch_range", torch.tensor([float(v) for v in pitch_range_deg]))
        # the linear position head predicts standardised coordinates: position = offset + scale * head (still affine).
        # Until fit_position sets them from the training side (the estimation task does, before training), the
        # offset is the middle of the paper's range (x forward 0.5-5 m) and the scale 1 m, so a fresh model
        # starts 2.75 m in front of the camera, not at it. Both are buffers: they travel in the checkpoint.
        self.register_buffer("position_offset", torch.tensor([float(v) for v in position_offset_m]))
        self.register_buffer("position_scale", torch.ones(3))

    def fit_position(self, xyz, hflip: float = 0.0) -> None:
        """Per-axis standardisation from the training targets (N, 3) metres; ``hflip``: the probability that an item
        is mirrored (y changes sign), so y's mean is that of the augmented targets."""
        import numpy as np

        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        if not len(xyz):
            return
        mean, sq = xyz.mean(0), (xyz ** 2).mean(0)
        mean[1] *= 1.0 - 2.0 * float(hflip)
        std = np.sqrt(np.maximum(sq - mean ** 2, 0.0))
        std = np.where(std > 1e-3, std, 1.0)  # a constant axis: unit scale (metres)
        with torch.no_grad():
            self.position_offset.copy_(torch.as_tensor(mean, dtype=torch.float32))
            self.position_scale.copy_(torch.as_tensor(std, dtype=torch.float32))

    def fit_angles(self, yaw_deg, pitch_deg, hflip: float = 0.0) -> None:
        """Start the angle heads at the training targets' mean: the last layer's bias of each set to the logit of
        the mean's place in its range (the angles' counterpart of :meth:`fit_position`; the sigmoid and its range
        stay as they are). Yaw: the circular mean of the ``hflip``-augmented targets (mirroring negates yaw)."""
        import numpy as np

        yaw, pitch = (np.asarray(v, dtype=np.float64).ravel() for v in (yaw_deg, pitch_deg))
        if not len(yaw):
            return
        r = np.radians(yaw)
        y_mean = float(np.degrees(np.arctan2((1.0 - 2.0 * float(hflip)) * np.sin(r).mean(), np.cos(r).mean())))
        for head, rng, mean in ((self.yaw, self.yaw_range, y_mean), (self.pitch, self.pitch_range, float(pitch.mean()))):
            lo, hi = (float(v) for v in rng)
            q = min(max((mean - lo) / (hi - lo), 1e-3), 1.0 - 1e-3)
            with torch.no_grad():
                head.net[-1].bias.fill_(float(np.log(q / (1.0 - q))))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # checkpoints written before the scale existed: the head's output was metres
        state_dict.setdefault(prefix + "position_scale", torch.ones(3))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, feat):
        lo, hi = self.yaw_range
        yaw = lo + (hi - lo) * torch.sigmoid(self.yaw(feat))
        lo, hi = self.pitch_range
        pitch = lo + (hi - lo) * torch.sigmoid(self.pitch(feat))
        return torch.cat([self.position_offset + self.position_scale * self.position(feat), yaw, pitch], dim=1)


class SkipConvNeXt(nn.Module):
    """torchvision ConvNeXt ``features`` (8 layers) with the paper's i -> i+2 skip pathways."""

    def __init__(self, in_channels: int = 7, variant: str | Sequence[Sequence[int]] = "tiny",
                 stochastic_depth_prob: float = 0.1, skips: bool = True, net: nn.Module | None = None,
                 pool_grid: Sequence[int] = (1, 1), layer_scale: float = 1e-6, norm: str = "layer"):
        super().__init__()
        from torchvision.models.convnext import ConvNeXt, LayerNorm2d

        check_norm(norm, pretrained=net is not None)

        self.pool_grid = (int(pool_grid[0]), int(pool_grid[1]))
        if len(pool_grid) != 2 or min(self.pool_grid) < 1:
            raise ValueError(f"pool_grid is (rows, columns) >= 1, got {tuple(pool_grid)}")

        if net is None:  # ``net``: a torchvision ConvNeXt already holding pretrained weights
            net = ConvNeXt(block_settings(variant), stochastic_depth_prob=stochastic_depth_prob, layer_scale=layer_scale,
                           norm_layer=None if norm == "layer" else nn.BatchNorm2d)
        stem = net.features[0][0]
        if in_channels != stem.in_channels:  # extra input channels start as the mean of the RGB filters
            new = nn.Conv2d(in_channels, stem.out_channels, stem.kernel_size, stem.stride, stem.padding,
                            bias=stem.bias is not None)
            with torch.no_grad():
                w = stem.weight
                k = min(in_channels, w.shape[1])
                new.weight[:, :k] = w[:, :k]
                if in_channels > k:
                    new.weight[:, k:] = w.mean(dim=1, keepdim=True)
                if stem.bias is not None:
                    new.bias.copy_(stem.bias)
            net.features[0][0] = new
        self.layers = net.features
        self.skips = skips
        widths = _features_widths(self.layers, in_channels)
        self.fuse = nn.ModuleList()
        if skips:
            for k in range(2, len(widths)):
                conv = nn.Conv2d(widths[k] + widths[k - 2], widths[k], 1)
                with torch.no_grad():
                    conv.weight.zero_()
                    conv.bias.zero_()
                    conv.weight[:, : widths[k], 0, 0] = torch.eye(widths[k])
                self.fuse.append(conv)
        # the pooled features' norm (torchvision's classifier starts with the same norm layer as the stem's)
        self.norm = LayerNorm2d(widths[-1], eps=1e-6) if norm == "layer" else nn.BatchNorm2d(widths[-1])
        self.out_features = widths[-1] * self.pool_grid[0] * self.pool_grid[1]

    def forward(self, x):
        outs: list[torch.Tensor] = []
        for k, layer in enumerate(self.layers):
            x = layer(x)
            if self.skips and k >= 2:
                s = outs[k - 2]
                s = F.avg_pool2d(s, 2) if s.shape[-2:] != x.shape[-2:] else s
                if s.shape[-2:] != x.shape[-2:]:
                    s = F.adaptive_avg_pool2d(s, x.shape[-2:])
                x = self.fuse[k - 2](torch.cat([x, s], dim=1))
            outs.append(x)
        # (1, 1): global average pooling (torchvision's head); a grid keeps where in the image the features are
        return self.norm(F.adaptive_avg_pool2d(x, self.pool_grid)).flatten(1)


class PointingNetE(nn.Module):
    """The estimation model: image channels (N, C, H, W) -> (N, 5) x, y, z [m], yaw, pitch [deg]."""

    def __init__(self, in_channels: int = 7, variant: str | Sequence[Sequence[int]] = "tiny", *,
                 head_widths: Sequence[int] = (512, 256, 128), yaw_range_deg=(-125.0, 125.0),
                 pitch_range_deg=(-90.0, 90.0), stochastic_depth_prob: float = 0.1, skips: bool = True,
                 net: nn.Module | None = None, pool_grid: Sequence[int] = (1, 1), layer_scale: float = 1e-6,
                 norm: str = "layer"):
        super().__init__()
        self.encoder = SkipConvNeXt(in_channels, variant, stochastic_depth_prob, skips, net, pool_grid, layer_scale,
                                    norm)
        self.heads = EstimationHeads(self.encoder.out_features, head_widths, yaw_range_deg, pitch_range_deg)

    def forward(self, x):
        return self.heads(self.encoder(x))


def estimation_loss(pred: torch.Tensor, target: torch.Tensor, lam: float = 1.0) -> tuple[torch.Tensor, dict[str, float]]:
    """The paper's L = L_pos + lambda L_dir over (N, 5) [x, y, z (m), yaw, pitch (deg)].

    L_pos = sqrt(mean_i |p_i - p~_i|^2) (metres); L_dir = mean_i (|yaw_i - yaw~_i| + |pitch_i - pitch~_i|)
    in radians, the yaw difference wrapped into [-180, 180) degrees first.
    """
    dp = pred[:, :3] - target[:, :3]
    l_pos = torch.sqrt((dp * dp).sum(dim=1).mean() + 1e-12)
    dyaw = torch.remainder(pred[:, 3] - target[:, 3] + 180.0, 360.0) - 180.0
    dpitch = pred[:, 4] - target[:, 4]
    l_dir = (dyaw.abs() + dpitch.abs()).mean() * (math.pi / 180.0)
    loss = l_pos + lam * l_dir
    return loss, {"loss_pos_m": float(l_pos.detach()), "loss_dir_rad": float(l_dir.detach())}
