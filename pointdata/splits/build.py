"""Build a group-disjoint split of a samples table (pure: no files). :func:`build_split`.

Groups are the connected components of the graph whose nodes are sessions and the ``by`` keys
(participant, environment) and whose edges join each session to its participant / environment:
a group's samples must share one side, and no two groups share a participant, an environment
(when asked) or a session. Groups are assigned to sides (train / val / test) by
:func:`pointdata.splits.assign.assign`, balancing S/H/P, the pointing label and distance/yaw bins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..dataset.reader import sets
from ..query import select
from . import assign as _assign
from .config import DISTANCE_BINS_M, SIDES, YAW_BINS_DEG, GroupInfo, SplitConfig, SplitError
from .hashing import assignment_sha256, ids_sha256

REQUIRED = ("sample_id", "participant", "environment", "session")
FAMILY_WEIGHTS = {"samples": 3.0, "sets": 1.0, "pointing": 1.0, "distance": 1.0, "yaw": 1.0}
MAX_LISTED = 8


def _round(x: float) -> int:
    return int(math.floor(x + 0.5))


def _bin_labels(edges: tuple[float, ...], unit: str) -> list[str]:
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        b = 180.0 if b > 180 else b
        out.append(f"{unit}[{a:g},{b:g})" if math.isfinite(b) else f"{unit}>={a:g}")
    return out


FEATURES: list[tuple[str, str]] = (
    [("samples", "samples")]
    + [("sets", s) for s in ("S", "H", "P")]
    + [("pointing", "pointing=yes"), ("pointing", "pointing=no")]
    + [("distance", n) for n in _bin_labels(DISTANCE_BINS_M, "distance_m")]
    + [("yaw", n) for n in _bin_labels(YAW_BINS_DEG, "yaw_deg")]
)
FAMILIES = {f: [i for i, (fam, _) in enumerate(FEATURES) if fam == f] for f in FAMILY_WEIGHTS}


@dataclass
class SplitResult:
    """A built split. ``assignment``: one row per sample in the split, sorted by ``sample_id``,
    columns ``sample_id``, ``side`` and, when used, ``fold`` (Int32) and ``subset`` (test tags)."""

    name: str
    config: SplitConfig
    assignment: pd.DataFrame
    groups: list[GroupInfo]
    stats: dict[str, dict[str, Any]]
    balance: dict[str, Any]
    mode: str = "strict"
    environment_sides: dict[str, str] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    subsets: dict[str, int] = field(default_factory=dict)
    new_groups: list[str] = field(default_factory=list)
    removed: int = 0
    updated: bool = False
    notes: list[str] = field(default_factory=list)
    problems: list = field(default_factory=list)
    paths: tuple = ()
    sessions_seen: list[str] = field(default_factory=list)  # every session the split was built over

    @property
    def sample_ids_sha256(self) -> str:
        return ids_sha256(self.assignment["sample_id"])

    @property
    def assignment_sha256(self) -> str:
        return assignment_sha256(self.assignment)

    def summary(self) -> str:
        c = self.config
        how = f"test participants {','.join(c.test_participants)}" if c.test_participants else \
            f"test fraction {c.effective_test_fraction:g}, seed {c.seed}"
        cv = f", {len(self.stats.get('folds', {}))} folds" if c.cross_validation else ""
        lines = [f"split {self.name}: by {','.join(c.by)} ({self.mode}), {how}"
                 + (f", val fraction {c.val_fraction:g}" if c.val_fraction else "") + cv
                 + (f", where {c.where!r}" if c.where else "")]
        if self.updated and not self.new_groups and not self.removed:
            lines.append("  unchanged: the existing split already covers these samples (--rebuild reshuffles)")
        elif self.updated:
            lines.append(f"  updated: {len(self.new_groups)} new groups assigned"
                         + (f" ({', '.join(self.new_groups[:MAX_LISTED])})" if self.new_groups else "")
                         + f"; existing samples kept their side; {self.removed} samples no longer in the dataset removed")
        lines.append(f"  {'side':<6} {'groups':>6} {'samples':>8} {'share':>6} {'S':>7} {'H':>7} {'P':>7}  participants")
        n_all = max(1, len(self.assignment))
        for side in SIDES:
            st = self.stats["sides"].get(side)
            if not st or not st["samples"]:
                continue
            who = ", ".join(st["participants"][:MAX_LISTED]) + (", ..." if len(st["participants"]) > MAX_LISTED else "")
            lines.append(f"  {side:<6} {st['groups']:>6} {st['samples']:>8} {st['samples'] / n_all:>6.1%} {st['S']:>7} "
                         f"{st['H']:>7} {st['P']:>7}  {who}")
            if "environment" in c.by:
                lines.append(f"  {'':<6} environments: {', '.join(st['environments'])}")
        for fold, st in self.stats.get("folds", {}).items():
            lines.append(f"  fold {fold:<2} {st['groups']:>5} groups {st['samples']:>8} samples  {', '.join(st['participants'][:MAX_LISTED])}")
        if self.subsets:
            lines.append("  test subsets (--test-tags): " + ", ".join(f"{t} {n}" for t, n in self.subsets.items()))
        if self.dropped:
            lines.append("  left out: " + ", ".join(f"{n} {why}" for why, n in self.dropped.items()))
        b = self.balance["max_pp"]
        lines.append("  balance, largest gap between a side's mix and the whole's (percentage points): "
                     + ", ".join(f"{k} {v:.1f}" for k, v in b.items()))
        if "folds_max_pp" in self.balance:
            lines.append("  balance across folds (pp): " + ", ".join(f"{k} {v:.1f}" for k, v in self.balance["folds_max_pp"].items()))
        for note in self.notes:
            lines.append(f"  note: {note}")
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# groups and features


@dataclass
class _Groups:
    code: np.ndarray  # (n,) group index per sample
    infos: list[GroupInfo]
    p_code: np.ndarray  # (n,) participant index
    e_code: np.ndarray
    s_code: np.ndarray
    participants: np.ndarray  # sorted unique names
    environments: np.ndarray


def _components(sel: pd.DataFrame, by: tuple[str, ...]) -> _Groups:
    p_code, participants = pd.factorize(sel["participant"].astype(str), sort=True)
    e_code, environments = pd.factorize(sel["environment"].astype(str), sort=True)
    s_code, sessions = pd.factorize(sel["session"].astype(str), sort=True)
    n_p, n_e = len(participants), len(environments)
    combo = (s_code.astype(np.int64) * n_e + e_code) * n_p + p_code
    uniq, inv = np.unique(combo, return_inverse=True)
    cp, ce, cs = uniq % n_p, (uniq // n_p) % n_e, uniq // (n_p * n_e)
    # sessions, participants and environments are nodes; a sample's combination links its session to its
    # participant and / or environment (as ``by`` asks); a group is a connected component
    n_s = len(sessions)
    links = []
    if "participant" in by:
        links.append((cs, n_s + cp))
    if "environment" in by:
        links.append((cs, n_s + n_p + ce))
    a = np.concatenate([x for x, _ in links]) if links else np.zeros(0, np.int64)
    b = np.concatenate([y for _, y in links]) if links else np.zeros(0, np.int64)
    n_nodes = n_s + n_p + n_e
    graph = coo_matrix((np.ones(len(a), np.int32), (a, b)), shape=(n_nodes, n_nodes))
    roots = connected_components(graph, directed=False)[1][cs].astype(np.int64)
    members: dict[int, tuple[set, set, set]] = {}
    for r, p, e, s in zip(roots.tolist(), cp.tolist(), ce.tolist(), cs.tolist()):
        m = members.setdefault(r, (set(), set(), set()))
        m[0].add(participants[p])
        m[1].add(environments[e])
        m[2].add(sessions[s])
    infos = []
    for r, (ps, es, ss) in members.items():
        ps, es, ss = tuple(sorted(ps)), tuple(sorted(es)), tuple(sorted(ss))
        if "participant" in by:
            name = "+".join(ps) + ("@" + "+".join(es) if "environment" in by else "")
        elif "environment" in by:
            name = "+".join(es)
        else:
            name = "+".join(ss)
        infos.append((name, r, GroupInfo(name, ps, es, ss, 0)))
    infos.sort(key=lambda t: t[0])
    index_of_root = {r: i for i, (_, r, _) in enumerate(infos)}
    combo_group = np.array([index_of_root[r] for r in roots.tolist()], dtype=np.int64)
    code = combo_group[inv]
    counts = np.bincount(code, minlength=len(infos))
    groups = [g for _, _, g in infos]
    for g, n in zip(groups, counts.tolist()):
        g.samples = n
    return _Groups(code, groups, p_code, e_code, s_code, np.asarray(participants), np.asarray(environments))


@dataclass
class _SampleFeatures:
    S: np.ndarray
    H: np.ndarray
    P: np.ndarray
    yes: np.ndarray
    dist_bin: np.ndarray  # -1 when not P or no distance
    yaw_bin: np.ndarray


def _sample_features(sel: pd.DataFrame) -> _SampleFeatures:
    n = len(sel)
    m = sets(sel)
    S, H, P = (m[k].to_numpy(bool) for k in ("S", "H", "P"))
    yes = np.zeros(n, bool)
    if H.any():
        yes[H] = sel["pointing"].to_numpy(object)[H].astype(bool)
    d = pd.to_numeric(sel["distance_m"], errors="coerce").to_numpy(float) if "distance_m" in sel else np.full(n, np.nan)
    y = pd.to_numeric(sel["yaw_deg"], errors="coerce").to_numpy(float) if "yaw_deg" in sel else np.full(n, np.nan)
    db = np.where(P & np.isfinite(d), np.digitize(d, DISTANCE_BINS_M[1:-1]), -1)
    yb = np.where(P & np.isfinite(y), np.digitize(y, YAW_BINS_DEG[1:-1]), -1)
    return _SampleFeatures(S, H, P, yes, db, yb)


def _feature_matrix(code: np.ndarray, g: int, f: _SampleFeatures) -> np.ndarray:
    """(G, len(FEATURES)) counts per group."""
    w = np.ones(len(code))
    cols = [np.bincount(code, weights=w, minlength=g)]
    for a in (f.S, f.H, f.P, f.H & f.yes, f.H & ~f.yes):
        cols.append(np.bincount(code, weights=w * a, minlength=g))
    for b, nb in ((f.dist_bin, len(DISTANCE_BINS_M) - 1), (f.yaw_bin, len(YAW_BINS_DEG) - 1)):
        ok = b >= 0
        m = np.bincount(code[ok] * nb + b[ok], weights=w[ok], minlength=g * nb).reshape(g, nb)
        cols.extend(m.T)
    return np.column_stack(cols)


def _scale(X: np.ndarray, balance: bool) -> np.ndarray:
    tot = X.sum(0)
    w = np.zeros(X.shape[1])
    for fam, idx in FAMILIES.items():
        if fam == "samples" or balance:
            w[idx] = FAMILY_WEIGHTS[fam] / len(idx)
    out = np.zeros_like(tot, dtype=float)
    np.divide(w, tot.astype(float) ** 2, out=out, where=tot > 0)
    return out


# ---------------------------------------------------------------------------------------------
# the split


def _tag_hits(sel: pd.DataFrame, tags: tuple[str, ...]) -> np.ndarray:
    """(n,) object: comma-joined matching tags, or None."""
    out = np.full(len(sel), None, dtype=object)
    if not tags or "tags" not in sel:
        return out
    ex = pd.Series(sel["tags"].to_numpy(object), index=np.arange(len(sel))).explode()
    hit = ex[ex.isin(tags)]
    if len(hit):
        joined = hit.groupby(level=0).agg(lambda x: ",".join(sorted(set(map(str, x)))))
        out[joined.index.to_numpy()] = joined.to_numpy()
    return out


def _prior_codes(sel_ids: np.ndarray, prior: pd.DataFrame | None, col: str, labels: list) -> np.ndarray:
    """(n,) index into ``labels`` of each sample's prior value, -1 where it had none."""
    out = np.full(len(sel_ids), -1, np.int64)
    if prior is None or col not in prior:
        return out
    pos = pd.Index(prior["sample_id"].astype(str)).get_indexer(sel_ids)
    have = pos >= 0
    vals = prior[col].astype(object).to_numpy(object)[pos[have]]
    lut = {v: i for i, v in enumerate(labels)}
    out[have] = [lut.get(v, -1) for v in vals.tolist()]  # None / NaN / unknown -> -1
    return out


