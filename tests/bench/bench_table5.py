"""Table 5 summary with uncertainty: rows of `pointdata evaluate` outputs on one side, the constant predictor, and
paired comparisons of one row against another, by participant (frames of one participant are correlated, so the
participant, not the frame, is the unit of the standard errors).

    python tests/bench/bench_table5.py --dataset ds EVAL_I EVAL_ID EVAL_IB EVAL_C [--against EVAL_I]

For every row: position RMSE (mm), yaw and pitch MAE (deg) over all frames, each ± its standard error over the
participants (the std of the per-participant values / sqrt(n participants)). Then, for every row against
``--against`` (default: the first row), the per-participant difference of each number (row minus against): mean ±
standard error, the number of participants where the row is better, and the paired t statistic. Reads
predictions.parquet and samples.parquet only (the same errors as pointdata.estimation.metrics).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pointdata.dataset import read_samples  # noqa: E402
from pointdata.estimation.metrics import constant_prediction, errors, join_truth  # noqa: E402

NUMBERS = ("position_rmse_mm", "yaw_mae_deg", "pitch_mae_deg")


def per_participant(truth: np.ndarray, pred: np.ndarray, who: np.ndarray) -> pd.DataFrame:
    """Table 5's three numbers per participant and over all frames (row ``all``)."""
    e = errors(truth, pred)
    frame = pd.DataFrame({"who": who, "pos2": np.asarray(e["pos_mm"]) ** 2, "yaw": np.abs(e["yaw_deg"]),
                          "pitch": np.abs(e["pitch_deg"])})

    def agg(g):
        return pd.Series({"position_rmse_mm": float(np.sqrt(g["pos2"].mean())), "yaw_mae_deg": float(g["yaw"].mean()),
                          "pitch_mae_deg": float(g["pitch"].mean()), "n": len(g)})

    rows = {k: agg(g) for k, g in frame.groupby("who")}
    rows["all"] = agg(frame)
    return pd.DataFrame(rows).T


def load_row(ev: Path, samples: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pred = pd.read_parquet(ev / "predictions.parquet")
    done = pred[pred["reason"].isna()] if "reason" in pred else pred
    truth, p, rows = join_truth(done, samples)
    return truth, p, rows["participant"].to_numpy()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("evals", nargs="+", type=Path)
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--against", type=Path, default=None)
    a = ap.parse_args(argv)
    samples = read_samples(a.dataset)
    tables, truth0 = {}, None
    for ev in a.evals:
        truth, pred, who = load_row(ev, samples)
        tables[ev.name] = per_participant(truth, pred, who)
        truth0, who0 = (truth, who) if truth0 is None else (truth0, who0)
    tables["constant (side mean)"] = per_participant(truth0, constant_prediction(truth0), who0)
    n_p = len(tables[a.evals[0].name]) - 1
    print(f"{n_p} participants, {int(tables[a.evals[0].name].loc['all', 'n'])} frames; ± = standard error over participants")
    print("| row | position RMSE (mm) | yaw MAE (°) | pitch MAE (°) |")
    print("| --- | --- | --- | --- |")
    for name, t in tables.items():
        parts = t.drop(index="all")
        cells = [f"{t.loc['all', k]:.1f} ± {parts[k].std(ddof=1) / np.sqrt(len(parts)):.1f}" if k.startswith("position")
                 else f"{t.loc['all', k]:.2f} ± {parts[k].std(ddof=1) / np.sqrt(len(parts)):.2f}" for k in NUMBERS]
        print(f"| {name} | " + " | ".join(cells) + " |")
    ref = (a.against or a.evals[0]).name
    print(f"\npaired by participant, row minus {ref} (negative = the row is better):")
    print("| row | position (mm) | yaw (°) | pitch (°) | better on pitch | t (pitch) |")
    print("| --- | --- | --- | --- | --- | --- |")
    base = tables[ref].drop(index="all")
    for name, t in tables.items():
        if name == ref:
            continue
        d = t.drop(index="all")[list(NUMBERS)] - base[list(NUMBERS)]
        se = d.std(ddof=1) / np.sqrt(len(d))
        cells = [f"{d[k].mean():+.1f} ± {se[k]:.1f}" if k.startswith("position") else f"{d[k].mean():+.2f} ± {se[k]:.2f}"
                 for k in NUMBERS]
        tp = d["pitch_mae_deg"].mean() / se["pitch_mae_deg"] if se["pitch_mae_deg"] > 0 else float("nan")
        print(f"| {name} | " + " | ".join(cells) + f" | {(d['pitch_mae_deg'] < 0).sum()} of {len(d)} | {tp:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
