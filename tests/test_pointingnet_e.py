"""PointingNet-E structure (the paper's reading in docs/models-estimation.md), its loss, and the baselines."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from pointdata.models import build_model  # noqa: E402
from pointdata.models.pointingnet_e import PointingNetE, estimation_loss  # noqa: E402


def test_encoder_is_eight_convnext_layers_with_i_to_i_plus_2_skips():
    m = PointingNetE(7, "micro", head_widths=(32, 16, 8), stochastic_depth_prob=0.0)
    assert len(m.encoder.layers) == 8  # stem, stage, down, stage, down, stage, down, stage
    assert m.encoder.layers[0][0].in_channels == 7  # the first convolution takes the recipe's channel count
    # one fusion per layer k = 2..7, taking cat(layer k output, layer k-2 output)
    widths = [16, 16, 32, 32, 64, 64, 128, 128]
    assert [f.in_channels for f in m.encoder.fuse] == [widths[k] + widths[k - 2] for k in range(2, 8)]
    # at init the fusions pass layer k through: the same encoder without skips gives the same output
    plain = PointingNetE(7, "micro", head_widths=(32, 16, 8), stochastic_depth_prob=0.0, skips=False)
    plain.load_state_dict({k: v for k, v in m.state_dict().items() if "fuse" not in k})
    m.eval(), plain.eval()
    x = torch.randn(2, 7, 64, 96)
    assert torch.allclose(m(x), plain(x), atol=1e-5)
    # ... and the skip pathway is live: changing a skip weight changes the output
    with torch.no_grad():
        m.encoder.fuse[5].weight[:, -5:] += torch.randn(128, 5, 1, 1)  # weights on layer 5's output in layer 7
    assert (m(x) - plain(x)).abs().max() > 1e-2


def test_heads_four_fc_layers_and_angle_ranges():
    m = build_model("pointingnet-e", {"variant": "micro", "head_widths": [32, 16, 8], "yaw_range_deg": [-125.0, 125.0],
                                      "pitch_range_deg": [-60.0, 80.0]}, in_channels=4, out_dim=5)
    for head in (m.heads.yaw, m.heads.pitch, m.heads.position):
        linears = [l for l in head.net if isinstance(l, torch.nn.Linear)]
        relus = [l for l in head.net if isinstance(l, torch.nn.ReLU)]
        assert len(linears) == 4 and len(relus) == 3
    with torch.no_grad():  # drive the angle heads to saturation both ways: outputs stay inside the ranges
        for sign in (1.0, -1.0):
            for h in (m.heads.yaw, m.heads.pitch):
                h.net[-1].bias.fill_(sign * 50)
            y = m(torch.randn(3, 4, 48, 64))
            assert y.shape == (3, 5)
            lo_y, lo_p = (125.0, 80.0) if sign > 0 else (-125.0, -60.0)
            assert torch.allclose(y[:, 3], torch.full((3,), lo_y)) and torch.allclose(y[:, 4], torch.full((3,), lo_p))
    # position is linear (no squashing, a fixed offset at 2.75 m ahead): a large bias comes straight through
    with torch.no_grad():
        m.heads.position.net[-1].bias.copy_(torch.tensor([7.0, -3.0, 2.0]))
        m.heads.position.net[-1].weight.zero_()
    assert torch.allclose(m(torch.randn(1, 4, 48, 64))[0, :3], torch.tensor([7.0 + 2.75, -3.0, 2.0]))  # + the offset


def test_position_standardised_from_the_train_side_and_kept_in_the_checkpoint():
    import numpy as np

    m = PointingNetE(3, "micro", head_widths=(8, 8, 8), stochastic_depth_prob=0.0)
    xyz = np.array([[1.0, 0.5, 0.1], [3.0, 1.5, 0.1], [2.0, 1.0, 0.1]])
    m.heads.fit_position(xyz, hflip=0.5)
    # x: mean 2, std sqrt(2/3); y under a 50 % mirror: mean 0, std sqrt(mean y^2); z constant: unit scale
    assert torch.allclose(m.heads.position_offset, torch.tensor([2.0, 0.0, 0.1]))
    assert torch.allclose(m.heads.position_scale, torch.tensor([math.sqrt(2 / 3), math.sqrt((0.25 + 2.25 + 1) / 3), 1.0]))
    with torch.no_grad():  # the head's output is in standard units: 1 on every axis = offset + one std, in metres
        m.heads.position.net[-1].weight.zero_()
        m.heads.position.net[-1].bias.fill_(1.0)
    assert torch.allclose(m(torch.randn(1, 3, 48, 64))[0, :3], m.heads.position_offset + m.heads.position_scale)
    again = PointingNetE(3, "micro", head_widths=(8, 8, 8), stochastic_depth_prob=0.0)
    again.load_state_dict(m.state_dict())  # the statistics are buffers: they travel in the checkpoint
    assert torch.equal(again.heads.position_scale, m.heads.position_scale)
    old = {k: v for k, v in m.state_dict().items() if not k.endswith("position_scale")}  # a checkpoint from before
    again.load_state_dict(old)
    assert torch.equal(again.heads.position_scale, torch.ones(3))


def test_angle_heads_start_at_the_training_mean():
    import numpy as np

    m = PointingNetE(3, "micro", head_widths=(8, 8, 8), stochastic_depth_prob=0.0)
    yaw, pitch = np.array([170.0, -170.0, 160.0]), np.array([10.0, 20.0, 36.0])
    m.heads.fit_angles(yaw, pitch, hflip=0.0)  # yaw's circular mean is near 180 (not the arithmetic 53.3): clipped in range
    for h in (m.heads.yaw, m.heads.pitch):
        with torch.no_grad():
            h.net[-1].weight.zero_()  # the output is the bias alone
    y = m(torch.randn(2, 3, 48, 64))
    assert torch.allclose(y[:, 4], torch.full((2,), 22.0), atol=1e-3)
    assert float(y[0, 3]) > 124.0  # the top of [-125, 125], where the mean 173 deg lies beyond
    for hflip, want in ((0.0, 40.0), (0.5, 0.0)):  # mirrored half the time, yaw's mean is 0 (pitch unchanged)
        m.heads.fit_angles(np.array([30.0, 40.0, 50.0]), pitch, hflip=hflip)
        with torch.no_grad():
            for h in (m.heads.yaw, m.heads.pitch):
                h.net[-1].weight.zero_()
        y = m(torch.randn(2, 3, 48, 64))
        assert torch.allclose(y[:, 3], torch.full((2,), want), atol=1e-3) and torch.allclose(y[:, 4], torch.full((2,), 22.0), atol=1e-3)


def test_pool_grid_keeps_where_the_features_are():
    m = PointingNetE(3, "micro", head_widths=(8, 8, 8), stochastic_depth_prob=0.0, pool_grid=(2, 3))
    assert m.encoder.out_features == 128 * 6 and m.heads.yaw.net[0].in_features == 128 * 6
    m.eval()
    x = torch.zeros(1, 3, 72, 96)
    x[..., 20:40, 5:20] = 1.0
    f, mirrored = m.encoder(x), m.encoder(x.flip(-1))
    # the grid cells follow the image: a mirrored input gives other features (the blob is in another cell)
    assert not torch.allclose(f, mirrored, atol=1e-3)
    assert PointingNetE(3, "micro", head_widths=(8, 8, 8)).encoder.out_features == 128  # the default: global pooling


def test_loss_is_rmse_position_plus_lambda_mae_angles_with_yaw_wrapped():
    t = torch.tensor([[1.0, 0.0, 0.0, 179.0, 10.0], [2.0, 0.0, 0.0, 0.0, 0.0]])
    p = torch.tensor([[1.3, 0.4, 0.0, -179.0, 12.0], [2.0, 0.0, 0.0, 0.0, -4.0]])  # yaw error 2 deg (wrapped), not 358
    loss, parts = estimation_loss(p, t, lam=2.0)
    pos = math.sqrt((0.5 ** 2 + 0.0) / 2)
    ang = math.radians(((2 + 2) + (0 + 4)) / 2)
    assert parts["loss_pos_m"] == pytest.approx(pos, rel=1e-5)
    assert parts["loss_dir_rad"] == pytest.approx(ang, rel=1e-5)
    assert float(loss) == pytest.approx(pos + 2.0 * ang, rel=1e-5)


@pytest.mark.parametrize("name,params", [("cnn-e", {"widths": [8, 8, 8, 8]}), ("vgg19-e", {"width": 16}),
                                         ("densenet-e", {"width": 8, "block_config": [1, 1, 1, 1]})])
def test_baselines_take_the_channels_and_give_five_values(name, params):
    m = build_model(name, {**params, "head_widths": [16, 8, 8]}, in_channels=3, out_dim=5)
    assert m(torch.randn(2, 3, 64, 96)).shape == (2, 5)
    from pointdata.models import ModelError

    with pytest.raises(ModelError, match="no pretrained backbone"):
        build_model(name, params, in_channels=3, out_dim=5, pretrained="hub")


def test_pretrained_convnext_weights_from_a_local_file(tmp_path):
    from torchvision.models import convnext_tiny

    from pointdata.models import ModelError

    with pytest.raises(ModelError, match="not found"):
        build_model("pointingnet-e", {}, in_channels=7, out_dim=5, pretrained=str(tmp_path / "absent.pth"))
    ref = convnext_tiny(weights=None)
    torch.save(ref.state_dict(), tmp_path / "convnext_tiny.pth")
    m = build_model("pointingnet-e", {"stochastic_depth": 0.0}, in_channels=7, out_dim=5,
                    pretrained=str(tmp_path / "convnext_tiny.pth"))
    w = m.encoder.layers[0][0].weight
    assert torch.equal(w[:, :3], ref.features[0][0].weight)  # RGB filters loaded
    assert torch.allclose(w[:, 3], ref.features[0][0].weight.mean(1))  # extra channels start as their mean
    assert torch.equal(m.encoder.layers[7][0].block[0].weight, ref.features[7][0].block[0].weight)


def test_report_row_names_the_input_only_for_a_recipe_run():
    """`pointdata report`: a trained run's row names its input channels; predictions made elsewhere (a
    baseline, `evaluate --predictions`) have no recipe and show "-", not the recipe default "C"."""
    from pointdata.tasks import get_task

    task = get_task("estimation")
    m = {"position_rmse_mm": None, "yaw_mae_deg": 10.0, "yaw_std_deg": 1.0, "pitch_mae_deg": 5.0, "pitch_std_deg": 0.5}
    assert task.table_row({"metrics": m, "recipe": None, "label": "skeleton"})["input"] == "-"
    assert task.table_row({"metrics": m, "recipe": {"task": {"inputs": "ID"}}})["input"] == "ID"
    assert task.table_row({"metrics": m, "recipe": {"task": {}}})["input"] == "C"
