"""Encoders shared by the model families, and loading pretrained weights from local files only.

``encoder(name, in_channels, pretrained)`` gives a module whose ``forward(x)`` returns the feature
maps at strides 2, 4, 8, 16, 32 (a list of 5 tensors) and whose ``channels`` lists their widths.
Names: torchvision's ``resnet18/34/50/101/152``, ``wide_resnet50_2``, ``wide_resnet101_2``,
``densenet121/161/169/201``, and ``tiny`` (a small residual encoder for smoke recipes and tests;
``tiny:16`` sets its base width).

Pretrained weights are never downloaded: ``pretrained = "path/to/file.pth"`` loads a torchvision
state dict from that file; ``pretrained = "hub"`` loads it from the torch hub cache
(``$TORCH_HOME/hub/checkpoints/<torchvision file name>``) when it is there. An absent file is a
:class:`~pointdata.models.ModelError` naming the path.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from . import ModelError

TORCHVISION_WEIGHTS = {  # model name -> torchvision weights enum entry (its url names the cached file)
    "resnet18": "ResNet18_Weights.IMAGENET1K_V1", "resnet34": "ResNet34_Weights.IMAGENET1K_V1",
    "resnet50": "ResNet50_Weights.IMAGENET1K_V1", "resnet101": "ResNet101_Weights.IMAGENET1K_V1",
    "resnet152": "ResNet152_Weights.IMAGENET1K_V1",
    "wide_resnet50_2": "Wide_ResNet50_2_Weights.IMAGENET1K_V1", "wide_resnet101_2": "Wide_ResNet101_2_Weights.IMAGENET1K_V1",
    "densenet121": "DenseNet121_Weights.IMAGENET1K_V1", "densenet161": "DenseNet161_Weights.IMAGENET1K_V1",
    "densenet169": "DenseNet169_Weights.IMAGENET1K_V1", "densenet201": "DenseNet201_Weights.IMAGENET1K_V1",
    "vgg19": "VGG19_Weights.IMAGENET1K_V1", "vgg19_bn": "VGG19_BN_Weights.IMAGENET1K_V1",
    "googlenet": "GoogLeNet_Weights.IMAGENET1K_V1",
    "convnext_tiny": "ConvNeXt_Tiny_Weights.IMAGENET1K_V1", "convnext_small": "ConvNeXt_Small_Weights.IMAGENET1K_V1",
    "convnext_base": "ConvNeXt_Base_Weights.IMAGENET1K_V1",
}


def weights_file(arch: str, pretrained: str) -> Path | None:
    """The local file ``pretrained`` names for ``arch`` ("" -> None). No network access."""
    if not pretrained:
        return None
    if pretrained == "hub":
        if arch not in TORCHVISION_WEIGHTS:
            raise ModelError(f"no torchvision weights known for {arch!r}; give a file path", item="model.pretrained")
        import torchvision

        url = torchvision.models.get_weight(TORCHVISION_WEIGHTS[arch]).url
        path = Path(torch.hub.get_dir()) / "checkpoints" / url.rsplit("/", 1)[-1]
        if not path.is_file():
            raise ModelError(f"pretrained weights for {arch} are not in the torch hub cache (nothing is downloaded; "
                             f"put the file there or give its path)", path=path, item="model.pretrained")
        return path
    path = Path(pretrained).expanduser()
    if not path.is_file():
        raise ModelError("pretrained weights file not found (nothing is downloaded at run time)", path=path,
                         item="model.pretrained")
    return path


def load_pretrained(module: nn.Module, arch: str, pretrained: str, *, skip_prefixes: tuple[str, ...] = ()) -> int:
    """Load a torchvision state dict (``torch.load(weights_only=True)``) into ``module``.

    Tensors whose name starts with one of ``skip_prefixes`` (a classifier head of another size) or whose
    shape differs (a first conv with other channels) are left at their init. Returns how many tensors
    were loaded; a file that matches almost nothing is an error (weights of another architecture).
    """
    path = weights_file(arch, pretrained)
    if path is None:
        return 0
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - torch raises many types for bad files
        raise ModelError(f"cannot read weights ({type(err).__name__}: {err})", path=path, item="model.pretrained") from err
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    own = module.state_dict()
    take = {k: v for k, v in state.items()
            if k in own and not k.startswith(skip_prefixes) and tuple(v.shape) == tuple(own[k].shape)}
    wanted = [k for k in own if not k.startswith(skip_prefixes)]
    if len(take) < 0.9 * len(wanted):
        raise ModelError(f"weights do not fit {arch} ({len(take)} of {len(wanted)} tensors match)", path=path,
                         item="model.pretrained")
    module.load_state_dict(take, strict=False)
    return len(take)


def adapt_first_conv(conv: nn.Conv2d, in_channels: int) -> nn.Conv2d:
    """A copy of ``conv`` taking ``in_channels``; existing input channels keep their weights, new ones get
    their mean (so a pretrained RGB stem still sees RGB the same way)."""
    if conv.in_channels == in_channels:
        return conv
    new = nn.Conv2d(in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding, conv.dilation,
                    conv.groups, conv.bias is not None)
    with torch.no_grad():
        k = min(in_channels, conv.in_channels)
        new.weight[:, :k] = conv.weight[:, :k]
        if in_channels > k:
            new.weight[:, k:] = conv.weight.mean(1, keepdim=True)
        if conv.bias is not None:
            new.bias.copy_(conv.bias)
    return new


class _Block(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int, dilation: int = 1):
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, dilation, dilation, bias=False)
        self.b1 = nn.BatchNorm2d(cout)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, dilation, dilation, bias=False)
        self.b2 = nn.BatchNorm2d(cout)
        self.skip = (nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
                     if stride != 1 or cin != cout else nn.Identity())

    def forward(self, x):
        return F.relu(self.b2(self.c2(F.relu(self.b1(self.c1(x))))) + self.skip(x))


class TinyEncoder(nn.Module):
    """Five residual stages, each halving the resolution: widths w, 2w, 4w, 8w, 8w.

    ``output_stride`` 16 or 8: the last one or two stages keep the resolution and dilate their convolutions
    instead (rate 2, then 4), as torchvision's ``replace_stride_with_dilation`` does for the ResNets."""

    def __init__(self, in_channels: int = 3, width: int = 16, output_stride: int = 32):
        super().__init__()
        self.channels = [width, 2 * width, 4 * width, 8 * width, 8 * width]
        cins = [in_channels] + self.channels[:-1]
        n_dil = dilated_stages(output_stride)
        strides = [2] * (5 - n_dil) + [1] * n_dil
        dils = [1] * (5 - n_dil) + [2 ** (k + 1) for k in range(n_dil)]
        self.stages = nn.ModuleList(_Block(a, b, st, d) for a, b, st, d in zip(cins, self.channels, strides, dils))

    def forward(self, x):
        out = []
        for s in self.stages:
            x = s(x)
            out.append(x)
        return out


