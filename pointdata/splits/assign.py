"""Group-to-side assignment: greedy best fit in a seeded order, then improving swaps.

The cost is StratifiedGroupKFold's idea with unequal targets: side ``k`` should hold the fraction
``frac[k]`` of every feature's total (samples, S/H/P members, pointing yes/no, distance and yaw
bins). For a feature matrix ``X`` (groups x features), side sums ``C`` (sides x features) and
targets ``T = frac[:, None] * X.sum(0)``::

    cost = sum_k sum_f scale_f * (C[k, f] - T[k, f]) ** 2,   scale_f = weight_f / total_f ** 2

Group counts per side are fixed (``caps``), so a swap of two groups keeps them. Everything is
numpy arithmetic over an order given by sha256 of the group names: no Python ``hash()``, no set
order, no global random state; cost changes are rounded to 1e-9 of the cost before they are
compared, so the same input gives the same assignment on any machine.
"""

from __future__ import annotations

import hashlib

import numpy as np

MAX_SWAPS = 1000
MAX_REFINE_GROUPS = 4000  # above this the G x G swap search is skipped (greedy only)


def seeded_order(names: list[str], seed: int) -> np.ndarray:
    """Indices of ``names`` sorted by sha256("<seed>:<name>"): a seeded shuffle stable across machines."""
    keys = [hashlib.sha256(f"{seed}:{n}".encode()).hexdigest() for n in names]
    return np.array(sorted(range(len(names)), key=lambda i: (keys[i], names[i])), dtype=np.int64)


def cost(X: np.ndarray, scale: np.ndarray, frac: np.ndarray, side: np.ndarray) -> float:
    C = side_sums(X, side, len(frac))
    T = frac[:, None] * X.sum(0)[None, :]
    return float((scale * (C - T) ** 2).sum())


def side_sums(X: np.ndarray, side: np.ndarray, k: int) -> np.ndarray:
    C = np.zeros((k, X.shape[1]))
    ok = side >= 0
    np.add.at(C, side[ok], X[ok])
    return C


def assign(X: np.ndarray, scale: np.ndarray, frac: np.ndarray, counts: np.ndarray, fixed: np.ndarray,
           order: np.ndarray, *, refine: bool = True) -> np.ndarray:
    """Side index per group (shape (G,)).

    ``X`` (G, F) features, ``scale`` (F,), ``frac`` (K,) target shares, ``counts`` (K,) target
    number of groups per side, ``fixed`` (G,) a side index or -1 for a free group, ``order`` the
    greedy order. Fixed groups keep their side; free groups fill what is left of ``counts``.
    """
    k = len(frac)
    side = fixed.astype(np.int64).copy()
    free = side < 0
    have = np.bincount(side[~free], minlength=k) if (~free).any() else np.zeros(k, np.int64)
    caps = np.maximum(np.asarray(counts, np.int64) - have, 0)
    n_free = int(free.sum())
    while caps.sum() < n_free:  # more free groups than room left: give the extra to the largest deficit
        deficit = frac * len(side) - (have + caps)
        caps[int(np.argmax(deficit))] += 1
    T = frac[:, None] * X.sum(0)[None, :]
    C = side_sums(X, side, k)
    q = _quantum(scale, T)
    for g in order:
        if side[g] >= 0:
            continue
        x = X[g]
        delta = np.round(((2.0 * (C - T) + x) * x * scale).sum(1) / q)
        delta[caps <= 0] = np.inf
        s = int(np.argmin(delta))
        side[g] = s
        C[s] += x
        caps[s] -= 1
    if refine and 2 <= n_free <= MAX_REFINE_GROUPS:
        side = _swap_refine(X, scale, T, side, free)
    return side


def _quantum(scale: np.ndarray, T: np.ndarray) -> float:
    """Cost changes are compared in units of 1e-9 of the initial cost, so that last-bit differences
    between BLAS / SIMD builds cannot flip a decision (ties go to the lowest index)."""
    return 1e-9 * max(1e-300, float((scale * T ** 2).sum()))


def _swap_refine(X: np.ndarray, scale: np.ndarray, T: np.ndarray, side: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Apply the best cost-lowering swap of two free groups on different sides until none lowers it."""
    side = side.copy()
    C = side_sums(X, side, T.shape[0])
    sX = X * scale
    Q = (sX * X).sum(1)
    XX = sX @ X.T
    pair_term = Q[:, None] + Q[None, :] - 2.0 * XX  # sum_f s (X_b - X_a)^2
    blocked = ~(free[:, None] & free[None, :])
    q = _quantum(scale, T)
    for _ in range(MAX_SWAPS):
        Es = (C - T)[side]
        M = sX @ Es.T  # M[i, j] = sum_f s X_i E_side(j)
        d = np.diag(M)
        delta = np.round(2.0 * (M.T + M - d[None, :] - d[:, None] + pair_term) / q)
        delta[blocked | (side[:, None] == side[None, :])] = np.inf
        best = int(np.argmin(delta))
        if not delta.flat[best] < 0:
            break
        a, b = divmod(best, len(side))
        D = X[b] - X[a]
        C[side[a]] += D
        C[side[b]] -= D
        side[a], side[b] = side[b], side[a]
    return side
