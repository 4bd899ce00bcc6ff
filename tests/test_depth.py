"""pointdata depth: providers (truth, midas through a local hub repo, depth-anything through a local
transformers folder), storage in the dataset, skip/force, bad input."""

from __future__ import annotations

import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.dataset import DatasetInfo, read_samples
from pointdata.depth import read_depth, render_depth_rgb
from tests.factories import make_dataset

runner = CliRunner()


def _truth_depth(session_dir: Path, frames: int, size=(480, 640), bad: dict | None = None) -> None:
    """Rendered depth as the synth writes it: SESSION/truth/depth/{frame:06d}.png, uint16 mm."""
    d = session_dir / "truth" / "depth"
    d.mkdir(parents=True, exist_ok=True)
    for i in range(frames):
        h, w = (bad or {}).get(i, size)
        yy, xx = np.mgrid[0:h, 0:w]
        z = (1000 + 3 * xx + 7 * i).astype(np.uint16)  # mm, varies across the image and with the frame
        z[:5, :5] = 0  # no depth there
        cv2.imwrite(str(d / f"{i:06d}.png"), z)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("depth")
    return make_dataset(root, {"s1": {"participant": "P01", "seconds": 0.2}, "s2": {"participant": "P02", "seed": 1,
                                                                                    "seconds": 0.2}})


def _copy(ds: Path, tmp_path: Path) -> Path:
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(ds, out)
    return out


def test_truth_depth_stored_resized_and_skipped(ds, tmp_path):
    root = _copy(ds, tmp_path)
    info = DatasetInfo.load(root)
    for s in ("s1", "s2"):
        _truth_depth(Path(info.sessions[s]["directory"]), 6)
    r = runner.invoke(app, ["depth", str(root), "--provider", "truth"])
    assert r.exit_code == 0, r.output
    samples = read_samples(root)
    assert samples["depth"].notna().all()
    row = samples.iloc[1]
    d = read_depth(root, row["depth"], shape=(int(row["height"]), int(row["width"])))
    assert d.dtype == np.uint16 and d.shape == (288, 384)
    # nearest resize of 640x480 -> 384x288: stored value at (v, u) is the source pixel floor((u + 0.5) * 640/384)
    src_u = int(np.floor((200 + 0.5) * 640 / 384))
    assert d[100, 200] == 1000 + 3 * src_u + 7 * int(row["frame_index"])
    assert d[0, 0] == 0  # "no depth" survives
    meta = DatasetInfo.load(root).depth
    assert meta["provider"] == "truth" and meta["encoding"] == "metric_mm" and meta["samples"] == len(samples)
    # D: near = bright; pixels without depth black
    rgb = render_depth_rgb(d, meta["encoding"])
    assert rgb.shape == (288, 384, 3) and (rgb[0, 0] == 0).all()
    assert rgb[150, 10].sum() > rgb[150, 370].sum()  # left is nearer (z grows with u)
    # re-running skips everything; --force recomputes
    before = (root / row["depth"]).stat().st_mtime_ns
    r = runner.invoke(app, ["depth", str(root), "--provider", "truth"])
    assert "0 computed, 12 already done" in r.output
    assert (root / row["depth"]).stat().st_mtime_ns == before
    r = runner.invoke(app, ["depth", str(root), "--provider", "truth", "--force"])
    assert "12 computed" in r.output, r.output


def test_truth_depth_bad_input_names_the_file(ds, tmp_path):
    root = _copy(ds, tmp_path)
    info = DatasetInfo.load(root)
    s1 = Path(info.sessions["s1"]["directory"])
    _truth_depth(Path(info.sessions["s2"]["directory"]), 6)
    _truth_depth(s1, 6, bad={3: (240, 320)})
    r = runner.invoke(app, ["depth", str(root), "--provider", "truth"])
    assert r.exit_code == 1
    assert "000003.png" in r.output and "320x240" in r.output and "640x480" in r.output
    assert "depth" not in read_samples(root) or read_samples(root)["depth"].isna().all()  # nothing half-written
    assert not (root / "depth").exists() and not list(root.glob(".staging-depth-*"))
    (s1 / "truth" / "depth" / "000004.png").unlink()
    r = runner.invoke(app, ["depth", str(root), "--provider", "truth"])
    assert r.exit_code == 1 and "000004.png" in r.output and "missing" in r.output


def _tiny_midas_repo(tmp_path: Path) -> tuple[Path, Path]:
    """A local hub repository (hubconf.py) whose MiDaS_small is a 1x1 conv, and its weights file."""
    import torch

    repo = tmp_path / "MiDaS"
    repo.mkdir()
    (repo / "hubconf.py").write_text(textwrap.dedent('''
        dependencies = ["torch"]
        import torch

        class Tiny(torch.nn.Module):
            def __init__(self):
                super().__init__()
                self.conv = torch.nn.Conv2d(3, 1, 1)
            def forward(self, x):
                return self.conv(x)[:, 0]   # (N, H, W) like MiDaS

        def MiDaS_small(pretrained=True, **kwargs):
            assert not pretrained, "pointdata must not ask for a download"
            return Tiny()
    '''))
    w = {"conv.weight": torch.tensor([[[[1.0]], [[0.0]], [[0.0]]]]), "conv.bias": torch.zeros(1)}  # depth := red
    torch.save(w, repo / "weights.pt")
    return repo, repo / "weights.pt"


