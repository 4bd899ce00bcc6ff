"""Task ``estimation`` (set P): the fingertip position and pointing direction (PointingNet-E, paper Table 5).

Recipe ``[task]`` options::

    inputs = "C"            # "I" | "I+D" | "I+B" | "C" (= I + D + B, 7 channels); [input] channels must match
    mask = "predicted"      # B from `pointdata predict-masks` (the paper) or "annotated" (the S label)

``[loss] name = "rmse+mae"`` with ``params.lambda`` (default 1.0): L = RMSE(position, m) + lambda *
MAE(yaw + pitch, rad), yaw wrapped (pointdata.models.pointingnet_e.estimation_loss).

Prediction columns: ``x_m_pred``, ``y_m_pred``, ``z_m_pred`` (camera frame O_c, m), ``yaw_deg_pred``,
``pitch_deg_pred`` (CONVENTIONS.md). Metrics: pointdata.estimation.metrics (module docstring), overall,
``combined_error`` (:func:`combined_error`: best.pt's validation metric),
``by_distance`` (0.5 m bins of the true distance, Figure 12), ``by_yaw`` / ``by_pitch`` (15 deg bins of the
true angle, Figures 13-14), ``by_tag`` (Table 6), and ``trivial``: a constant prediction at the evaluated
samples' mean (position) and mean angles, the number a model must beat.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from ..estimation.channels import channel_count, input_channels, missing_reasons, stored_arrays
from ..estimation.metrics import PRED_COLUMNS, constant_prediction, errors, join_truth, summarize
from . import Task, TaskError, bin_order, coverage, distance_bin, predictions_frame, register_task, tag_groups

ANGLE_BIN_DEG = 15.0


@dataclass(frozen=True)
class EstimationOptions:
    inputs: Literal["I", "I+D", "I+B", "C"] = "C"
    mask: Literal["predicted", "annotated"] = "predicted"


def _angle_bins(values: np.ndarray, e_abs: np.ndarray) -> list[dict[str, Any]]:
    rows = []
    if not len(values):
        return rows
    k = np.floor(values / ANGLE_BIN_DEG).astype(int)
    for b in sorted(set(k.tolist())):
        sel = k == b
        rows.append({"bin_deg": [b * ANGLE_BIN_DEG, (b + 1) * ANGLE_BIN_DEG], "n": int(sel.sum()),
                     "mae_deg": float(e_abs[sel].mean()), "std_deg": float(e_abs[sel].std())})
    return rows


def combined_error(m: dict[str, Any]) -> float:
    """``position_rmse_mm`` / 1000 + radians(``yaw_mae_deg`` + ``pitch_mae_deg``): the paper's loss at lambda = 1
    over a whole side (metres + radians), the validation metric that picks ``best.pt``: all three of Table 5's
    numbers, where the position alone would keep an epoch whatever its angles."""
    return float(m["position_rmse_mm"] / 1000.0 + np.radians(m["yaw_mae_deg"] + m["pitch_mae_deg"]))


@register_task
class Estimation(Task):
    name = "estimation"
    set = "P"
    out_dim = 5
    prediction_columns = PRED_COLUMNS
    metric = "combined_error"  # best.pt on position and both angles (:func:`combined_error`), not position alone
    metric_mode = "min"
    default_loss = "rmse+mae"
    losses = ("rmse+mae",)
    options = EstimationOptions
    table = "Table 5: pointing estimation on the test participants (position RMSE, yaw and pitch MAE, ± std)"

    def loss_params(self, loss, *, path=None):
        from ..train.recipe import RecipeError

        params = dict(loss.params)
        lam = params.pop("lambda", 1.0)
        if params:
            raise RecipeError("unknown loss parameter (known: lambda)", path=path, item=f"loss.params.{next(iter(params))}")
        if isinstance(lam, bool) or not isinstance(lam, (int, float)) or lam < 0:
            raise RecipeError(f"expected a float >= 0, got {lam!r}", path=path, item="loss.params.lambda")
        return {"lambda": float(lam)}

    def unusable(self, frame, root, recipe):
        from ..train.recipe import RecipeError

        opts = self.parse_options(recipe.task)
        want = channel_count(opts.inputs)
        if recipe.input.channels != want:
            raise RecipeError(f"inputs = {opts.inputs!r} is {want} channels, [input] channels = {recipe.input.channels}",
                              item="input.channels")
        return missing_reasons(frame, opts.inputs, opts.mask, dataset=root)

    def _encoding(self, root: Path | str) -> str:
        last = getattr(self, "_enc_last", None)
        if last is not None and last[0] is root:  # per item: the same root object (no Path built, hashed or compared)
            return last[1]
        enc = self._encoding_of(Path(root))
        self._enc_last = (root, enc)
        return enc

    def _encoding_of(self, root: Path) -> str:
        cache = getattr(self, "_enc", {})
        if root not in cache:
            from ..dataset.schema import DatasetInfo

            cache[root] = (DatasetInfo.load(root).depth or {}).get("encoding", "relative_inverse")
            self._enc = cache
        return cache[root]

    def prepare_model(self, model, train, recipe):
        """Position targets standardised per axis from the training side (the heads' offset and scale buffers:
        the model still outputs metres, so prediction needs nothing undone by hand)."""
        heads = getattr(model, "heads", None)
        if heads is not None and hasattr(heads, "fit_position") and len(train):
            heads.fit_position(train[["x_m", "y_m", "z_m"]].to_numpy(dtype=float), hflip=recipe.augment.hflip)
        if heads is not None and hasattr(heads, "fit_angles") and len(train):
            heads.fit_angles(train["yaw_deg"].to_numpy(dtype=float), train["pitch_deg"].to_numpy(dtype=float),
                             hflip=recipe.augment.hflip)

    def load(self, root, row, recipe, options):
        return stored_arrays(root, row, options.inputs, options.mask, self._encoding(root))

    nearest_planes = ("depth",)  # stored depth values are not interpolated (0 = no depth)

    def extra_channels(self, options):
        return channel_count(options.inputs) - 3

    def input_channels(self, planes, info, options):
        return input_channels(planes, info, options.inputs)

    def targets(self, row, arrays, *, flipped, options):
        import torch

        v = [float(row[c]) for c in ("x_m", "y_m", "z_m", "yaw_deg", "pitch_deg")]
        if flipped:  # a mirrored image is the scene mirrored about the camera's x-z plane: y and yaw change sign
            v[1], v[3] = -v[1], -v[3]
        return {"target": torch.from_numpy(np.array(v, np.float32))}

    def loss(self, outputs, batch, recipe):
        from ..models.pointingnet_e import estimation_loss

        lam = self.loss_params(recipe.loss)["lambda"]
        return estimation_loss(outputs.float(), batch["target"].float(), lam)[0]

    def predict(self, outputs, batch, frame, options):
        o = outputs.float().detach().cpu().numpy()
        return [{"sample_id": frame.iloc[i]["sample_id"], "reason": None,
                 **{c: float(o[k, j]) for j, c in enumerate(PRED_COLUMNS)}}
                for k, i in enumerate(batch["index"].tolist())]

    def write(self, rows, out):
        df = predictions_frame(rows, self.prediction_columns)
        for c in PRED_COLUMNS:
            df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
        return df

    # ------------------------------------------------------------------ scoring
    def metrics(self, predictions, samples, *, root, pred_root, arrays=None):
        done, head = coverage(predictions)
        try:
            truth, pred, rows = join_truth(done, samples)
        except ValueError as err:
            raise TaskError(str(err), path=root) from err
        e = errors(truth, pred)
        res: dict[str, Any] = {"task": self.name, "set": self.set, **head, **{k: v for k, v in summarize(e).items()
                                                                             if k != "n"}}
        if res.get("position_rmse_mm") is not None:
            res["combined_error"] = combined_error(res)
        if len(truth):
            t = summarize(errors(truth, constant_prediction(truth)))
            res["trivial"] = {"predictor": "constant: the evaluated samples' mean position, circular-mean yaw, mean pitch",
                              **{k: t[k] for k in ("position_rmse_mm", "yaw_mae_deg", "pitch_mae_deg")}}
        dist = np.linalg.norm(truth[:, :3], axis=1) if len(truth) else np.zeros(0)
        bins = np.array([distance_bin(d) for d in dist], dtype=object)
        res["by_distance"] = []
        for b in bin_order():
            sel = bins == b
            if sel.any():
                res["by_distance"].append({"bin": b, **summarize({k: v[sel] for k, v in e.items()})})
        res["by_yaw"] = _angle_bins(truth[:, 3] if len(truth) else np.zeros(0), np.abs(e["yaw_deg"]))
        res["by_pitch"] = _angle_bins(truth[:, 4] if len(truth) else np.zeros(0), np.abs(e["pitch_deg"]))
        res["by_tag"] = {}
        for tag, ids in tag_groups(samples, done["sample_id"]).items():
            sel = done["sample_id"].isin(ids).to_numpy()
            res["by_tag"][tag] = summarize({k: v[sel] for k, v in e.items()})
        return res

    def report(self, metrics, predictions, samples, *, root, out):
        from ..estimation.figures import estimation_figures

        def f(x, d=1):
            return "-" if x is None else f"{x:.{d}f}"

        m = metrics
        lines = [f"- position RMSE **{f(m.get('position_rmse_mm'))} mm** (± {f(m.get('position_std_mm'))}), yaw MAE "
                 f"**{f(m.get('yaw_mae_deg'), 2)}°** (± {f(m.get('yaw_std_deg'), 2)}), pitch MAE "
                 f"**{f(m.get('pitch_mae_deg'), 2)}°** (± {f(m.get('pitch_std_deg'), 2)}) over {m['n_predicted']} images "
                 f"({m['n_missing']} without a prediction)"]
        if m.get("trivial"):
            t = m["trivial"]
            lines.append(f"- constant predictor (the test samples' mean): position RMSE {f(t['position_rmse_mm'])} mm, "
                         f"yaw MAE {f(t['yaw_mae_deg'], 2)}°, pitch MAE {f(t['pitch_mae_deg'], 2)}°")
        if m.get("by_distance"):
            lines += ["", "| distance (m) | n | position RMSE (mm) | yaw MAE (°) | pitch MAE (°) |", "| --- | --- | --- | --- | --- |"]
            lines += [f"| {r['bin']} | {r['n']} | {f(r.get('position_rmse_mm'))} | {f(r.get('yaw_mae_deg'), 2)} | "
                      f"{f(r.get('pitch_mae_deg'), 2)} |" for r in m["by_distance"]]
        if m.get("by_tag"):
            lines += ["", "| tag | n | position RMSE (mm) | pitch MAE (°) | yaw MAE (°) |", "| --- | --- | --- | --- | --- |"]
            lines += [f"| {t} | {r['n']} | {f(r.get('position_rmse_mm'))} | {f(r.get('pitch_mae_deg'), 2)} | "
                      f"{f(r.get('yaw_mae_deg'), 2)} |" for t, r in m["by_tag"].items()]
        done, _ = coverage(predictions)
        if len(done):
            truth, pred, _ = join_truth(done, samples)
            for png, caption in estimation_figures(truth, pred, out):
                lines += ["", f"![{caption}]({png.name})"]
        return lines

    def table_row(self, doc):
        m = doc["metrics"]
        recipe = doc.get("recipe")  # None for predictions made elsewhere (evaluate --predictions, a baseline)
        inputs = recipe.get("task", {}).get("inputs", "C") if recipe else "-"

        def pm(a, b, d):
            return "-" if m.get(a) is None else f"{m[a]:.{d}f} ± {m[b]:.{d}f}"

        return {"model": doc.get("label", ""), "input": inputs,
                "position RMSE (mm)": pm("position_rmse_mm", "position_std_mm", 1),
                "yaw MAE (°)": pm("yaw_mae_deg", "yaw_std_deg", 2), "pitch MAE (°)": pm("pitch_mae_deg", "pitch_std_deg", 2),
                "n": m.get("n_predicted"), "missing": m.get("n_missing")}
