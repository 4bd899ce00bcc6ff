"""``pointdata stats``: counts per set and group, H label balance, P label coverage.

Sets S / H / P as docs/CONVENTIONS.md defines them (pointdata.dataset.sets). The label histograms and
the coverage table use the P samples only (``label_ok``): distance_m, yaw_deg and pitch_deg, with
the paper's training ranges ``distance in [0.5, 5] m`` and ``yaw in [-125, 125] deg`` (both ends
inclusive, as ``in_range``). Coverage says which fraction of P falls inside each range and
which equal-width bins of the range hold fewer than ``min_per_bin`` samples (a gap the data
does not cover).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..dataset.reader import sets
from ..errors import PointdataError
from .tags import as_list, tag_counts

DISTANCE_RANGE_M = (0.5, 5.0)
YAW_RANGE_DEG = (-125.0, 125.0)
BY = ("participant", "environment", "session", "tag", "set")
# equal-width bins used to find gaps inside the paper's ranges
DISTANCE_BIN_M = 0.5
YAW_BIN_DEG = 25.0
# histogram bins (figure and JSON)
HIST_BINS = {
    "distance_m": np.arange(0.0, 6.0 + 1e-9, 0.1),
    "yaw_deg": np.arange(-180.0, 180.0 + 1e-9, 5.0),
    "pitch_deg": np.arange(-90.0, 90.0 + 1e-9, 5.0),
}
UNTAGGED = "(untagged)"
NO_SET = "(none)"


class StatsError(PointdataError):
    """Statistics cannot be computed as asked."""


@dataclass(frozen=True)
class GroupCounts:
    """One row of the group table. ``pointing`` / ``not_pointing`` count H samples."""

    group: str
    samples: int
    S: int
    H: int
    P: int
    pointing: int
    not_pointing: int


@dataclass(frozen=True)
class Coverage:
    """Fraction of P samples inside ``[low, high]`` for one label; ``gaps``: bins of the range below ``min_per_bin``."""

    label: str
    low: float
    high: float
    n: int
    inside: int
    fraction: float
    gaps: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class Stats:
    """Everything ``pointdata stats`` prints; ``to_dict()`` is its ``--json``."""

    samples: int
    sets: dict[str, int]
    balance: dict[str, float]
    by: str | None
    groups: list[GroupCounts]
    tags: dict[str, int]
    coverage: list[Coverage]
    label_summary: dict[str, dict[str, float]]
    histograms: dict[str, dict[str, list[float]]]
    where: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self) -> str:
        lines = [f"{self.samples} samples" + (f" matching {self.where!r}" if self.where else "")]
        lines.append("sets:   " + "   ".join(f"{k} {v}" for k, v in self.sets.items()))
        b = self.balance
        frac = f" ({b['fraction_pointing']:.1%} pointing)" if b["H"] else ""
        lines.append(f"H:      {int(b['pointing'])} pointing / {int(b['not_pointing'])} not pointing{frac}")
        if self.groups:
            lines.append("")
            w = max([len(g.group) for g in self.groups] + [len(self.by or "")])
            lines.append(f"{self.by:<{w}}  {'samples':>7}  {'S':>6}  {'H':>6}  {'P':>6}  {'point':>6}  {'not':>6}")
            for g in self.groups:
                lines.append(f"{g.group:<{w}}  {g.samples:>7}  {g.S:>6}  {g.H:>6}  {g.P:>6}  {g.pointing:>6}  {g.not_pointing:>6}")
        lines.append("")
        lines.append("tags:   " + ", ".join(f"{t} {n}" for t, n in self.tags.items()))
        lines.append("")
        lines.append("coverage of P (paper's ranges):")
        for c in self.coverage:
            gaps = ("; bins with too few samples: " + ", ".join(f"[{a:g}, {b:g})" for a, b in c.gaps)) if c.gaps else ""
            frac = f"{c.fraction:.1%}" if c.n else "-"
            rng = "both ranges" if np.isnan(c.low) else f"[{c.low:g}, {c.high:g}]"
            lines.append(f"  {c.label:<16} {rng:<13} {c.inside}/{c.n} inside = {frac}{gaps}")
        for lab, s in self.label_summary.items():
            if s["n"]:
                lines.append(f"  {lab:<16} min {s['min']:.2f}  p5 {s['p5']:.2f}  median {s['median']:.2f}  "
                             f"p95 {s['p95']:.2f}  max {s['max']:.2f}")
        return "\n".join(lines)


def _groups(df: pd.DataFrame, membership: pd.DataFrame, by: str) -> list[tuple[str, pd.Index]]:
    if by in ("participant", "environment", "session"):
        return [(str(k), idx) for k, idx in df.groupby(by, sort=True).groups.items()]
    if by == "tag":
        buckets: dict[str, list] = {}
        for ix, t in zip(df.index, df["tags"]):
            for name in sorted(set(as_list(t))) or [UNTAGGED]:
                buckets.setdefault(name, []).append(ix)
        return [(k, pd.Index(v)) for k, v in sorted(buckets.items())]
    if by == "set":
        out = [(s, df.index[membership[s].to_numpy()]) for s in ("S", "H", "P")]
        none = ~membership.any(axis=1).to_numpy()
        return out + ([(NO_SET, df.index[none])] if none.any() else [])
    raise StatsError(f"unknown --by {by!r}: use one of {', '.join(BY)}")


def _counts(name: str, df: pd.DataFrame, membership: pd.DataFrame) -> GroupCounts:
    h = df["pointing"][membership["H"]]
    npoint = int(h.astype(bool).sum())
    return GroupCounts(name, len(df), int(membership["S"].sum()), int(membership["H"].sum()), int(membership["P"].sum()),
                       npoint, len(h) - npoint)


def _coverage(label: str, values: np.ndarray, rng: tuple[float, float], step: float, min_per_bin: int) -> Coverage:
    lo, hi = rng
    inside = (values >= lo) & (values <= hi)
    edges = np.arange(lo, hi + step / 2, step)
    counts, _ = np.histogram(values[inside], bins=edges)
    gaps = [(float(a), float(b)) for a, b, c in zip(edges[:-1], edges[1:], counts) if c < min_per_bin] if values.size else []
    n = int(values.size)
    return Coverage(label, lo, hi, n, int(inside.sum()), float(inside.mean()) if n else float("nan"), gaps)


def p_labels(samples: pd.DataFrame) -> pd.DataFrame:
    """distance_m, yaw_deg, pitch_deg of the P samples (label_ok), as float."""
    p = samples[samples["label_ok"].astype(bool)]
    return p[["distance_m", "yaw_deg", "pitch_deg"]].astype(float)


def compute_stats(samples: pd.DataFrame, *, by: str | None = None, where: str | None = None,
                  min_per_bin: int = 1) -> Stats:
    """Statistics of ``samples`` (already selected; ``where`` is only recorded). See the module docstring."""
    membership = sets(samples)
    total = _counts("all", samples, membership)
    groups = []
    if by:
        for name, idx in _groups(samples, membership, by):
            groups.append(_counts(name, samples.loc[idx], membership.loc[idx]))
    lab = p_labels(samples)
    both = lab["distance_m"].between(*DISTANCE_RANGE_M) & lab["yaw_deg"].between(*YAW_RANGE_DEG)
    dist, yaw = lab["distance_m"].to_numpy(), lab["yaw_deg"].to_numpy()
    cov = [
        _coverage("distance_m", dist, DISTANCE_RANGE_M, DISTANCE_BIN_M, min_per_bin),
        _coverage("yaw_deg", yaw, YAW_RANGE_DEG, YAW_BIN_DEG, min_per_bin),
        Coverage("distance and yaw", float("nan"), float("nan"), len(lab), int(both.sum()),
                 float(both.mean()) if len(lab) else float("nan")),
    ]
    summary = {}
    hists = {}
    for c in lab.columns:
        v = lab[c].to_numpy()
        v = v[np.isfinite(v)]
        q = np.percentile(v, [0, 5, 50, 95, 100]) if v.size else [float("nan")] * 5
        summary[c] = {"n": int(v.size), "min": float(q[0]), "p5": float(q[1]), "median": float(q[2]),
                      "p95": float(q[3]), "max": float(q[4])}
        edges = HIST_BINS[c]
        counts, _ = np.histogram(np.clip(v, edges[0], edges[-1]), bins=edges)
        hists[c] = {"edges": edges.round(6).tolist(), "counts": counts.astype(int).tolist()}
    balance = {"H": total.H, "pointing": total.pointing, "not_pointing": total.not_pointing,
               "fraction_pointing": total.pointing / total.H if total.H else float("nan")}
    return Stats(len(samples), {"S": total.S, "H": total.H, "P": total.P}, balance, by, groups, tag_counts(samples),
                 cov, summary, hists, where)


def plot_stats(samples: pd.DataFrame, path: str | Path, *, stats: Stats | None = None, title: str = "") -> Path:
    """A 2x2 PNG: histograms of distance, yaw and pitch of P (paper ranges shaded), and group counts.

    Values outside the histogram span are piled into its first / last bin.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stats = stats or compute_stats(samples)
    cov = {c.label: c for c in stats.coverage}
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    panels = [
        ("distance_m", "distance to the fingertip (m)", DISTANCE_RANGE_M),
        ("yaw_deg", "yaw (deg)", YAW_RANGE_DEG),
        ("pitch_deg", "pitch (deg, positive = down)", None),
    ]
    for ax, (col, xlabel, rng) in zip(axes.flat, panels):
        h = stats.histograms[col]
        edges, counts = np.asarray(h["edges"]), np.asarray(h["counts"])
        ax.bar(edges[:-1], counts, width=np.diff(edges), align="edge", color="#4c72b0", edgecolor="white", linewidth=0.3)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("P samples")
        if rng is not None:
            ax.axvspan(*rng, color="#55a868", alpha=0.15, label=f"paper range [{rng[0]:g}, {rng[1]:g}]")
            for x in rng:
                ax.axvline(x, color="#55a868", linewidth=1.2)
            c = cov[col]
            for k, (a, b) in enumerate(c.gaps):  # bins of the range the data leaves (nearly) empty
                ax.axvspan(a, b, color="#c44e52", alpha=0.12, hatch="//", linewidth=0,
                           label="gap in the range" if k == 0 else None)
            frac = f"{c.fraction:.1%}" if c.n else "-"
            nbins = int(round((c.high - c.low) / (DISTANCE_BIN_M if col == "distance_m" else YAW_BIN_DEG)))
            ax.set_title(f"{col}: {frac} of {c.n} inside; {len(c.gaps)} of {nbins} bins of the range empty", fontsize=10)
            ax.legend(loc="upper right", fontsize=8)
        else:
            ax.set_title(f"{col}: n = {stats.label_summary[col]['n']}")
    ax = axes.flat[3]
    groups = stats.groups or [GroupCounts("all", stats.samples, stats.sets["S"], stats.sets["H"], stats.sets["P"],
                                          int(stats.balance["pointing"]), int(stats.balance["not_pointing"]))]
    x = np.arange(len(groups))
    for k, (name, color) in enumerate((("S", "#c44e52"), ("H", "#dd8452"), ("P", "#4c72b0"))):
        ax.bar(x + (k - 1) * 0.27, [getattr(g, name) for g in groups], width=0.27, label=name, color=color)
    ax.set_xticks(x, [g.group for g in groups], rotation=45 if len(groups) > 4 else 0, ha="right" if len(groups) > 4 else "center",
                  fontsize=8)
    ax.set_ylabel("samples")
    ax.set_title(f"samples per set{' by ' + stats.by if stats.by else ''}")
    ax.legend(fontsize=8)
    fig.suptitle(title or f"{stats.samples} samples; H {int(stats.balance['pointing'])} pointing / "
                 f"{int(stats.balance['not_pointing'])} not")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