def test_midas_provider_loads_local_repo_and_weights(ds, tmp_path):
    root = _copy(ds, tmp_path)
    repo, weights = _tiny_midas_repo(tmp_path)
    r = runner.invoke(app, ["depth", str(root), "--provider", "midas", "--repo", str(repo), "--weights", str(weights),
                            "--where", "session == 's1'"])
    assert r.exit_code == 0, r.output
    samples = read_samples(root)
    assert samples.loc[samples.session == "s1", "depth"].notna().all()
    assert samples.loc[samples.session == "s2", "depth"].isna().all()
    row = samples[samples.session == "s1"].iloc[0]
    d = read_depth(root, row["depth"]).astype(float)
    red = cv2.imread(str(root / row["image"]))[:, :, 2].astype(float)
    assert d.min() == 1 and d.max() == 65535  # relative: min-max per image onto 1..65535
    assert np.corrcoef(d.ravel(), red.ravel())[0, 1] > 0.97  # the loaded weights (not a random init) made it
    meta = DatasetInfo.load(root).depth
    assert meta["provider"] == "midas" and meta["encoding"] == "relative_inverse"
    assert meta["settings"]["model"] == "MiDaS_small" and meta["settings"]["input_size"] == 256
    # another provider without --force is refused
    r = runner.invoke(app, ["depth", str(root), "--provider", "truth"])
    assert r.exit_code == 1 and "--force" in r.output and "midas" in r.output
    # absent files: named
    r = runner.invoke(app, ["depth", str(root), "--provider", "midas", "--repo", str(tmp_path / "nope"), "--weights",
                            str(weights)])
    assert r.exit_code == 1 and "nope" in r.output and "MiDaS repository not found" in r.output
    import torch

    torch.save({"conv.weight": torch.zeros(2, 3, 1, 1)}, tmp_path / "bad.pt")
    r = runner.invoke(app, ["depth", str(root), "--provider", "midas", "--repo", str(repo), "--weights",
                            str(tmp_path / "bad.pt"), "--force"])
    assert r.exit_code == 1 and "bad.pt" in r.output and "cannot load the weights" in r.output
    assert DatasetInfo.load(root).depth["provider"] == "midas"  # untouched


def test_depth_anything_provider_from_local_folder(ds, tmp_path, monkeypatch):
    root = _copy(ds, tmp_path)
    r = runner.invoke(app, ["depth", str(root), "--provider", "depth-anything", "--model-dir", str(tmp_path / "none")])
    assert r.exit_code == 1 and "none" in r.output and "not found" in r.output
    transformers = pytest.importorskip("transformers")
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config, DPTImageProcessor

    bb = Dinov2Config(hidden_size=16, num_hidden_layers=4, num_attention_heads=2, intermediate_size=32, image_size=42,
                      patch_size=14, out_features=["stage1", "stage2", "stage3", "stage4"],
                      reshape_hidden_states=False)
    cfg = DepthAnythingConfig(backbone_config=bb, fusion_hidden_size=8, neck_hidden_sizes=[4, 8, 16, 16],
                              reassemble_hidden_size=16, head_hidden_size=4)
    model_dir = tmp_path / "da"
    import torch

    torch.manual_seed(0)  # a random tiny head can come out flat (all ReLU-zero), which stores as all 1: seed it
    DepthAnythingForDepthEstimation(cfg).save_pretrained(model_dir)
    DPTImageProcessor(size={"height": 42, "width": 42}, keep_aspect_ratio=True, ensure_multiple_of=14).save_pretrained(model_dir)
    r = runner.invoke(app, ["depth", str(root), "--provider", "depth-anything", "--model-dir", str(model_dir),
                            "--where", "frame_index < 2"])
    assert r.exit_code == 0, r.output
    samples = read_samples(root)
    assert samples["depth"].notna().sum() == 4
    d = read_depth(root, samples["depth"].dropna().iloc[0], shape=(288, 384))
    assert d.max() == 65535 and d.min() == 1
    assert DatasetInfo.load(root).depth["settings"]["model_dir"] == str(model_dir.resolve())
    # without transformers: a clear install hint
    monkeypatch.setitem(__import__("sys").modules, "transformers", None)
    r = runner.invoke(app, ["depth", str(root), "--provider", "depth-anything", "--model-dir", str(model_dir), "--force"])
    assert r.exit_code == 1 and "pip install transformers" in r.output


def test_unknown_provider(ds):
    r = runner.invoke(app, ["depth", str(ds), "--provider", "lidar"])
    assert r.exit_code == 1 and "unknown depth provider 'lidar'" in r.output and "midas" in r.output