def _fixed_from_prior(code: np.ndarray, g: int, prior_side: np.ndarray, groups: list[GroupInfo], what: str) -> np.ndarray:
    fixed = np.full(g, -1, np.int64)
    have = prior_side >= 0
    if not have.any():
        return fixed
    pairs = np.unique(np.column_stack([code[have], prior_side[have]]), axis=0)
    gs, counts = np.unique(pairs[:, 0], return_counts=True)
    bad = gs[counts > 1]
    if len(bad):
        names = ", ".join(groups[i].name for i in bad[:MAX_LISTED])
        raise SplitError(f"new data joins groups that the existing split put on different {what}s ({names}); "
                         "pass --rebuild to reshuffle the split, or use another --name")
    fixed[pairs[:, 0]] = pairs[:, 1]
    return fixed


def _targets(cfg: SplitConfig, g: int, n_test_forced: int, explicit: bool) -> np.ndarray:
    ft, fv = cfg.effective_test_fraction, cfg.val_fraction
    n_test = n_test_forced if explicit else max(_round(ft * g), 1 if ft > 0 else 0, n_test_forced)
    n_val = max(_round(fv * g), 1 if fv > 0 else 0)
    return np.array([g - n_test - n_val, n_val, n_test], np.int64)


def _need_message(cfg: SplitConfig, g: int, what: str) -> str:
    need = 1 + (1 if cfg.val_fraction else 0) + (1 if cfg.effective_test_fraction or cfg.test_participants or cfg.test_tags else 0)
    sides = "train" + (", val" if cfg.val_fraction else "") + (", test" if need > 1 + bool(cfg.val_fraction) else "")
    return f"{g} {what} cannot make {need} disjoint sides ({sides}): it takes at least {need}"


