"""Why no smoke PointingNet-E row learns pitch (issue 16, Table 5): two diagnostics on a dataset with truth masks,
truth depth and a split ``main`` (docs/models-estimation.md, "Table 5 on synthetic data").

    python tests/bench/e_pitch_probe.py oracle DS [--scale 0.25]
    python tests/bench/e_pitch_probe.py grads DS RUN
    python tests/bench/e_pitch_probe.py probe DS --channels B --arch cnn|micro --epochs 6 [--lr 2e-3] [--grid 2,3]
        [--layer-scale 1.0] [--no-skips] [--widths 16,32,64,128|tiny] [--size 72,96] [--reinit] [--loss l1|l2]

``oracle``: is pitch in the inputs at all? The annotated arm mask's pixels, back-projected with the truth depth
(metric mm), give a 3D point cloud of the arm; its principal axis, oriented towards the labelled fingertip pixel,
is the pointing direction; its pitch against the label, on every sample (``--scale``: mask and depth resized with
nearest, as the loader does, 0.25 = the smoke recipes' 72x96). Pixels more than 0.4 m from the median arm depth
(mask edges over the background) are dropped.

``grads``: is one loss term starved? The norm of the gradient of each of the paper's terms (position RMSE in m,
yaw MAE and pitch MAE in rad) with respect to the shared encoder's parameters, averaged over 8 training batches of
RUN's recipe, for the model as built and prepared for training ("fresh") and for RUN's best.pt ("trained").

``probe``: can the smoke encoder learn pitch when pitch is the only loss? The smoke C recipe's inputs (the engine's
own loader and ``model_input``, 72x96 unless ``--size``) for the train and val sides are held in memory, a channel
subset is kept (I, D, B or C), and a model is trained on the pitch MAE alone (Adam, batch 16, hflip 0.5: pitch does
not change under a mirror): ``micro`` = PointingNet-E's micro ConvNeXt with the smoke heads, ``cnn`` = the cnn-e
encoder (four conv-BN-ReLU-maxpool layers, global pooling) with the same heads. Prints train and val pitch MAE per
epoch against the constant at the training mean.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def oracle(ds: str, scale: float) -> None:
    import cv2
    import pandas as pd

    s = pd.read_parquet(f"{ds}/samples.parquet")
    out = []
    for _, r in s.iterrows():
        m = cv2.imread(f"{ds}/{r['mask']}", -1) > 0
        d = cv2.imread(f"{ds}/{r['depth']}", -1).astype(float) / 1000.0
        fx, fy, cx, cy = r.fx, r.fy, r.cx, r.cy
        if scale != 1.0:
            h, w = m.shape
            H, W = int(h * scale), int(w * scale)
            m = cv2.resize(m.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0
            d = cv2.resize(d, (W, H), interpolation=cv2.INTER_NEAREST)
            fx, fy, cx, cy = fx * scale, fy * scale, (cx + 0.5) * scale - 0.5, (cy + 0.5) * scale - 0.5
        v, u = np.nonzero(m & (d > 0))
        if len(u) < 3:
            out.append((r.pitch_deg, np.nan, len(u)))
            continue
        Z = d[v, u]
        keep = np.abs(Z - np.median(Z)) < 0.4
        u, v, Z = u[keep], v[keep], Z[keep]
        X, Y = (u - cx) / fx * Z, (v - cy) / fy * Z
        P = np.column_stack([Z, -X, -Y])  # camera frame: x forward, y left, z up
        c = P.mean(0)
        a = np.linalg.svd(P - c, full_matrices=False)[2][0]
        k = np.argmin((u - r.u_px * scale) ** 2 + (v - r.v_px * scale) ** 2)  # the end nearest the labelled tip
        if np.dot(P[k] - c, a) < 0:
            a = -a
        out.append((r.pitch_deg, np.degrees(np.arcsin(np.clip(-a[2], -1, 1))), len(u)))
    o = np.array(out, float)
    ok = ~np.isnan(o[:, 1])
    e = np.abs(o[ok, 1] - o[ok, 0])
    print(f"scale {scale}: n {ok.sum()}/{len(o)}, arm pixels median {np.median(o[:, 2]):.0f}, pitch MAE {e.mean():.2f} deg, "
          f"median {np.median(e):.2f}, corr {np.corrcoef(o[ok, 0], o[ok, 1])[0, 1]:.3f}, "
          f"constant (the set's mean) MAE {np.abs(o[:, 0] - o[:, 0].mean()).mean():.2f}")


def grads(ds: str, run: str) -> None:
    import torch

    from pointdata.splits import load_split
    from pointdata.tasks import get_task
    from pointdata.train.data import TaskDataset, model_input
    from pointdata.train.engine import build_for, load_checkpoint, make_loader, read_run

    torch.set_num_threads(1)
    recipe, _ = read_run(run)
    task = get_task("estimation")
    train = load_split(ds, "main", set="P").train
    data = TaskDataset(ds, train, recipe, task, train=True)
    for label in ("fresh", "trained"):
        torch.manual_seed(0)
        model = build_for(recipe, task)
        task.prepare_model(model, train, recipe)
        if label == "trained":
            model.load_state_dict(load_checkpoint(f"{run}/checkpoints/best.pt")["model"])
        model.train()
        acc: dict[str, list[float]] = {}
        params = list(model.encoder.parameters())
        for bi, batch in enumerate(make_loader(data, recipe, list(range(len(data))))):
            if bi == 8:
                break
            x = model_input(batch, recipe, torch.device("cpu"))
            t = batch["target"].float()
            out = model(x)
            dp = out[:, :3] - t[:, :3]
            terms = {"position": torch.sqrt((dp * dp).sum(1).mean()),
                     "yaw": (torch.remainder(out[:, 3] - t[:, 3] + 180, 360) - 180).abs().mean() * math.pi / 180,
                     "pitch": (out[:, 4] - t[:, 4]).abs().mean() * math.pi / 180}
            for k, v in terms.items():
                g = torch.autograd.grad(v, params, retain_graph=True, allow_unused=True)
                norm = math.sqrt(sum(float((e * e).sum()) for e in g if e is not None))
                a = acc.setdefault(k, [0.0, 0.0])
                a[0] += float(v.detach()) / 8
                a[1] += norm / 8
        print(label, ", ".join(f"{k}: loss {a[0]:.3f}, |grad encoder| {a[1]:.3f}" for k, a in acc.items()))


def probe(a) -> None:
    import torch

    from pointdata.models.pointingnet_e import PointingNetE
    from pointdata.models.regressors import SimpleCNN
    from pointdata.splits import load_split
    from pointdata.tasks import get_task
    from pointdata.train.data import TaskDataset, model_input
    from pointdata.train.engine import make_loader
    from pointdata.train.recipe import load_recipe

    torch.set_num_threads(1)
    recipe = load_recipe(ROOT / "recipes" / "smoke-e-pointingnet-C.toml")
    if a.size:
        h, w = (int(v) for v in a.size.split(","))
        recipe = recipe.replace(input=recipe.input.__class__(height=h, width=w, channels=7))
    task = get_task("estimation")
    sp = load_split(a.dataset, "main", set="P")

    def tensors(frame):
        d = TaskDataset(a.dataset, frame, recipe, task, train=False)
        xs, ts = [], []
        for b in make_loader(d, recipe, list(range(len(d)))):
            xs.append(model_input(b, recipe, torch.device("cpu")))
            ts.append(b["target"].float())
        return torch.cat(xs), torch.cat(ts)

    xtr, ttr = tensors(sp.train)
    xva, tva = tensors(sp.val)
    sel = {"C": slice(0, 7), "B": slice(6, 7), "D": slice(3, 6), "I": slice(0, 3)}[a.channels]
    xtr, xva = xtr[:, sel].contiguous(), xva[:, sel].contiguous()
    torch.manual_seed(0)
    if a.arch == "cnn":
        m = SimpleCNN(xtr.shape[1], (16, 32, 64, 128), head_widths=(64, 32, 16))
    else:
        variant = a.widths if a.widths in ("tiny", "small", "base") else "micro" if not a.widths else [
            (int(v), 1) for v in a.widths.split(",")]  # w1,w2,w3,w4: one block a stage; or a torchvision size
        m = PointingNetE(xtr.shape[1], variant, head_widths=(64, 32, 16), stochastic_depth_prob=0.0,
                         pool_grid=tuple(int(v) for v in a.grid.split(",")), layer_scale=a.layer_scale, skips=not a.no_skips,
                         norm=a.norm)
        if a.reinit:  # PyTorch's default init instead of torchvision ConvNeXt's trunc-normal(0.02)
            fuse = set(m.encoder.fuse.modules())
            for mod in m.encoder.modules():
                if isinstance(mod, (torch.nn.Conv2d, torch.nn.Linear)) and mod not in fuse:
                    mod.reset_parameters()
    m.heads.fit_angles(ttr[:, 3].numpy(), ttr[:, 4].numpy(), hflip=0.5)
    opt = torch.optim.Adam(m.parameters(), lr=a.lr)
    mean_tr = float(ttr[:, 4].mean())
    t0 = time.time()
    for ep in range(a.epochs):
        m.train()
        perm = torch.randperm(len(xtr))
        for i in range(0, len(xtr), 16):
            idx = perm[i:i + 16]
            x = xtr[idx].clone()
            f = torch.rand(len(idx)) < 0.5
            x[f] = x[f].flip(-1)
            e = (m(x)[:, 4] - ttr[idx, 4]) * math.pi / 180
            loss = e.abs().mean() if a.loss == "l1" else (e * e).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        m.eval()
        with torch.no_grad():
            ptr = torch.cat([m(xtr[i:i + 64])[:, 4] for i in range(0, len(xtr), 64)])
            pva = torch.cat([m(xva[i:i + 64])[:, 4] for i in range(0, len(xva), 64)])
        print(f"{a.arch} {a.channels} ep {ep + 1}: train pitch MAE {(ptr - ttr[:, 4]).abs().mean():.2f} val "
              f"{(pva - tva[:, 4]).abs().mean():.2f} (constant at the training mean: train "
              f"{(ttr[:, 4] - mean_tr).abs().mean():.2f} val {(tva[:, 4] - mean_tr).abs().mean():.2f}) val corr "
              f"{np.corrcoef(pva, tva[:, 4])[0, 1]:.2f} {time.time() - t0:.0f}s", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    o = sub.add_parser("oracle")
    o.add_argument("dataset")
    o.add_argument("--scale", type=float, default=1.0)
    g = sub.add_parser("grads")
    g.add_argument("dataset")
    g.add_argument("run")
    p = sub.add_parser("probe")
    p.add_argument("dataset")
    p.add_argument("--channels", choices=("I", "D", "B", "C"), default="B")
    p.add_argument("--arch", choices=("micro", "cnn"), default="micro")
    p.add_argument("--epochs", type=int, default=6)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--grid", default="2,3")
    p.add_argument("--layer-scale", type=float, default=1.0)
    p.add_argument("--no-skips", action="store_true")
    p.add_argument("--widths", default="")
    p.add_argument("--size", default="")
    p.add_argument("--reinit", action="store_true")
    p.add_argument("--loss", choices=("l1", "l2"), default="l1")
    p.add_argument("--norm", choices=("layer", "batch"), default="layer")  # micro: PointingNet-E's norm parameter
    a = ap.parse_args(argv)
    if a.cmd == "oracle":
        oracle(a.dataset, a.scale)
    elif a.cmd == "grads":
        grads(a.dataset, a.run)
    else:
        probe(a)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
