"""Estimation models (set P): PointingNet-E and the Table 5 baselines, registered for recipes.

Every model outputs (N, 5): x_m, y_m, z_m, yaw_deg, pitch_deg (the task ``estimation``). The
encoders differ; the three heads (yaw, pitch, position: four FC layers each) and the loss are the
same, so Table 5 compares encoders and inputs. The baselines train from random init (the paper does
not say they were pretrained); PointingNet-E's ConvNeXt can start from torchvision weights. docs/models-estimation.md has our reading of the paper.
"""

from __future__ import annotations

from . import register

CONVNEXT_ARCH = {"tiny": "convnext_tiny", "small": "convnext_small", "base": "convnext_base"}


@register("pointingnet-e", task="estimation", family="estimation")
def pointingnet_e(*, in_channels: int = 7, out_dim: int = 5, variant: str = "tiny", head_widths: tuple = (512, 256, 128),
                  yaw_range_deg: tuple = (-125.0, 125.0), pitch_range_deg: tuple = (-90.0, 90.0),
                  stochastic_depth: float = 0.1, skips: bool = True, pretrained: str = "", pool_grid: tuple = (1, 1),
                  layer_scale: float = 1e-6, norm: str = "layer"):
    """PointingNet-E: ConvNeXt (tiny | small | base | micro) with i -> i+2 skips, three 4-FC heads; ``norm``
    "layer" (torchvision's) or "batch" (from scratch only)."""
    from .pointingnet_e import PointingNetE, block_settings, check_norm

    _out(out_dim)
    check_norm(norm, pretrained=bool(pretrained))  # before a weights file is read
    net = None
    if pretrained:
        from torchvision.models.convnext import ConvNeXt

        from . import ModelError
        from .backbones import load_pretrained

        if variant not in CONVNEXT_ARCH:
            raise ModelError(f"no torchvision weights for ConvNeXt variant {variant!r} (pretrained: "
                             f"{', '.join(CONVNEXT_ARCH)})", item="model.pretrained")
        net = ConvNeXt(block_settings(variant), stochastic_depth_prob=stochastic_depth, layer_scale=layer_scale)
        load_pretrained(net, CONVNEXT_ARCH[variant], pretrained, skip_prefixes=("classifier.",))
    return PointingNetE(in_channels, variant, head_widths=head_widths, yaw_range_deg=yaw_range_deg,
                        pitch_range_deg=pitch_range_deg, stochastic_depth_prob=stochastic_depth, skips=skips, net=net,
                        pool_grid=pool_grid, layer_scale=layer_scale, norm=norm)


@register("cnn-e", task="estimation", family="estimation")
def cnn_e(*, in_channels: int = 3, out_dim: int = 5, widths: tuple = (32, 64, 128, 256),
          head_widths: tuple = (512, 256, 128), yaw_range_deg: tuple = (-125.0, 125.0),
          pitch_range_deg: tuple = (-90.0, 90.0)):
    """Table 5 "CNN": four conv-BN-ReLU-pool layers + the three heads."""
    from .regressors import SimpleCNN

    _out(out_dim)
    return SimpleCNN(in_channels, widths, head_widths=head_widths, yaw_range_deg=yaw_range_deg,
                     pitch_range_deg=pitch_range_deg)


@register("vgg19-e", task="estimation", family="estimation")
def vgg19_e(*, in_channels: int = 3, out_dim: int = 5, width: int = 1, batch_norm: bool = True,
            head_widths: tuple = (512, 256, 128), yaw_range_deg: tuple = (-125.0, 125.0),
            pitch_range_deg: tuple = (-90.0, 90.0)):
    """Table 5 "VGG-19": torchvision VGG-19 features (widths / ``width``) + the three heads."""
    from .regressors import VGG19Regressor

    _out(out_dim)
    return VGG19Regressor(in_channels, width, batch_norm, head_widths=head_widths, yaw_range_deg=yaw_range_deg,
                          pitch_range_deg=pitch_range_deg)


@register("densenet-e", task="estimation", family="estimation")
def densenet_e(*, in_channels: int = 3, out_dim: int = 5, width: int = 1, block_config: tuple = (6, 12, 24, 16),
               head_widths: tuple = (512, 256, 128), yaw_range_deg: tuple = (-125.0, 125.0),
               pitch_range_deg: tuple = (-90.0, 90.0)):
    """Table 5 "DenseNet": torchvision DenseNet (121 by default; widths / ``width``) + the three heads."""
    from .regressors import DenseNetRegressor

    _out(out_dim)
    return DenseNetRegressor(in_channels, width, block_config, head_widths=head_widths, yaw_range_deg=yaw_range_deg,
                             pitch_range_deg=pitch_range_deg)


def _out(out_dim: int) -> None:
    if out_dim != 5:
        from . import ModelError

        raise ModelError(f"estimation models output 5 values (x, y, z, yaw, pitch), the task asked {out_dim}")