def build_split(samples: pd.DataFrame, config: SplitConfig | None = None, *, name: str = "split",
                prior: pd.DataFrame | None = None) -> SplitResult:
    """Split ``samples`` (a samples.parquet table) so that no ``config.by`` group is on two sides.

    ``prior``: an existing assignment (``sample_id``, ``side``, ``fold``): groups holding any of
    its samples keep their side (and fold); only new groups are assigned. Raises SplitError when the
    data cannot satisfy the request, saying what it would take.
    """
    cfg = config or SplitConfig()
    sel = _selected(samples, cfg)
    ids = sel["sample_id"].astype(str).to_numpy(object)
    feats = _sample_features(sel)
    tag_hit = _tag_hits(sel, cfg.test_tags)
    _check_test_requests(sel, cfg, tag_hit)
    prior_side = _prior_codes(ids, prior, "side", list(SIDES))
    notes: list[str] = []
    pl = _place_groups(sel, cfg, feats, tag_hit, ids, prior, prior_side, notes)
    grp, keep = pl.groups, pl.keep
    if cfg.cross_validation and pl.fold_of_group is None:
        pl.fold_of_group = _assign_folds(grp, feats, pl.side_of_group, ids, prior, cfg)
    new_groups = _mark_groups(grp, pl.side_of_group, pl.fold_of_group, prior_side if prior is not None else None)
    side_code = pl.side_of_group[grp.code]
    fold_code = pl.fold_of_group[grp.code] if pl.fold_of_group is not None else np.full(len(sel), -1, np.int64)
    assignment = _assignment_table(ids, keep, side_code, fold_code, tag_hit, cfg)
    dropped = {"left out by --drop-crossing": int((~keep).sum())} if pl.mode == "drop-crossing" else {}
    removed = int((~pd.Index(prior["sample_id"].astype(str)).isin(ids)).sum()) if prior is not None else 0
    return SplitResult(name, cfg, assignment, [gi for gi in grp.infos if gi.samples],
                       _stats(grp, feats, keep, side_code, fold_code, cfg),
                       _split_balance(feats, keep, side_code, fold_code, cfg), pl.mode, pl.env_sides, dropped,
                       _subset_counts(assignment, cfg), new_groups, removed, prior is not None, notes,
                       sessions_seen=sorted(set(sel["session"].astype(str).tolist())))


