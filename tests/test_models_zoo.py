"""The model registry: every model builds and has the right output; PointingNet-S's structure; local pretrained weights."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from pointdata.models import ModelError, build_model, models  # noqa: E402

SMALL = {  # recipe params that keep every model small enough for a unit test
    "pointingnet-s": dict(encoder="tiny:8", branch_channels=8, decoder_channels=[8, 8, 8, 8], decoder_convs=2),
    "autoencoder": dict(width=4, depth=3), "unet": dict(width=4, depth=3), "unetpp": dict(width=4, depth=3),
    "fpn": dict(encoder="tiny:8", pyramid=8, seg=8), "deeplabv3plus": dict(encoder="tiny:8", aspp=8, low=4),
    "fcn": dict(encoder="tiny:8", head=8), "pointing-cnn": dict(widths=[4, 4, 8, 8], fc=[16, 16, 8, 8, 8, 8, 8]),
    "resnet18": {}, "googlenet": {}, "vgg19": {},
}


def test_every_registered_model_builds_and_outputs_what_its_task_needs():
    assert set(SMALL) <= set(models()), set(models()) - set(SMALL)
    x = torch.randn(2, 3, 40, 56)
    for name, spec in models().items():
        if name not in SMALL:
            continue  # models other issues registered test themselves
        m = build_model(name, SMALL[name]).eval()
        with torch.no_grad():
            y = m(x if name != "vgg19" else torch.randn(1, 3, 32, 32))
        if spec.task == "segmentation":
            assert tuple(y.shape) == (2, 1, 40, 56), name
        else:
            assert tuple(y.shape) in ((2, 1), (1, 1)), name


def test_pointingnet_s_has_the_papers_structure():
    m = build_model("pointingnet-s", {"encoder": "tiny:8", "branch_channels": 8, "decoder_channels": [8, 8, 8, 8]})
    convs = [b[0] for b in m.branches]
    assert [c.kernel_size for c in convs] == [(11, 1), (1, 11), (3, 3), (3, 3)]
    assert [c.dilation for c in convs] == [(1, 1), (1, 1), (2, 2), (3, 3)]
    assert sum(isinstance(mod, torch.nn.Conv2d) for mod in m.decoder.modules()) == 48  # "a decoder of 48 conv layers"
    wrn = build_model("pointingnet-s", {"decoder_channels": [8, 8, 8, 8], "branch_channels": 8, "decoder_convs": 2})
    assert type(wrn.encoder).__name__ == "ResNetEncoder" and wrn.encoder.channels[-1] == 2048  # WideResNet-101-2
    assert sum(p.numel() for p in wrn.encoder.parameters()) > 120e6


def test_pointingnet_s_output_stride_dilates_the_last_encoder_stages():
    x = torch.randn(1, 3, 64, 96)
    base = dict(SMALL["pointingnet-s"])
    m = build_model("pointingnet-s", base | {"output_stride": 8}).eval()
    with torch.no_grad():
        sizes = [tuple(f.shape[-2:]) for f in m.encoder(x)]
        assert sizes == [(32, 48), (16, 24), (8, 12), (8, 12), (8, 12)]  # strides 2, 4, 8, 8, 8
        assert tuple(m(x).shape) == (1, 1, 64, 96)
    assert [s.c1.dilation for s in m.encoder.stages] == [(1, 1), (1, 1), (1, 1), (2, 2), (4, 4)]
    m16 = build_model("pointingnet-s", base | {"output_stride": 16})
    assert [s.c1.stride for s in m16.encoder.stages][-2:] == [(2, 2), (1, 1)]
    wrn = build_model("pointingnet-s", {"decoder_channels": [8, 8, 8, 8], "branch_channels": 8, "decoder_convs": 2,
                                        "encoder": "resnet50", "output_stride": 8})
    with torch.no_grad():
        assert tuple(wrn.encoder(torch.randn(1, 3, 64, 64))[-1].shape[-2:]) == (8, 8)  # torchvision's dilation
    with pytest.raises(ModelError, match=r"\[model\.params\.output_stride\]: output_stride is 8, 16 or 32, not 4"):
        build_model("pointingnet-s", base | {"output_stride": 4})
    with pytest.raises(ModelError, match=r"output_stride 32 only"):
        build_model("pointingnet-s", base | {"encoder": "densenet121", "output_stride": 16})


def test_pretrained_weights_load_from_a_local_file_only(tmp_path, monkeypatch):
    import torchvision

    ref = torchvision.models.resnet18(weights=None)
    f = tmp_path / "resnet18-local.pth"
    torch.save(ref.state_dict(), f)
    m = build_model("resnet18", {}, pretrained=str(f))
    assert torch.equal(m.conv1.weight, ref.conv1.weight) and torch.equal(m.layer4[1].conv2.weight, ref.layer4[1].conv2.weight)
    assert m.fc.out_features == 1  # the classifier head is the task's, not ImageNet's
    fpn = build_model("fpn", {"encoder": "resnet18", "pyramid": 8, "seg": 8}, pretrained=str(f))
    assert torch.equal(fpn.encoder.layers[0][0].conv1.weight, ref.layer1[0].conv1.weight)
    with pytest.raises(ModelError, match=r"nowhere\.pth \[model\.pretrained\]: pretrained weights file not found"):
        build_model("resnet18", {}, pretrained=str(tmp_path / "nowhere.pth"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch-home"))
    with pytest.raises(ModelError, match=r"hub/checkpoints/resnet18-f37072fd\.pth.*not in the torch hub cache"):
        build_model("resnet18", {}, pretrained="hub")
    bad = tmp_path / "vgg.pth"
    torch.save({"features.0.weight": torch.zeros(3)}, bad)
    with pytest.raises(ModelError, match="do not fit resnet18"):
        build_model("resnet18", {}, pretrained=str(bad))


def test_every_recipe_in_the_repository_loads():
    from tests.models_helpers import RECIPES

    from pointdata.train import load_recipe

    names = sorted(p.stem for p in RECIPES.glob("*.toml"))
    assert {"s-pointingnet", "h-cnn-seg", "h-cnn-noseg", "smoke-s-pointingnet", "smoke-h-cnn-seg"} <= set(names)
    for n in names:
        r = load_recipe(RECIPES / f"{n}.toml")
        assert r.name == n
        if not n.startswith("smoke-"):
            assert (r.input.height, r.input.width) in ((288, 384), (128, 128)), n  # paper size (crops: 128x128)


def test_recognition_cnn_keeps_the_signal_through_its_8_fc_layers():
    """At init the 8 ReLU FC layers neither vanish nor explode (torch's default Linear init shrank the
    activations ~3x a layer: the network output a constant and trained to the majority class)."""
    torch.manual_seed(0)
    m = build_model("pointing-cnn", {"widths": [8, 16, 16, 32], "pool": 2, "fc": [64, 64, 32, 32, 16, 16, 8], "dropout": 0.0})
    h = m.features(torch.randn(32, 3, 48, 64))
    stds = []
    for layer in list(m.classifier)[:-1]:
        h = layer(h)
        if isinstance(layer, torch.nn.ReLU):
            stds.append(float(h.std()))
    assert len(stds) == 7 and min(stds) > 0.2 and max(stds) < 5, stds
    with pytest.raises(ValueError, match="pool_mode"):
        build_model("pointing-cnn", {"pool_mode": "median"})


def test_recognition_cnn_fc_norm_batch_keeps_the_outputs_apart_when_the_features_nearly_agree():
    """fc_norm = "batch": still 8 linear layers, a BatchNorm1d after each of the 7 hidden ones; features that
    differ little between images (the whole-image CNN's collapse to a constant) still give distinct logits."""
    params = {"widths": [8, 16, 16, 32], "pool": 2, "fc": [64, 64, 32, 32, 16, 16, 8], "dropout": 0.0}
    torch.manual_seed(0)
    plain = build_model("pointing-cnn", params)
    torch.manual_seed(0)
    normed = build_model("pointing-cnn", {**params, "fc_norm": "batch"})
    kinds = [type(x).__name__ for x in normed.classifier]
    assert kinds.count("Linear") == 8 and kinds.count("BatchNorm1d") == 7
    assert sum(p.numel() for p in normed.parameters()) > sum(p.numel() for p in plain.parameters())
    f = 1.0 + 1e-3 * torch.randn(16, 128)  # nearly the same features for 16 images
    spread = {k: float(m.classifier(f).std() / m.classifier(torch.ones(16, 128)).abs().mean().clamp_min(1e-6))
              for k, m in (("plain", plain), ("batch", normed))}
    assert spread["batch"] > 100 * spread["plain"], spread
    assert normed(torch.randn(4, 3, 48, 64)).shape == (4, 1)
    with pytest.raises(ValueError, match="fc_norm"):
        build_model("pointing-cnn", {"fc_norm": "layer"})


def test_segmentation_heads_start_at_the_arm_prior_and_dice_scores_overlap():
    from pointdata.models.segmentation import ARM_PRIOR
    from pointdata.tasks.segmentation import soft_dice_loss

    m = build_model("unet", {"width": 4, "depth": 2}).eval()
    with torch.no_grad():
        p = torch.sigmoid(m(torch.randn(2, 3, 32, 32)))
    assert abs(float(p.mean()) - ARM_PRIOR) < 0.01  # not 0.5 everywhere
    t = torch.zeros(2, 1, 8, 8)
    t[0, 0, 2:5, 2:5] = 1  # image 0 has an arm, image 1 none
    big = 20.0
    perfect = (2 * t - 1) * big
    assert float(soft_dice_loss(perfect, t)) < 1e-6
    assert float(soft_dice_loss(-perfect, t)) > 0.9  # everything wrong
    empty_fp = perfect.clone()
    empty_fp[1, 0, 0, 0] = big  # one false pixel on the image without an arm costs as much as missing half an arm
    assert float(soft_dice_loss(empty_fp, t)) == pytest.approx(0.25, abs=1e-3)


def test_pointingnet_e_norm_batch_replaces_every_layernorm_of_the_encoder(tmp_path):
    import torch
    from torchvision.models.convnext import LayerNorm2d

    base = {"variant": "micro", "head_widths": [8, 8, 8]}
    ln = build_model("pointingnet-e", base, in_channels=7, out_dim=5)
    bn = build_model("pointingnet-e", base | {"norm": "batch"}, in_channels=7, out_dim=5)
    kinds = lambda m: [type(x) for x in m.encoder.modules() if isinstance(x, (LayerNorm2d, torch.nn.BatchNorm2d))]
    # stem, three downsampling layers, the pooled features: 5 norms, LayerNorm2d by default, BatchNorm2d with "batch"
    assert kinds(ln) == [LayerNorm2d] * 5 and kinds(bn) == [torch.nn.BatchNorm2d] * 5
    assert bn.eval()(torch.rand(2, 7, 72, 96)).shape == (2, 5)
    with pytest.raises(ModelError, match=r"\[model\.params\.norm\]: norm is one of layer, batch, not 'group'"):
        build_model("pointingnet-e", base | {"norm": "group"}, in_channels=7, out_dim=5)
    with pytest.raises(ModelError, match=r"\[model\.params\.norm\]: .*pretrained ConvNeXt weights hold LayerNorms"):
        build_model("pointingnet-e", {"variant": "tiny", "norm": "batch"}, out_dim=5, pretrained=str(tmp_path / "w.pth"))
