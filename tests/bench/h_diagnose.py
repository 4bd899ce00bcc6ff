"""Diagnosis loop for the whole-image H smoke recipe (not a test; how the H figures in docs/models.md were found).

    python tests/bench/h_diagnose.py RECIPE DATASET EPOCHS ['{"dotted.key": value, "diag.head": "linear", ...}']

Loads split ``main``'s train / val H samples once (the recipe's task and input size, no augmentation but a
horizontal flip), trains the recipe's model with BCE-with-logits and Adam at the recipe's lr and batch (no LR
schedule, 1 thread) and prints every ``diag.every`` steps (default 100):

- the running training loss and the spread (std over the batch) of the logit;
- per layer (conv and linear, in order): the gradient norm over the weight norm;
- per ReLU of the FC stack: the share of its units that were dead (never > 0) on every sample of the last
  ``diag.every`` steps;

and at the end of every epoch the accuracy and the ROC AUC (0.5: no signal, whatever the classes' balance) on 480
training images and on the validation side. ``diag.head``:
``"fc8"`` (default: the recipe's model) or ``"linear"`` (the recipe's conv features and pool, then ONE linear
layer: where the FC stack is the trouble, this one learns and the full model does not). ``diag.warmup``: steps of
linear learning-rate warm-up (default 0). ``diag.target``: ``"pointing"`` (default) or ``"arm"`` (is there a
lifted arm, i.e. a non-empty S mask: can the conv trunk see an arm in the whole image at all). The diagnosis never
sees the test side.
"""
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: tests.* below
from pointdata.splits import load_split  # noqa: E402
from pointdata.tasks import get_task  # noqa: E402
from pointdata.train.data import TaskDataset, model_input  # noqa: E402
from pointdata.train.engine import build_for  # noqa: E402
from pointdata.train.recipe import recipe_from_dict  # noqa: E402
from tests.models_helpers import set_dotted  # noqa: E402


def tensors(ds, frame, r, t, target="pointing"):
    d = TaskDataset(ds, frame, r, t, train=False)
    items = [d[i] for i in range(len(d))]
    b = {"image": torch.stack([x["image"] for x in items])}
    if target == "arm":  # a lifted arm in the image (its S mask is not empty), instead of the pointing label
        y = torch.tensor((frame["mask_instances"].to_numpy() > 0).astype(np.float32))[:, None]
    else:
        y = torch.stack([x["target"] for x in items]).float()
    return model_input(b, r, torch.device("cpu")), y


def main():
    raw = tomllib.loads(Path(sys.argv[1]).read_text())
    ds, E = sys.argv[2], int(sys.argv[3])
    ov = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
    head = ov.pop("diag.head", "fc8")
    every = int(ov.pop("diag.every", 100))
    warmup = int(ov.pop("diag.warmup", 0))
    target = ov.pop("diag.target", "pointing")
    set_dotted(raw, ov)
    r = recipe_from_dict(raw)
    t = get_task("recognition")
    torch.set_num_threads(1)
    torch.manual_seed(r.seed)
    sp = load_split(ds, "main", set="H")
    c0 = time.process_time()
    X, Y = tensors(ds, sp.train, r, t, target)
    Xv, Yv = tensors(ds, sp.val, r, t, target)
    print(f"loaded {len(X)} train / {len(Xv)} val {tuple(X.shape[1:])}, positives {Y.mean():.3f} / {Yv.mean():.3f},"
          f" cpu {time.process_time() - c0:.0f}s", flush=True)
    m = build_for(r, t)
    if head == "linear":
        with torch.no_grad():
            n = m.features(X[:2]).shape[1]
        m.classifier = nn.Linear(n, 1)
        nn.init.normal_(m.classifier.weight, std=0.01)
        nn.init.zeros_(m.classifier.bias)
    elif head != "fc8":
        raise SystemExit("diag.head is fc8 or linear")
    opt = torch.optim.Adam(m.parameters(), lr=r.optim.lr, weight_decay=r.optim.weight_decay)
    layers = [(n, mod) for n, mod in m.named_modules() if isinstance(mod, (nn.Conv2d, nn.Linear))]
    relus = [(n, mod) for n, mod in m.named_modules() if isinstance(mod, nn.ReLU) and n.startswith("classifier")]
    alive = {}

    def hook(name):
        def f(_mod, _inp, out):
            a = (out.detach() > 0).flatten(1).any(0) if out.dim() == 2 else None
            if a is not None:
                alive[name] = a | alive[name] if name in alive else a
        return f

    for n, mod in relus:
        mod.inplace = False
        mod.register_forward_hook(hook(n))

    def acc(Xs, Ys):
        m.eval()
        with torch.no_grad():
            o = torch.cat([m(Xs[i:i + 64]) for i in range(0, len(Xs), 64)])
        m.train()
        o, y = o[:, 0].numpy(), Ys[:, 0].numpy() > 0.5
        ranks = np.argsort(np.argsort(o)) + 1  # AUC by ranks (Mann-Whitney): 0.5 = no signal, whatever the balance
        auc = (ranks[y].sum() - y.sum() * (y.sum() + 1) / 2) / max(y.sum() * (~y).sum(), 1)
        return float(((o > 0) == y).mean()), float(o.std()), float(auc)

    g = torch.Generator().manual_seed(r.seed)
    step, run, gr = 0, [], {}
    for e in range(E):
        m.train()
        perm = torch.randperm(len(X), generator=g)
        for s in range(0, len(X) - r.batch + 1, r.batch):
            idx = perm[s:s + r.batch]
            x, y = X[idx], Y[idx]
            flip = torch.rand(len(idx), generator=g) < 0.5
            x = torch.where(flip[:, None, None, None], x.flip(-1), x)
            if warmup:
                for pg in opt.param_groups:
                    pg["lr"] = r.optim.lr * min(1.0, (step + 1) / warmup)
            o = m(x)
            loss = F.binary_cross_entropy_with_logits(o, y)
            opt.zero_grad()
            loss.backward()
            for n, mod in layers:
                gr.setdefault(n, []).append(float(mod.weight.grad.norm() / (mod.weight.detach().norm() + 1e-12)))
            opt.step()
            run.append(float(loss.detach()))
            step += 1
            if step % every == 0:
                dead = " ".join(f"{int((~alive[n]).sum())}/{alive[n].numel()}" for n, _ in relus if n in alive)
                grads = " ".join(f"{np.mean(gr[n]):.1e}" for n, _ in layers)
                print(f"step {step} loss {np.mean(run):.4f} logit-std {float(o.detach().std()):.3f} "
                      f"grad/weight [{grads}] dead [{dead}]", flush=True)
                run, gr, alive = [], {}, {}
        tr, _, tauc = acc(X[:480], Y[:480])
        va, vs, vauc = acc(Xv, Yv)
        print(f"epoch {e + 1} train-acc {tr:.3f} (AUC {tauc:.3f}) val-acc {va:.3f} (AUC {vauc:.3f}, "
              f"logit std {vs:.3f}; majority {max(float(Yv.mean()), 1 - float(Yv.mean())):.3f}) "
              f"cpu {time.process_time() - c0:.0f}s", flush=True)


if __name__ == "__main__":
    main()