def _selected(samples: pd.DataFrame, cfg: SplitConfig) -> pd.DataFrame:
    """The samples ``--where`` selects, checked: the group columns present, some rows, unique sample ids."""
    missing = [c for c in REQUIRED if c not in samples]
    if missing:
        raise SplitError(f"samples table has no column {missing[0]!r}")
    sel = select(samples, cfg.where).reset_index(drop=True)
    if sel.empty:
        raise SplitError(f"no samples to split (--where {cfg.where!r} matches none)" if cfg.where else "no samples to split")
    if sel["sample_id"].duplicated().any():
        raise SplitError(f"duplicate sample_id {sel.loc[sel['sample_id'].duplicated(), 'sample_id'].iloc[0]!r}; run pointdata validate")
    return sel


def _check_test_requests(sel: pd.DataFrame, cfg: SplitConfig, tag_hit: np.ndarray) -> None:
    """--test-participants must name participants of the samples, --test-tags tags some sample carries."""
    known = set(sel["participant"].astype(str).unique().tolist())
    unknown = [p for p in cfg.test_participants if p not in known]
    if unknown:
        raise SplitError(f"--test-participants: {', '.join(unknown)} not in the samples "
                         f"(participants: {', '.join(sorted(known)[:20])}{', ...' if len(known) > 20 else ''})")
    if cfg.test_tags and not any(v is not None for v in tag_hit):
        raise SplitError(f"--test-tags: no sample carries {', '.join(cfg.test_tags)}")


@dataclass
class _Placement:
    """Where the groups went: ``side_of_group`` (0 train, 1 val, 2 test) and, when already decided,
    ``fold_of_group`` (-1: no fold); ``keep``: per sample, False where --drop-crossing left it out."""

    groups: _Groups
    side_of_group: np.ndarray
    keep: np.ndarray
    mode: str = "strict"
    env_sides: dict[str, str] = field(default_factory=dict)
    fold_of_group: np.ndarray | None = None


