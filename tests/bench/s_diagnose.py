"""Diagnosis loop for the S smoke recipes (not a test; how the figures in docs/models.md "Measured" were made).

    python tests/bench/s_diagnose.py RECIPE DATASET EPOCHS ['{"dotted.key": value}']

Loads the split's train / val / test S samples once (the recipe's input size, no augmentation but a
horizontal flip), trains the recipe's model with its loss and Adam at its lr (no LR schedule, 1 thread),
and prints every 2 epochs iou_mean / iou_pooled (threshold 0.5, the recipe's min_area) on 96 training
images, val and test, with this process's CPU seconds; at the end a threshold sweep. DATASET: e.g.
``synth_dataset(DIR, participants=32, seconds=10, fps=1.5, camera=small_camera(256, 192), size_hw=(96, 128))``.
"""
import sys, json, time, tomllib, numpy as np, torch, torch.nn.functional as F
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: tests.* below
from tests.models_helpers import set_dotted
from pointdata.splits import load_split
from pointdata.tasks import get_task
from pointdata.tasks.segmentation import drop_small, soft_dice_loss
from pointdata.train.recipe import recipe_from_dict
from pointdata.train.data import TaskDataset, model_input
from pointdata.train.engine import build_for
raw = tomllib.loads(Path(sys.argv[1]).read_text()); ds = sys.argv[2]; E = int(sys.argv[3])
ov = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
shuffle = float(ov.pop("diag.channel_shuffle", 0.0))  # probability of a random RGB permutation per item (this loop only)
set_dotted(raw, ov)
r = recipe_from_dict(raw); t = get_task("segmentation"); opts = t.parse_options(r.task)
torch.set_num_threads(1); torch.manual_seed(0)
sp = load_split(ds, "main", set="S")
def tensors(frame):
    d = TaskDataset(ds, frame, r, t, train=False)
    items = [d[i] for i in range(len(d))]
    b = {"image": torch.stack([x["image"] for x in items])}
    return model_input(b, r, torch.device("cpu")), torch.stack([x["target"] for x in items]).float()
X, Y = tensors(sp.train); Xv, Yv = tensors(sp.val); Xt, Yt = tensors(sp.test)
m = build_for(r, t); opt = torch.optim.Adam(m.parameters(), lr=r.optim.lr)
pw = float(r.loss.params.get("pos_weight", 1.0)); dice = r.loss.name == "bce_dice"
def score(Xs, Ys, thr=0.5):
    m.eval(); ious=[]; I=U=0
    with torch.no_grad():
        P = torch.cat([torch.sigmoid(m(Xs[i:i+32])) for i in range(0, len(Xs), 32)])
    min_px = int(round(opts.min_area * Ys.shape[-1] * Ys.shape[-2]))
    for p, y in zip(P[:, 0].numpy(), Ys[:, 0].numpy() > 0.5):
        q = drop_small(((p >= thr) * 255).astype(np.uint8), min_px) > 0
        i, u = (q & y).sum(), (q | y).sum(); I += i; U += u; ious.append(1.0 if u == 0 else i / u)
    return np.mean(ious), I / max(U, 1)
c0 = time.process_time(); g = torch.Generator().manual_seed(0)
for e in range(E):
    m.train(); perm = torch.randperm(len(X), generator=g); tot = 0
    for s in range(0, len(X) - r.batch + 1, r.batch):
        idx = perm[s:s + r.batch]; x, y = X[idx], Y[idx]
        flip = torch.rand(len(idx), generator=g) < 0.5
        x = torch.where(flip[:, None, None, None], x.flip(-1), x); y = torch.where(flip[:, None, None, None], y.flip(-1), y)
        if shuffle:
            perms = torch.stack([torch.randperm(3, generator=g) if torch.rand(1, generator=g) < shuffle else torch.arange(3) for _ in idx])
            x = torch.gather(x, 1, perms[:, :, None, None].expand_as(x))
        o = m(x); l = F.binary_cross_entropy_with_logits(o, y, pos_weight=torch.tensor(pw))
        if dice: l = l + soft_dice_loss(o, y)
        opt.zero_grad(); l.backward(); opt.step(); tot += l.item()
    if e % 2 == 1 or e == E - 1:
        (vm, vp), (tm, tp), (trm, trp) = score(Xv, Yv), score(Xt, Yt), score(X[:96], Y[:96])
        print(f"ep {e+1} loss {tot/(len(X)//r.batch):.3f} train {trm:.3f}/{trp:.3f} val {vm:.3f}/{vp:.3f} test {tm:.3f}/{tp:.3f} cpu {time.process_time()-c0:.0f}s", flush=True)
def parts(Xs, Ys):  # iou_mean = share_empty * (empty images predicted empty) + (1 - share_empty) * mean IoU on arm images
    m.eval()
    with torch.no_grad():
        P = torch.cat([torch.sigmoid(m(Xs[i:i+32])) for i in range(0, len(Xs), 32)])
    min_px = int(round(opts.min_area * Ys.shape[-1] * Ys.shape[-2])); e = []; a = []
    for p, y in zip(P[:, 0].numpy(), Ys[:, 0].numpy() > 0.5):
        q = drop_small(((p >= 0.5) * 255).astype(np.uint8), min_px) > 0
        (a if y.any() else e).append((q & y).sum() / (q | y).sum() if y.any() else float(not q.any()))
    return f"empty share {len(e)/(len(e)+len(a)):.2f}, empty right {np.mean(e):.2f}, IoU on arm images {np.mean(a):.3f}"
print("val:", parts(Xv, Yv), "| test:", parts(Xt, Yt), flush=True)
for thr in (0.5, 0.7, 0.85, 0.95, 0.98):
    print(f"thr {thr}: val {score(Xv, Yv, thr)} test {score(Xt, Yt, thr)}", flush=True)
print("DONE", ov)
