"""Recognition models (set H): the paper's CNN (4 conv + 8 FC) and the ResNet-18 / VGG-19 / GoogLeNet baselines.

All output one logit (``out_dim``); the sigmoid of the paper is applied by the task (BCE-with-logits in
training, ``p_pointing = sigmoid(logit)`` in prediction), which is the same function, computed stably.
"""

from __future__ import annotations

import torch.nn as nn

from . import register
from .backbones import adapt_first_conv, load_pretrained


class PointingCNN(nn.Module):
    """4 x (3x3 conv, BN, ReLU, 2x2 max-pool) -> adaptive (avg or max) pool to pool x pool -> flatten -> 8 FC layers."""

    def __init__(self, in_channels=3, out_dim=1, widths=(32, 64, 128, 256), pool=4, fc=(512, 256, 128, 64, 32, 16, 8),
                 dropout=0.2, pool_mode="avg", fc_norm="none"):
        super().__init__()
        if len(widths) != 4 or len(fc) != 7:
            raise ValueError("the paper's CNN has 4 conv layers (widths) and 8 FC layers (7 hidden widths + output)")
        layers, c = [], in_channels
        for w in widths:
            layers += [nn.Conv2d(c, w, 3, padding=1, bias=False), nn.BatchNorm2d(w), nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            c = w
        if pool_mode not in ("avg", "max"):
            raise ValueError("pool_mode is 'avg' or 'max'")
        # "max": the strongest response per cell, whatever its size (a small arm in a whole image is not averaged away)
        head = nn.AdaptiveAvgPool2d(pool) if pool_mode == "avg" else nn.AdaptiveMaxPool2d(pool)
        self.features = nn.Sequential(*layers, head, nn.Flatten())
        if fc_norm not in ("none", "batch"):
            raise ValueError("fc_norm is 'none' or 'batch'")
        # "batch": BatchNorm1d after each hidden FC layer (before its ReLU). It keeps every unit's spread over the
        # batch at 1, so the stack cannot settle on a constant output while the gesture's signal is still weak
        fcs, n = [], c * pool * pool
        for i, w in enumerate(fc):
            norm = [nn.BatchNorm1d(w)] if fc_norm == "batch" else []
            fcs += [nn.Linear(n, w, bias=not norm), *norm, nn.ReLU(inplace=True)]
            fcs += [nn.Dropout(dropout)] if i < 2 and dropout else []
            n = w
        fcs.append(nn.Linear(n, out_dim))
        self.classifier = nn.Sequential(*fcs)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """He (Kaiming) initialisation for the ReLU layers, as torchvision's ResNets / VGG do.

        torch's default ``nn.Linear`` init (uniform, a = sqrt(5)) shrinks the signal's variance about
        threefold per ReLU layer; through the 8 FC layers that is ~1/6000 and the network outputs a constant
        (training loss stays at ln 2, every sample predicted as the majority class). He init keeps the
        variance through the stack."""
        for mod in self.modules():
            if isinstance(mod, nn.Conv2d):
                nn.init.kaiming_normal_(mod.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(mod, nn.Linear):
                nn.init.kaiming_normal_(mod.weight, mode="fan_in", nonlinearity="relu")
                if mod.bias is not None:
                    nn.init.zeros_(mod.bias)
        last = self.classifier[-1]
        nn.init.normal_(last.weight, std=0.01)  # the logit starts near 0 (p = 0.5) for every input
        nn.init.zeros_(last.bias)

    def forward(self, x):
        return self.classifier(self.features(x))


@register("pointing-cnn", task="recognition", family="recognition")
def pointing_cnn(*, in_channels: int = 3, out_dim: int = 1, widths: tuple = (32, 64, 128, 256), pool: int = 4,
                 fc: tuple = (512, 256, 128, 64, 32, 16, 8), dropout: float = 0.2, pool_mode: str = "avg",
                 fc_norm: str = "none"):
    """The paper's recognition CNN: 4 convolutional layers, 8 fully connected layers, sigmoid output."""
    return PointingCNN(in_channels, out_dim, tuple(widths), pool, tuple(fc), dropout, pool_mode, fc_norm)


@register("resnet18", task="recognition", family="recognition")
def resnet18(*, in_channels: int = 3, out_dim: int = 1, pretrained: str = ""):
    """torchvision ResNet-18 with a 1-logit head."""
    import torchvision

    net = torchvision.models.resnet18(weights=None)
    load_pretrained(net, "resnet18", pretrained, skip_prefixes=("fc.",))
    net.conv1 = adapt_first_conv(net.conv1, in_channels)
    net.fc = nn.Linear(net.fc.in_features, out_dim)
    return net


@register("vgg19", task="recognition", family="recognition")
def vgg19(*, in_channels: int = 3, out_dim: int = 1, batch_norm: bool = False, pretrained: str = ""):
    """torchvision VGG-19 (optionally with batch norm) with a 1-logit head."""
    import torchvision

    arch = "vgg19_bn" if batch_norm else "vgg19"
    net = getattr(torchvision.models, arch)(weights=None)
    load_pretrained(net, arch, pretrained, skip_prefixes=("classifier.6.",))
    net.features[0] = adapt_first_conv(net.features[0], in_channels)
    net.classifier[6] = nn.Linear(net.classifier[6].in_features, out_dim)
    return net


@register("googlenet", task="recognition", family="recognition")
def googlenet(*, in_channels: int = 3, out_dim: int = 1, pretrained: str = ""):
    """torchvision GoogLeNet (no auxiliary heads) with a 1-logit head."""
    import torchvision

    net = torchvision.models.googlenet(weights=None, aux_logits=False, init_weights=True, transform_input=False)
    load_pretrained(net, "googlenet", pretrained, skip_prefixes=("fc.", "aux1.", "aux2."))
    net.conv1.conv = adapt_first_conv(net.conv1.conv, in_channels)
    net.fc = nn.Linear(net.fc.in_features, out_dim)
    return net