def _place_groups(sel, cfg: SplitConfig, feats, tag_hit, ids, prior, prior_side, notes: list[str]) -> _Placement:
    """Sides for the groups of ``cfg.by``; when participants and environments cannot both be disjoint,
    the participant groups with each environment on one side (--drop-crossing) or the error saying so."""
    strict = _components(sel, cfg.by)
    try:
        side_of_group = _assign_sides(strict, feats, tag_hit, prior_side, cfg, notes)
        return _Placement(strict, side_of_group, np.ones(len(sel), bool))
    except _Infeasible as inf:
        if "environment" not in cfg.by or "participant" not in cfg.by:
            raise SplitError(inf.message) from None
        return _drop_crossing(sel, cfg, feats, tag_hit, ids, prior, prior_side, notes, inf)


def _drop_crossing(sel, cfg: SplitConfig, feats, tag_hit, ids, prior, prior_side, notes: list[str],
                   inf: _Infeasible) -> _Placement:
    """Groups by participant only; each environment then goes to one side and the samples of participants
    in another side's environment are left out — only with --drop-crossing, else an error with the count."""
    grp = _components(sel, tuple(k for k in cfg.by if k != "environment"))
    notes.clear()
    try:
        side_of_group = _assign_sides(grp, feats, tag_hit, prior_side, cfg, notes)
    except _Infeasible as inf2:
        raise SplitError(inf2.message) from None
    # environments go to one side each and, with --folds, to one fold of train each (a held-out fold
    # shares no environment with the folds it is tested against); labels: 0-2 sides, 3 + k fold k
    label_of_group, prior_label = side_of_group.copy(), prior_side.copy()
    fold_of_group = None
    if cfg.cross_validation:
        fold_of_group = _assign_folds(grp, feats, side_of_group, ids, prior, cfg)
        cv = (side_of_group == 0) & (fold_of_group >= 0)
        label_of_group[cv] = 3 + fold_of_group[cv]
        pf = _prior_codes(ids, prior, "fold", list(range(int(fold_of_group.max()) + 1)))
        prior_label = np.where((prior_side == 0) & (pf >= 0), 3 + pf, prior_side)
    keep, env_sides = _environment_sides(grp, label_of_group, prior_label)
    if not cfg.drop_crossing:
        n_drop = int((~keep).sum())
        raise SplitError(
            f"cannot keep both participants and environments disjoint: {inf.message}. "
            f"It would take leaving out {n_drop} of {len(sel)} samples ({n_drop / len(sel):.0%}): those of test "
            f"participants in training environments and vice versa (environments would go "
            + "; ".join(f"{s}: {','.join(e for e, v in env_sides.items() if v == s)}"
                        for s in sorted(set(env_sides.values()), key=_label_order))
            + "). Pass --drop-crossing to do that, record test participants in environments of their own, "
            "or split --by participant") from None
    if not keep.any():
        raise SplitError("--drop-crossing leaves no samples")
    notes.append(f"{int((~keep).sum())} samples left out so that environments are disjoint too")
    for gi, n in zip(grp.infos, np.bincount(grp.code[keep], minlength=len(grp.infos)).tolist()):
        gi.samples = n
    return _Placement(grp, side_of_group, keep, "drop-crossing", env_sides, fold_of_group)


def _mark_groups(grp: _Groups, side_of_group: np.ndarray, fold_of_group: np.ndarray | None,
                 prior_side: np.ndarray | None) -> list[str]:
    """Write side, fold and (updating a split: ``prior_side`` given) new-ness on the group infos; the new groups."""
    for i, gi in enumerate(grp.infos):
        gi.side = SIDES[side_of_group[i]]
        if fold_of_group is not None:
            gi.fold = int(fold_of_group[i]) if fold_of_group[i] >= 0 else None
    if prior_side is None:
        return []
    had = np.zeros(len(grp.infos), bool)
    had[np.unique(grp.code[prior_side >= 0])] = True
    for i, gi in enumerate(grp.infos):
        gi.new = not had[i]
    return [gi.name for gi in grp.infos if gi.new]


def _assignment_table(ids, keep, side_code, fold_code, tag_hit, cfg: SplitConfig) -> pd.DataFrame:
    """sample_id, side[, fold][, subset] of the kept samples, in code-point order of sample_id."""
    assignment = pd.DataFrame({"sample_id": ids[keep], "side": np.array(SIDES, dtype=object)[side_code[keep]]})
    if cfg.cross_validation:
        assignment["fold"] = pd.array(np.where(fold_code[keep] >= 0, fold_code[keep], 0), dtype="Int32")
        assignment.loc[fold_code[keep] < 0, "fold"] = pd.NA
    if cfg.test_tags:
        sub = np.where(side_code == 2, tag_hit, None)
        assignment["subset"] = pd.Series(sub[keep], dtype=object)
    order = pc.sort_indices(pa.array(assignment["sample_id"].to_numpy(object), pa.string())).to_numpy()
    return assignment.iloc[order].reset_index(drop=True)