def dilated_stages(output_stride: int) -> int:
    """How many of the last stages dilate instead of striding for ``output_stride`` (32: none, 16: one, 8: two)."""
    if output_stride not in (8, 16, 32):
        raise ModelError(f"output_stride is 8, 16 or 32, not {output_stride!r}", item="model.params.output_stride")
    return {32: 0, 16: 1, 8: 2}[output_stride]


class ResNetEncoder(nn.Module):
    def __init__(self, arch: str, in_channels: int, pretrained: str, output_stride: int = 32):
        super().__init__()
        import torchvision

        n_dil = dilated_stages(output_stride)
        if n_dil and arch in ("resnet18", "resnet34"):
            raise ModelError(f"{arch} (basic blocks) cannot dilate; output_stride 32 only", item="model.params.output_stride")
        dil = [False, False, False][: 3 - n_dil] + [True] * n_dil
        net = getattr(torchvision.models, arch)(weights=None, replace_stride_with_dilation=dil)
        load_pretrained(net, arch, pretrained, skip_prefixes=("fc.",))
        net.conv1 = adapt_first_conv(net.conv1, in_channels)
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu)
        self.pool = net.maxpool
        self.layers = nn.ModuleList([net.layer1, net.layer2, net.layer3, net.layer4])
        w = [m.conv3.out_channels if hasattr(m, "conv3") else m.conv2.out_channels for m in (l[-1] for l in self.layers)]
        self.channels = [64, *w]

    def forward(self, x):
        x = self.stem(x)
        out = [x]
        x = self.pool(x)
        for layer in self.layers:
            x = layer(x)
            out.append(x)
        return out


class DenseNetEncoder(nn.Module):
    def __init__(self, arch: str, in_channels: int, pretrained: str):
        super().__init__()
        import torchvision

        net = getattr(torchvision.models, arch)(weights=None)
        load_pretrained(net, arch, pretrained, skip_prefixes=("classifier.",))
        f = net.features
        f.conv0 = adapt_first_conv(f.conv0, in_channels)
        self.stem = nn.Sequential(f.conv0, f.norm0, f.relu0)
        self.pool = f.pool0
        self.blocks = nn.ModuleList([f.denseblock1, f.denseblock2, f.denseblock3, f.denseblock4])
        self.transitions = nn.ModuleList([f.transition1, f.transition2, f.transition3])
        self.norm = f.norm5
        chans = [f.conv0.out_channels]
        c = f.conv0.out_channels
        for i, b in enumerate(self.blocks):
            layers = list(b.children())
            c = c + len(layers) * layers[0].conv2.out_channels
            chans.append(c)
            if i < 3:
                c = self.transitions[i].conv.out_channels
        self.channels = chans

    def forward(self, x):
        x = self.stem(x)
        out = [x]
        x = self.pool(x)
        for i, b in enumerate(self.blocks):
            x = b(x)
            if i == 3:
                x = F.relu(self.norm(x))
            out.append(x)
            if i < 3:
                x = self.transitions[i](x)
        return out


def encoder(name: str, in_channels: int = 3, pretrained: str = "", output_stride: int = 32) -> nn.Module:
    """``output_stride`` < 32 dilates the last stages (tiny and the bottleneck ResNets; DeepLab's reading)."""
    if name == "tiny" or name.startswith("tiny:"):
        if pretrained:
            raise ModelError("the tiny encoder has no pretrained weights", item="model.pretrained")
        width = int(name.split(":", 1)[1]) if ":" in name else 16
        return TinyEncoder(in_channels, width, output_stride)
    if name.startswith(("resnet", "wide_resnet")):
        return ResNetEncoder(name, in_channels, pretrained, output_stride)
    if name.startswith("densenet"):
        if output_stride != 32:
            raise ModelError(f"encoder {name!r} has output_stride 32 only", item="model.params.output_stride")
        return DenseNetEncoder(name, in_channels, pretrained)
    raise ModelError(f"unknown encoder {name!r} (tiny, resnet18..152, wide_resnet50_2, wide_resnet101_2, "
                     "densenet121..201)", item="model.params.encoder")