def _split_balance(feats, keep, side_code, fold_code, cfg: SplitConfig) -> dict[str, Any]:
    """The balance across sides and, with folds, across the folds of train."""
    balance = _balance(feats, keep, side_code, cfg)
    if cfg.cross_validation:
        n_folds = int(fold_code.max()) + 1 if (fold_code >= 0).any() else 0
        fb = _balance(feats, keep & (fold_code >= 0), fold_code, cfg, tuple(str(k) for k in range(n_folds)))
        balance["folds_max_pp"], balance["folds_by_fold"] = fb["max_pp"], fb["by_side"]
    return balance


def _subset_counts(assignment: pd.DataFrame, cfg: SplitConfig) -> dict[str, int]:
    """Per --test-tags tag, how many test samples carry it."""
    return {t: sum(1 for v in assignment["subset"].dropna() if t in v.split(",")) for t in cfg.test_tags}


class _Infeasible(Exception):
    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


def _assign_sides(grp: _Groups, feats, tag_hit, prior_side, cfg: SplitConfig, notes: list[str]) -> np.ndarray:
    g = len(grp.infos)
    X = _feature_matrix(grp.code, g, feats)
    fixed = _fixed_from_prior(grp.code, g, prior_side, grp.infos, "side")
    explicit = bool(cfg.test_participants)
    forced_test = np.zeros(g, bool)
    if explicit:
        tp = set(cfg.test_participants)
        for i, gi in enumerate(grp.infos):
            inside = [p for p in gi.participants if p in tp]
            if inside and len(inside) < len(gi.participants):
                others = [p for p in gi.participants if p not in tp]
                link = "environments " + ", ".join(gi.environments) if "environment" in cfg.by else "shared sessions"
                raise _Infeasible(f"test participants {', '.join(inside)} share {link} with {', '.join(others[:MAX_LISTED])}")
            forced_test[i] = bool(inside)
    tagged = np.zeros(g, bool)
    if cfg.test_tags:
        hit = np.array([v is not None for v in tag_hit])
        tagged[np.unique(grp.code[hit])] = True
        if explicit and (tagged & ~forced_test).any():
            extra = [grp.infos[i].name for i in np.flatnonzero(tagged & ~forced_test)]
            raise SplitError(f"--test-tags {','.join(cfg.test_tags)} occur in groups outside --test-participants: "
                             f"{', '.join(extra[:MAX_LISTED])}; name them too, or drop those tags")
        if tagged.any() and not explicit:
            notes.append(f"groups sent to test by --test-tags: {', '.join(grp.infos[i].name for i in np.flatnonzero(tagged)[:MAX_LISTED])}")
    forced = forced_test | tagged
    clash = forced & (fixed >= 0) & (fixed != 2)
    if clash.any():
        raise SplitError(f"the existing split has {grp.infos[int(np.flatnonzero(clash)[0])].name} outside test; pass --rebuild")
    fixed = np.where(forced, 2, fixed)
    counts = _targets(cfg, g, int(forced.sum()), explicit)
    what = "groups" if "environment" in cfg.by else "participants" if "participant" in cfg.by else "sessions"
    if counts[0] < 1 or (cfg.val_fraction and counts[1] < 1):
        if tagged.all():
            raise SplitError(f"--test-tags {','.join(cfg.test_tags)} occur in every group ({g}); nothing is left for "
                             "training. Tag whole sessions of a few participants instead")
        raise _Infeasible(_need_message(cfg, g, what) + (
            f": {'+'.join(grp.infos[0].participants)} and environments {', '.join(grp.infos[0].environments)} are linked"
            if g == 1 and "environment" in cfg.by else ""))
    if explicit or not cfg.effective_test_fraction:
        test_share = X[forced, 0].sum() / X[:, 0].sum()
    else:
        test_share = cfg.effective_test_fraction
    frac = np.array([1.0 - test_share - cfg.val_fraction, cfg.val_fraction, test_share])
    if frac[0] <= 0:
        raise SplitError(f"the test side already holds {test_share:.0%} of the samples; nothing left for train/val")
    names = [gi.name for gi in grp.infos]
    side = _assign.assign(X, _scale(X, cfg.balance), frac, counts, fixed, _assign.seeded_order(names, cfg.seed))
    for s in (0, 2):
        if counts[s] and not (side == s).any():
            raise _Infeasible(_need_message(cfg, g, what))
    return side


def _assign_folds(grp: _Groups, feats, side_of_group, ids, prior, cfg: SplitConfig) -> np.ndarray:
    g = len(grp.infos)
    out = np.full(g, -1, np.int64)
    cand = np.flatnonzero(side_of_group == 0)
    names = [grp.infos[i].name for i in cand]
    prior_fold = np.full(len(ids), -1, np.int64)
    if prior is not None and "fold" in prior:
        pos = pd.Index(prior["sample_id"].astype(str)).get_indexer(ids)
        f = pd.to_numeric(prior["fold"], errors="coerce").to_numpy(float)
        have = pos >= 0
        vals = np.full(len(ids), np.nan)
        vals[have] = f[pos[have]]
        prior_fold = np.where(np.isfinite(vals), vals, -1).astype(np.int64)
    fixed_all = _fixed_from_prior(grp.code, g, prior_fold, grp.infos, "fold")
    if cfg.leave_one_out:
        nxt = int(fixed_all.max()) + 1 if (fixed_all >= 0).any() else 0
        for i in sorted(cand, key=lambda i: grp.infos[i].name):
            if fixed_all[i] >= 0:
                out[i] = fixed_all[i]
            else:
                out[i], nxt = nxt, nxt + 1
        if len(cand) < 2:
            raise SplitError(f"leave-one-out needs at least 2 training groups, have {len(cand)}")
        return out
    k = int(cfg.folds or 0)
    if len(cand) < k:
        raise SplitError(f"--folds {k} needs at least {k} training groups, have {len(cand)}")
    X = _feature_matrix(grp.code, g, feats)[cand]
    counts = np.array([len(cand) // k + (1 if j < len(cand) % k else 0) for j in range(k)])
    fixed = np.where(fixed_all[cand] < k, fixed_all[cand], -1)
    fold = _assign.assign(X, _scale(X, cfg.balance), np.full(k, 1.0 / k), counts, fixed,
                          _assign.seeded_order(names, cfg.seed))
    out[cand] = fold
    return out


def _label_order(name: str) -> tuple[int, str]:
    return (SIDES.index(name), "") if name in SIDES else (0, name)


def _label_name(label: int) -> str:
    return SIDES[label] if label < 3 else f"train fold {label - 3}"


def _environment_sides(grp: _Groups, label_of_group, prior_label) -> tuple[np.ndarray, dict[str, str]]:
    """--drop-crossing: each environment goes to the side (or, with folds, the fold) holding most of
    its samples; labels 0-2 are the sides, 3 + k fold k of train."""
    side = label_of_group[grp.code]
    n_e = len(grp.environments)
    L = int(max(int(label_of_group.max()), int(prior_label.max()) if len(prior_label) else 0, 2)) + 1
    counts = np.zeros((n_e, L))
    np.add.at(counts, (grp.e_code, side), 1.0)
    prior_counts = np.zeros((n_e, L))
    have = prior_label >= 0
    np.add.at(prior_counts, (grp.e_code[have], prior_label[have]), 1.0)
    env_side = np.argmax(counts, axis=1)
    had = prior_counts.sum(1) > 0
    env_side[had] = np.argmax(prior_counts[had], axis=1)
    for s in [2, 1, 0, *range(3, L)]:  # every side (and fold) with participants needs an environment
        if not (side == s).any() or (env_side == s).any():
            continue
        movable = [e for e in range(n_e) if not had[e] and (env_side == env_side[e]).sum() > 1 and counts[e, s] > 0]
        if not movable:
            raise SplitError(f"--drop-crossing: no environment can be given to {_label_name(s)} "
                             f"({n_e} environments); record more environments" + (" or use fewer --folds" if s >= 3 else ""))
        e = max(movable, key=lambda e: (counts[e, s], -e))
        env_side[e] = s
    keep = env_side[grp.e_code] == side
    return keep, {str(grp.environments[e]): _label_name(int(env_side[e])) for e in range(n_e)}


def _per_label(lab: np.ndarray, L: int, f: _SampleFeatures) -> dict[str, np.ndarray]:
    """Counts per label (side or fold; -1 = not counted), each (L,) or (L, bins), by bincount."""
    ok = lab >= 0
    li = lab[ok]

    def bc(mask: np.ndarray | None) -> np.ndarray:
        w = None if mask is None else mask[ok].astype(float)
        return np.bincount(li, weights=w, minlength=L).astype(np.int64)

    def hist(b: np.ndarray, nb: int) -> np.ndarray:
        m = ok & (b >= 0)
        return np.bincount(lab[m] * nb + b[m], minlength=L * nb).reshape(L, nb)

    return {"samples": bc(None), "S": bc(f.S), "H": bc(f.H), "P": bc(f.P), "pointing_yes": bc(f.H & f.yes),
            "pointing_no": bc(f.H & ~f.yes), "distance": hist(f.dist_bin, len(DISTANCE_BINS_M) - 1),
            "yaw": hist(f.yaw_bin, len(YAW_BINS_DEG) - 1)}


def _distinct(lab: np.ndarray, L: int, code: np.ndarray, n: int) -> list[np.ndarray]:
    """Per label, the sorted distinct values of ``code`` (0 <= code < n) among its samples."""
    ok = lab >= 0
    seen = np.bincount(lab[ok].astype(np.int64) * n + code[ok], minlength=L * n).reshape(L, n) > 0
    return [np.flatnonzero(row) for row in seen]


def _stats(grp: _Groups, f: _SampleFeatures, keep, side_code, fold_code, cfg) -> dict[str, Any]:
    def blocks(lab: np.ndarray, L: int) -> list[dict[str, Any]]:
        c = _per_label(lab, L, f)
        parts = _distinct(lab, L, grp.p_code, len(grp.participants))
        envs = _distinct(lab, L, grp.e_code, len(grp.environments))
        sess = _distinct(lab, L, grp.s_code, int(grp.s_code.max()) + 1 if len(grp.s_code) else 1)
        gs = _distinct(lab, L, grp.code, len(grp.infos))
        return [{
            **{k: int(c[k][i]) for k in ("samples", "S", "H", "P", "pointing_yes", "pointing_no")},
            "groups": len(gs[i]), "participants": [str(v) for v in grp.participants[parts[i]]],
            "environments": [str(v) for v in grp.environments[envs[i]]], "sessions": len(sess[i]),
        } for i in range(L)]

    out: dict[str, Any] = {"sides": dict(zip(SIDES, blocks(np.where(keep, side_code, -1), len(SIDES))))}
    if cfg.cross_validation:
        lab = np.where(keep, fold_code, -1)
        L = int(lab.max()) + 1 if (lab >= 0).any() else 0
        out["folds"] = {str(k): b for k, b in enumerate(blocks(lab, L)) if b["samples"]}
    return out


def _dist(counts: np.ndarray) -> np.ndarray:
    t = counts.sum(-1, keepdims=True)
    return np.divide(counts, t, out=np.zeros(counts.shape, float), where=t > 0)


def _balance(f: _SampleFeatures, keep, side_code, cfg, labels: tuple[str, ...] = SIDES) -> dict[str, Any]:
    """How far each side's (or fold's) mix is from the whole split's, in percentage points."""
    lab = np.where(keep & (side_code >= 0), side_code, -1)
    c = _per_label(lab, len(labels), f)
    n = c["samples"]

    def mixes(idx: np.ndarray | slice) -> dict[str, np.ndarray]:
        tot = np.maximum(np.atleast_1d(n[idx].sum(0) if isinstance(idx, slice) else n[idx]), 1)[..., None]
        get = (lambda a: a.sum(0)) if isinstance(idx, slice) else (lambda a: a[idx])
        return {
            "sets": np.stack([get(c["S"]), get(c["H"]), get(c["P"])], -1) / tot,
            "pointing": _dist(np.stack([get(c["pointing_yes"]), get(c["pointing_no"])], -1)),
            "distance": _dist(get(c["distance"])),
            "yaw": _dist(get(c["yaw"])),
        }

    whole = {k: np.ravel(v) for k, v in mixes(slice(None)).items()}
    have = {"pointing": c["H"], "distance": c["P"], "yaw": c["P"]}
    by_side: dict[str, dict[str, float]] = {}
    worst = {k: 0.0 for k in whole}
    present = np.flatnonzero(n > 0)
    per = mixes(present)
    for j, i in enumerate(present.tolist()):
        by_side[labels[i]] = {}
        for k in whole:
            if k in have and not have[k][i]:
                gap = 100.0 if whole[k].sum() else 0.0
            else:
                gap = float(np.abs(per[k][j] - whole[k]).max() * 100)
            by_side[labels[i]][k] = round(gap, 3)
            worst[k] = max(worst[k], gap)
    return {"max_pp": {k: round(v, 3) for k, v in worst.items()}, "by_side": by_side,
            "whole": {k: [round(float(x), 5) for x in v] for k, v in whole.items()},
            "features": {"sets": ["S", "H", "P"], "pointing": ["yes", "no"],
                         "distance": _bin_labels(DISTANCE_BINS_M, ""), "yaw": _bin_labels(YAW_BINS_DEG, "")}}
