"""Estimate the camera time shift (latency + clock offset) and clock drift from the data itself.

Convention (docs/CONVENTIONS.md "Time alignment"): a frame stamped ``t_stamp`` (camera clock) was
exposed at ``t = t_stamp - latency_s - clock_offset_s`` in the MoCap clock. The two constants
enter only as their sum, the *shift* ``s = latency_s + clock_offset_s``; from one camera and one
MoCap stream only ``s`` can be measured (see :func:`resolve_sync` for how "auto" on one or both
keys is resolved). With drift, ``s(t_stamp) = s0 + drift_ppm * 1e-6 * (t_stamp - t_ref)``.

Methods (docs/sync.md), tried in turn (:data:`METHOD`); the first whose estimate passes its gates wins:

- **hand** (shape-free, primary): the MoCap says where the hand is in the image (the fingertip and a
  point ``HAND_BACK_M`` (10 cm) back along the finger axis, projected through the intrinsics and the
  calibration). Between two frames the image changes between the arm's two positions whatever its
  width, colour, sleeve or elbow; across the hand's line the centroid of that change is where the hand
  was half-way between the exposures. Frames are brightness-normalised (auto-exposure steps cancel) and
  the previous one is warped by the camera's MoCap rotation. For a candidate shift ``s`` the signed
  distances of the centroids from the hand's line predicted at ``t_mid - s`` are a constant plus noise
  at the true shift and follow the hand's motion elsewhere. Two streaming passes (a wide band over the
  whole range with a truncated cost, then a tight band and least squares), any number of candidates.
- **arm** (:mod:`pointdata.sync.arm`, the estimator before issue 12): a drawn 0.5 m capsule's
  predicted change correlated with the frame difference; it assumes an extended arm, so it is trusted
  only behind the same bootstrap gates, and, where the hand method's refused fit of the take has agreeing
  draws, only inside that fit's 95 % interval (:func:`_check_shape_free`, ``ARM_CROSS_CHECK``). Where it
  fails its precision gate, its fit and the hand method's are combined when they agree, and the
  combination is judged as one fit (method "hand+arm", :func:`_joint`, ``JOINT_MAX_CI_S``).
- "diff", "flow", "flow+diff": correlation of the image motion in an ROI following the hand with the
  MoCap-predicted motion; kept for the comparison in docs/sync.md, not used by default.

Confidence (:mod:`pointdata.sync.gates`): every sum is kept per ``BLOCK_S`` block; a block bootstrap over the blocks with motion
says whether the pieces of the take agree (``MIN_STABLE`` of the draws within ``JUMP_S``),
and a 95 % half-width (``ci_s``) must be under ``MAX_CI_S`` (hand) / ``ARM_MAX_CI_S`` (arm) /
``JOINT_MAX_CI_S`` (hand+arm);
these thresholds are set on the zoo of tests/zoo.py so that an estimate is within 5 ms or refused.
The motion gate counts seconds of informative motion (the hand faster than ``MIN_SPEED_RAD_S``
in the image) over the whole window. A drift is claimed only when significant (``DRIFT_MIN_SIGMAS``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Callable, Iterable

import numpy as np

from ..errors import SyncError
from ..session import Session, SyncConfig
from ..sources.base import Frame, PoseTrack
from .centroid import jackknife
from .correlation import interior_peak, peak, robust_scale
from .evidence import Evidence, measure_evidence
from .gates import (
    ADVICE,
    ARM_CHECK_WIDEN,
    ARM_CROSS_CHECK,
    ARM_JACKKNIFE,
    ARM_JACKKNIFE_MOTION_S,
    ARM_STEP_S,
    BLOCK_S,
    BAND_AGREE_SIGMAS,
    BAND_SLOPE_MAX,
    BAND_SLOPE_STEP_S,
    BAND_CHECK,
    COMBINED_MAX_CI_S,
    JACKKNIFE_MOTION_S,
    JOINT_MAX_CI_S,
    SPLIT_CHECK,
    SPLIT_FIRST,
    BOOTSTRAP,
    DRIFT_MIN_CHANGE_S,
    DRIFT_MIN_SIGMAS,
    GRID_STEP_S,
    JUMP_S,
    MIN_FRAMES,
    MIN_MOTION_S,
    MIN_SPEED_RAD_S,
    MIN_STABLE,
    MIN_WINDOW_BLOCKS,
    PRECISE_MIN_STABLE,
    RECENTRE_PASSES,
    WIDENED_CHECKS,
    RECENTRE_TOL_S,
    OFFSET_AGREE_S,
    ROBUST_AGREE_S,
    SECOND_PEAK_RATIO,
    WINDOW_BOOTSTRAP,
    WINDOW_MIN_SE_S,
    WINDOW_S,
    auto_keys,
    default_search,
    max_ci_s,
    min_peak_r,
    refusal,
)
from .hand_track import HandTrack
from .methods import FineFit, WideCurve, method_named

NO_CHANGE = ("no image change stands out from the noise where the MoCap puts the hand (the arm about as bright as "
             "what is behind it, hidden, or still)")  # (the take has informative motion in view: _open_take)
METHOD = "hand,arm,hand-connected"  # methods tried in turn: "hand" (centroid across the hand's line), "arm" (drawn arm,
# or where it is too imprecise, combined with the hand fit: the estimate's method then reads "hand+arm"),
# "hand-connected" (the hand method on only the change connected to the hand's line, gates.CONNECTED_LINE_SHARE; issue
# 12's twenty-third round); for the comparison in docs/sync.md also "diff", "flow", "flow+diff" (correlation of ROI
# motion with MoCap motion)

@dataclass(frozen=True)
class SyncEstimate:
    """What :func:`estimate_shift` found. Times in seconds; ``window_ns`` in camera-clock stamps."""

    shift_s: float  # latency_s + clock_offset_s (at t_ref_ns when a drift is applied)
    drift_ppm: float  # slope of the window estimates (reported; applied only when drift_applied)
    t_ref_ns: int  # the first frame's stamp
    peak_r: float  # correlation of image and MoCap motion at the peak
    contrast: float  # peak_r minus the median correlation over the searched range
    sharpness: float  # 1 - r(one frame period from the peak) / peak_r
    spread_s: float  # robust spread (1.4826 MAD) of the per-window estimates
    window_ns: tuple[int, int]  # first and last stamp used
    frames_used: int
    search_s: tuple[float, float]
    windows: list[dict] = field(default_factory=list)  # per window: start_ns, end_ns, shift_s, peak_r
    drift_applied: bool = False
    drift_detected: bool = False
    ci_s: float = float("nan")  # 95 % half-width of the shift
    stable: float = float("nan")  # share of bootstrap draws within JUMP_S of the shift
    motion_s: float = float("nan")  # seconds of informative motion in the window used
    second_peak_ratio: float = float("nan")  # best other peak / best peak (wide ROI)
    method: str = METHOD
    drift_se_ppm: float = float("nan")  # standard error of the drift fit
    band_m: float = float("nan")  # hand method: radius of the band around the hand segments whose fit was kept
    combined_band_m: float = float("nan")  # hand method: the other band whose fit was combined with it (NaN: none)
    combined_split: bool = False  # hand method: the fit combined with the split-centroid fit of the same band
    hand_shift_s: float = float("nan")  # arm and hand+arm: the refused hand fit checked against (ARM_CROSS_CHECK) or
    # combined with (JOINT_MAX_CI_S) ...
    hand_ci_s: float = float("nan")  # ... its 95 % half-width ...
    hand_stable: float = float("nan")  # ... and its share of agreeing bootstrap draws ...
    hand_band_slope: float = float("nan")  # ... and its band slope (as band_slope: 0 where its half-width was not
    # widened, for it failed the precision gate before; NaN with BAND_SLOPE_STEP_S 0)
    robust_shift_s: float = float("nan")  # hand method: the same frames' shift under Tukey's biweight (ROBUST_AGREE_S)
    offset_free_shift_s: float = float("nan")  # hand method: the same frames' shift with the arm's offset from the
    # finger axis taken as 0 (OFFSET_AGREE_S)
    offset_px: float = float("nan")  # hand method: that offset as fitted with the shift
    jackknife_ci_s: float = float("nan")  # hand and arm methods: the 95 % half-width with each 0.5 s piece left out
    # in turn (JACKKNIFE_MOTION_S: gated on takes with less motion than that; the arm's where it stands alone,
    # ARM_JACKKNIFE; NaN for hand+arm and for the arm with a drift applied)
    arm_alone: bool = False  # arm method: no shape-free hand fit to check it against (ARM_CROSS_CHECK), or its shift
    # between that fit's interval and the widened one (arm_outside_hand): it stood alone
    arm_outside_hand: bool = False  # arm method: its shift outside the hand fit's own 95 % interval but inside it
    # widened ARM_CHECK_WIDEN times, so the hand fit was no evidence either way: it stood alone (arm_alone)
    hand_biased: str = ""  # arm method: the hand gate that refused the take's hand fit as biased ("biweight", "offset";
    # then the arm was not checked against it), else ""
    arm_shift_s: float = float("nan")  # method "hand+arm": the arm method's own shift and 95 % half-width, combined with
    arm_ci_s: float = float("nan")  # the hand fit's (hand_shift_s, hand_ci_s) (JOINT_MAX_CI_S)
    arm_radius_m: float = float("nan")  # arm and hand+arm: the radius of the arm method's capsule (ARM_RADII_M)
    wide_shift_s: float = float("nan")  # the wide pass's shift over the whole search range, around which the fine pass
    # was first drawn
    band_slope: float = float("nan")  # hand method: how far the fit's shift moves per unit its band's centre moves
    # (BAND_SLOPE_STEP_S; ci_s and jackknife_ci_s are widened by 1 / (1 - this)); NaN where not measured
    band_centre_s: float = float("nan")  # hand method: the shift the kept fit's band was drawn around (the wide pass's,
    # or after RECENTRE_PASSES the fit's own shift of the pass before, within RECENTRE_TOL_S of the estimate's when
    # the re-centring settled)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["window_ns"] = list(self.window_ns)
        d["search_s"] = list(self.search_s)
        return d

    def summary(self) -> str:
        drift = ""
        if self.drift_applied or self.drift_detected:
            drift = f", drift {self.drift_ppm:+.0f} ppm ({'applied' if self.drift_applied else 'detected, not applied'})"
        return (f"shift {self.shift_s * 1000:.1f} ms (latency + offset) +- {self.ci_s * 1000:.1f} ms (95 %), peak r "
                f"{self.peak_r:.3f}, {self.motion_s:.1f} s of motion, spread over {len(self.windows)} windows "
                f"{self.spread_s * 1000:.1f} ms{drift}, {self.frames_used} frames")


@dataclass
class Take:
    """The frames and MoCap an estimate is made from: the window used, its motion, the search range."""

    session: Session
    camera: PoseTrack
    finger: PoseTrack
    frames: Callable[[], Iterable[Frame]]
    hand: HandTrack
    keys: str  # the [sync] keys estimated, for refusals
    lo: float  # search range of the shift, s
    hi: float
    stamps: np.ndarray  # the window's frame stamps (camera clock, ns)
    a_ns: int  # the window, inclusive
    b_ns: int
    moving: np.ndarray  # (len(stamps) - 1,) frame intervals with informative motion
    motion_s: float  # seconds of informative motion
    hand_fit: "_Fit | None" = None  # the hand method's last fit of this take (shift, agreement, half-width), refused or
    # not; the arm method is checked against it (ARM_CROSS_CHECK)
    hand_biased: str = ""  # the hand gate that found that fit biased ("biweight", "offset"): then it is no reference
    hand_candidate: tuple | None = None  # the hand method's fine candidate of that fit (JOINT_MAX_CI_S) ...
    hand_peak_ok: bool = False  # ... and whether it passed the edge, fit and ambiguity gates
    centroids: dict = field(default_factory=dict, init=False, repr=False, compare=False)  # the hand method's centroid
    # passes made on this take, by (centre, band, split): the re-centring, the band slope and the widened checks draw
    # the same band again (CentroidMethod.fine); a new take (another window) starts empty

    @property
    def hand_inside(self) -> bool:
        """The hand fit's peak inside its grid."""
        c = self.hand_candidate
        return c is not None and 0 < c[4] < len(c[0].grid) - 1

    @property
    def t0(self) -> int:
        return int(self.stamps[0])

    @property
    def period(self) -> float:
        return float(np.median(np.diff(self.stamps))) / 1e9

    @property
    def n_blocks(self) -> int:
        return int((self.stamps[-1] - self.t0) / 1e9 // BLOCK_S) + 1

    def keep(self, t: int) -> bool:
        return self.a_ns <= t <= self.b_ns

    def block_of(self, t: int) -> int:
        return int(min(self.n_blocks - 1, max(0, (t - self.t0) / 1e9 // BLOCK_S)))

    def motion_blocks(self) -> np.ndarray:
        """The bootstrap blocks that hold informative motion."""
        return np.unique(((self.stamps[1:][self.moving] - self.t0) / 1e9 // BLOCK_S).astype(int))

    def refuse(self, why: str) -> SyncError:
        return refusal(self.session, self.keys, why)


def _open_take(session: Session, camera: PoseTrack, finger: PoseTrack, frames: Callable[[], Iterable[Frame]],
               search_s: tuple[float, float] | None, time_range_s: tuple[float, float] | None) -> Take:
    """The window to estimate from; refuses too few frames and too little informative motion (the same for
    every method)."""
    keys = auto_keys(session.sync)
    lo, hi = search_s if search_s is not None else default_search(session.sync)
    if not hi > lo:
        raise SyncError(f"search range [{lo}, {hi}] is empty", path=session.directory / "session.toml", item="sync.search_s")
    hand = HandTrack(session, camera, finger)
    stamps = np.array([f.t_ns for f in frames()], np.int64)
    if len(stamps) < 2:
        raise refusal(session, keys, f"only {len(stamps)} frames")
    t_first = int(stamps[0])
    if time_range_s is not None:
        a_ns, b_ns = (t_first + int(round(v * 1e9)) for v in time_range_s)
        stamps = stamps[(stamps >= a_ns) & (stamps <= b_ns)]
    else:
        a_ns, b_ns = t_first, int(stamps[-1])
    if len(stamps) < MIN_FRAMES:
        where = f" in the sync window {list(time_range_s)} s" if time_range_s is not None else ""
        raise refusal(session, keys, f"only {len(stamps)} frames{where} (at least {MIN_FRAMES} needed)")
    moving, motion_s = _informative_motion(hand, stamps, lo, hi)
    if motion_s < MIN_MOTION_S:
        raise refusal(session, keys, f"too little finger motion in view ({motion_s:.1f} s faster than "
                                     f"{MIN_SPEED_RAD_S} rad/s in the image, need {MIN_MOTION_S} s)")
    return Take(session, camera, finger, frames, hand, keys, float(lo), float(hi), stamps, a_ns, b_ns, moving, motion_s)


def _informative_motion(hand: HandTrack, stamps: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, float]:
    """Frame intervals in which the hand is in the image (its tip, its back point or the middle of the two: a fingertip
    just out of the frame leaves the hand's motion in view) and the fingertip moves faster than MIN_SPEED_RAD_S, and
    their seconds (taken at the middle of the search range; the speed barely depends on the shift)."""
    uv, _ = hand.at(stamps.astype(float) - 0.5 * (lo + hi) * 1e9)
    tip = uv[:, 0]
    dt = np.diff(stamps / 1e9)
    speed = np.linalg.norm(np.diff(tip, axis=0), axis=1) / dt / hand.fx  # rad/s in the image

    def seen(p: np.ndarray) -> np.ndarray:
        return (p[1:, 0] > 0) & (p[1:, 0] < hand.width) & (p[1:, 1] > 0) & (p[1:, 1] < hand.height)

    inside = seen(tip) | seen(uv[:, 1]) | seen(0.5 * (uv[:, 0] + uv[:, 1]))
    moving = np.isfinite(speed) & inside & (speed > MIN_SPEED_RAD_S)
    return moving, float(np.sum(dt[moving]))


def _second_peak(wide: WideCurve, i1: int, period: float) -> float:
    """The best other local peak of the wide curve (>= 2 frame periods from the best), as a fraction of the
    best, both measured above the curve's median."""
    r1, grid = wide.r, wide.grid
    far = np.abs(grid - grid[i1]) >= 2 * period
    loc = np.r_[False, (r1[1:-1] >= r1[:-2]) & (r1[1:-1] >= r1[2:]), False] & far & np.isfinite(r1)
    base = float(np.nanmedian(r1))
    return float((np.nanmax(r1[loc]) - base) / (r1[i1] - base)) if loc.any() and r1[i1] > base else 0.0


def _ambiguity(take: Take, wide: WideCurve, s1: float) -> float | None:
    """How often a block-bootstrap draw of the wide curve peaks >= 2 frame periods from ``s1``, scaled so that
    10 % elsewhere reads as 1.0 (a second peak as high as the best); None for methods without a block score."""
    if wide.score is None:
        return None
    rng = np.random.default_rng(1)
    pres = np.intersect1d(np.unique(wide.blocks), take.motion_blocks())
    if not len(pres):
        return None
    pk = bootstrap_shifts(wide.score, wide.grid, pres, rng)
    return float(np.mean(~(np.abs(pk - s1) <= 2 * take.period))) * 10


def bootstrap_shifts(score, grid: np.ndarray, present: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The peaks of ``BOOTSTRAP`` block-bootstrap draws of ``score`` over ``grid``, each resampling the blocks
    ``present`` with replacement (NaN where a draw has no peak): for the wide curve's ambiguity and a fine fit's
    agreement and half-width (tests/bench/hand_fits.py draws a fit's again)."""
    return np.asarray([peak(grid, score(rng.choice(present, len(present), replace=True)))[0] for _ in range(BOOTSTRAP)])


def _confidence(fit: FineFit, score, grid: np.ndarray, at: float, present: np.ndarray, rng: np.random.Generator,
                slope: float = 0.0) -> tuple[float, float]:
    """(share of bootstrap draws within JUMP_S of ``at``, 95 % half-width) of the shift."""
    boots = bootstrap_shifts(score, grid, present, rng)
    dev = np.abs(boots - at)
    share = float(np.mean(np.isfinite(boots) & (dev <= JUMP_S)))  # draws that stay at this peak
    return share, float(fit.half_width(at, present, slope, dev))


def _check_peak(take: Take, method: str, shift: float, j: int, grid: np.ndarray, r_wide: float, second: float) -> None:
    """The edge, fit and ambiguity gates."""
    lo, hi, period = take.lo, take.hi, take.period
    if shift <= lo + period / 2 or shift >= hi - period / 2 or j in (0, len(grid) - 1):
        raise take.refuse(f"the best shift {shift:.3f} s is on the edge of the search range "
                          f"[{lo:.3f}, {hi:.3f}] s (set [sync] search_s to widen it)")
    need = min_peak_r(method)
    if not r_wide >= need:
        raise take.refuse(f"the image does not change where and when the MoCap says the hand moves "
                          f"(peak r {r_wide:.3f}, need {need})")
    if second >= SECOND_PEAK_RATIO:
        raise take.refuse(f"two shifts explain the images about equally well (second peak {second:.2f} of the best)")


class _Windows:
    """The take cut into windows of about ``window_s`` (at least 3); per window a shift and its standard error."""

    def __init__(self, take: Take, fit: FineFit, present: np.ndarray, rng: np.random.Generator, window_s: float):
        stamps = take.stamps
        self.n = int(max(3, min(200, round((stamps[-1] - stamps[0]) / 1e9 / window_s))))
        self.edges = np.linspace(stamps[0], stamps[-1] + 1, self.n + 1)
        centres = take.t0 + (np.arange(fit.n_blocks) + 0.5) * BLOCK_S * 1e9
        self.win_of_blk = np.clip(np.searchsorted(self.edges, centres, side="right") - 1, 0, self.n - 1)
        self.present, self.rng, self.t0 = present, rng, take.t0

    def estimates(self, score, grid: np.ndarray) -> list[dict]:
        out = []
        for k in range(self.n):
            bl = np.flatnonzero(self.win_of_blk == k)
            bl = bl[np.isin(bl, self.present)]
            if len(bl) < MIN_WINDOW_BLOCKS:  # a window with one burst of motion always "agrees" with itself
                continue
            rw = score(bl)
            sw, jw = peak(grid, rw)
            if jw <= 0 or jw >= len(grid) - 1:
                continue
            bw = np.array([peak(grid, score(self.rng.choice(bl, len(bl))))[0] for _ in range(WINDOW_BOOTSTRAP)])
            if np.isnan(bw).mean() > 0.1:
                continue
            out.append({"start_ns": int(self.edges[k]), "end_ns": int(self.edges[k + 1]), "shift_s": sw,
                        "peak_r": float(rw[jw]), "se_s": max(float(np.nanstd(bw)), WINDOW_MIN_SE_S)})
        return out


def _spread(values: np.ndarray) -> float:
    """Robust spread (1.4826 MAD); NaN under 2 values."""
    return robust_scale(values) if len(values) >= 2 else float("nan")


def _fit_line(wins: list[dict], t0: int) -> tuple[float, float, float, float]:
    """Weighted line through the window estimates: (slope, shift at t0, slope's standard error, time span used);
    windows over 4 sigma off the first line are left out once."""
    tc = np.array([(w["start_ns"] + w["end_ns"]) / 2 - t0 for w in wins]) / 1e9
    y = np.array([w["shift_s"] for w in wins])
    sd = np.array([w["se_s"] for w in wins])
    keep = np.ones(len(y), bool)
    for _ in range(2):
        x = np.column_stack([tc, np.ones_like(tc)])[keep]
        wt = 1.0 / sd[keep] ** 2
        cov = np.linalg.inv(x.T @ (x * wt[:, None]))
        slope, icpt = cov @ (x.T @ (wt * y[keep]))
        resid = y - (slope * tc + icpt)
        chi = float(np.sum(wt * resid[keep] ** 2) / max(1, keep.sum() - 2))
        se = float(np.sqrt(cov[0, 0] * max(1.0, chi)))
        new_keep = np.abs(resid) <= 4 * sd * np.sqrt(max(1.0, chi))
        if new_keep.sum() < 3 or (new_keep == keep).all():
            break
        keep = new_keep
    return float(slope), float(icpt), se, float(tc[keep][-1] - tc[keep][0])


@dataclass
class _Fit:
    """The shift and its confidence, with the drift as claimed (and applied) or not."""

    shift: float
    stable: float
    ci: float
    windows: list[dict]
    spread: float
    drift_ppm: float = 0.0
    drift_se_ppm: float = float("nan")
    detected: bool = False
    applied: bool = False


def _drift(take: Take, method: str, fit: FineFit, wins: _Windows, present: np.ndarray, rng: np.random.Generator,
           cur: _Fit) -> _Fit:
    """Claim a drift when the window estimates' line is significant and one constant shift fails its gates;
    with clock_drift_ppm = "auto" apply it (the shift at the first frame and the slope refined twice)."""
    if len(cur.windows) < 3:
        return cur
    slope, icpt, se, span = _fit_line(cur.windows, take.t0)
    # a drift that matters shows as pieces of the take that disagree on one shift: when the constant shift
    # passes its gates, the windows' line is not evidence enough (zoo: z053 would claim -1373 ppm)
    constant_ok = cur.stable >= MIN_STABLE and cur.ci <= max_ci_s(method)
    detected = bool(abs(slope) * span > DRIFT_MIN_CHANGE_S and abs(slope) > DRIFT_MIN_SIGMAS * se and not constant_ok)
    out = replace(cur, drift_ppm=slope * 1e6, drift_se_ppm=se * 1e6, detected=detected)
    if not (take.session.sync.drift_auto and detected):
        return out
    windows = cur.windows
    step = ARM_STEP_S if method == "arm" else GRID_STEP_S
    for _ in range(2):  # refine with the drift applied: the shift at t_ref and the residual slope
        g = np.arange(icpt - 2 * take.period, icpt + 2 * take.period + step / 2, step)
        sc = fit.prepare(g, slope)
        icpt, _ = peak(g, sc())
        wd = wins.estimates(sc, g)
        if len(wd) < 3:
            break
        ds, _, se, _ = _fit_line(wd, take.t0)
        slope += ds
        windows = wd
    res = np.array([w["shift_s"] for w in windows]) - icpt
    stable, ci = _confidence(fit, sc, g, float(icpt), present, rng, slope)  # the gates judge the drifting model
    return replace(out, shift=float(icpt), stable=stable, ci=ci, windows=windows,
                   spread=robust_scale(res), drift_ppm=slope * 1e6,
                   drift_se_ppm=se * 1e6, applied=True)


def band_slope_words(slope: float) -> str:
    """How a hand fit's half-widths were widened by its band's slope (gates.BAND_SLOPE_STEP_S), in the words of its
    precision refusal (:func:`_widened`) and of the ingest report's method line."""
    return f"widened {1 / (1 - slope):.2f}x: the fit moves {slope:.2f} ms per ms its band is drawn off"


def _widened(fit: FineFit) -> str:
    """What a hand fit's precision refusal adds where its half-widths were widened by its band's slope."""
    if not fit.band_slope > 0:
        return ""
    return (f" ({band_slope_words(fit.band_slope)}, so change in the band that is not the arm's pulls it; keep other "
            f"people and moving things away from the pointing hand)")


def _check_constant(take: Take, method: str, f: _Fit, n_windows: int, tried: str = "", widened: str = "") -> None:
    """The agreement and precision gates; with clock_drift_ppm = "auto", a drift must have been claimed. ``tried``
    (what a combination that did not pass gave) follows the agreement and precision refusals, ``widened`` (the hand
    fit's half-width widened by its band's slope, :func:`_widened`) the precision refusal."""
    hint = ""
    if f.detected and not f.applied:
        hint = (f"; the shift drifts ({f.drift_ppm:+.0f} +- {f.drift_se_ppm:.0f} ppm over the take): set "
                f"clock_drift_ppm = \"auto\"")
    hint += tried
    if not f.stable >= MIN_STABLE:
        raise take.refuse(f"the estimate {f.shift * 1000:.1f} ms is not stable over the take (only "
                          f"{f.stable:.0%} of bootstrap draws over its {BLOCK_S:g} s pieces stay within "
                          f"{JUMP_S * 1000:.0f} ms of it, need {MIN_STABLE:.0%}){hint}")
    need = max_ci_s(method)
    if not f.ci <= need:
        raise take.refuse(f"the estimate {f.shift * 1000:.1f} ms is not precise enough (95 % "
                          f"+-{f.ci * 1000:.1f} ms, need +-{need * 1000:.0f} ms){widened}{hint}")
    if not f.stable >= PRECISE_MIN_STABLE:
        raise take.refuse(f"the estimate {f.shift * 1000:.1f} ms is +-{f.ci * 1000:.1f} ms only at the peak where "
                          f"{f.stable:.0%} of the bootstrap draws stay, and a 95 % interval needs "
                          f"{PRECISE_MIN_STABLE:.0%} of them there: pieces of the take point elsewhere{hint}")
    if take.session.sync.drift_auto and not f.applied:
        raise refusal(take.session, "clock_drift_ppm", f"{len(f.windows)} of {n_windows} time windows show a clear "
                      f"peak and they show no significant drift (drift {f.drift_ppm:+.0f} +- {f.drift_se_ppm:.0f} "
                      f"ppm; 3 windows and a change over {DRIFT_MIN_CHANGE_S * 1000:.0f} ms needed); set "
                      "clock_drift_ppm = 0")


def _gate_grid(fit: FineFit, f: _Fit) -> tuple[np.ndarray, float]:
    """The grid and drift slope on which the hand method's last two gates refit the kept fit's frames: the fit's own
    grid, or with a drift applied that grid moved to the drifting model's shift at the take's start, with its slope."""
    if not f.applied:
        return fit.grid, 0.0
    return f.shift + (fit.grid - 0.5 * (fit.grid[0] + fit.grid[-1])), f.drift_ppm * 1e-6


def _check_robust(take: Take, fit: FineFit, curve: np.ndarray, f: _Fit) -> float:
    """The hand method's robustness gate (``ROBUST_AGREE_S``): the frames of the fit the estimate rests on, weighed by
    Tukey's biweight instead of least squares, must put the shift within ``ROBUST_AGREE_S`` of their least-squares
    shift. Least squares lets a few frame pairs far from the hand's line (a second person's change in the band) carry
    the fit, and its half-width, from the scatter of the rest, does not see it. The least-squares shift is that fit's
    own peak on ``curve`` (not a combination's shift, which also rests on another fit's frames), or with a drift
    applied the drifting model's shift at the take's start, with the grid around it. Returns the biweight's shift (NaN
    when the gate is off)."""
    if ROBUST_AGREE_S <= 0 or fit.cfit is None:
        return float("nan")
    grid, slope = _gate_grid(fit, f)
    ls = f.shift if f.applied else peak(grid, curve)[0]
    rob, j = fit.cfit.robust_shift(grid, ls, slope)
    inside = 0 < j < len(grid) - 1
    if not (inside and abs(rob - ls) <= ROBUST_AGREE_S):
        where = (f"{rob * 1000:.1f} ms" if inside else
                 f"the edge of its {(grid[-1] - grid[0]) * 1000:.0f} ms grid ({rob * 1000:.1f} ms)" if j >= 0 else
                 "no shift")
        take.hand_biased = "biweight"
        raise take.refuse(f"the estimate {f.shift * 1000:.1f} ms rests on a few frame pairs: its frames' least-squares "
                          f"shift is {ls * 1000:.1f} ms and weighed robustly (Tukey's biweight) {where}, need within "
                          f"{ROBUST_AGREE_S * 1000:.0f} ms (something other than the arm moves near the hand: keep other "
                          f"people and moving things away from it while recording the sweeps)")
    return float(rob)


def _check_offset(take: Take, fit: FineFit, f: _Fit) -> tuple[float, float]:
    """The hand method's offset gate (``OFFSET_AGREE_S``): the fit finds the shift together with one offset b of the
    centroid from the hand's line (the arm is not centred on the finger axis). Where the hand crosses its line more one
    way than the other, the two trade against each other: a b that is not one constant over the take (a bent arm, a
    hand, whose centroid moves about the axis with the pose) then moves the shift, and the half-width, from the scatter
    about the fit, does not see it. So the same frames with b taken as 0 must put the shift within ``OFFSET_AGREE_S``
    of their least-squares shift: an error of b as large as b itself may not move the shift by more. Both shifts come
    from one set of sums over the kept fit's grid, or with a drift applied over that grid moved to the drifting model's
    shift (as for the biweight) with its drift, and both must lie inside it. Returns (the shift with b = 0, the fitted b
    in px); NaN when the gate is off."""
    if OFFSET_AGREE_S <= 0 or fit.cfit is None:
        return float("nan"), float("nan")
    grid, slope = _gate_grid(fit, f)
    free, j0, ls, b, j = fit.cfit.offset_free_shift(grid, slope)
    last = len(grid) - 1
    if 0 < j0 < last and 0 < j < last and abs(free - ls) <= OFFSET_AGREE_S:
        return float(free), float(b)
    take.hand_biased = "offset"
    span = f"{(grid[-1] - grid[0]) * 1000:.0f} ms grid"
    if j < 0 or j0 < 0:
        raise take.refuse(f"the estimate {f.shift * 1000:.1f} ms: its frames give no shift over the {span} with the "
                          f"arm's offset from the finger axis fitted or taken as 0 (no frame pair at any candidate)")
    if not 0 < j < last:
        raise take.refuse(f"the estimate {f.shift * 1000:.1f} ms: with its drift its frames' least-squares shift lies "
                          f"on the edge of the {span} ({ls * 1000:.1f} ms)")
    where = f"put the shift at {free * 1000:.1f} ms" if 0 < j0 < last else \
        f"put the shift on the edge of its {span} ({free * 1000:.1f} ms)"
    raise take.refuse(f"the estimate {f.shift * 1000:.1f} ms rests on the arm's offset from the finger axis "
                      f"({b:+.1f} px, fitted with the shift): with the offset taken as 0 the same frames {where}, "
                      f"need within {OFFSET_AGREE_S * 1000:.0f} ms of {ls * 1000:.1f} ms (the hand crosses its line "
                      f"more one way than the other: record sweeps that go both ways, left and right, up and down)")


def _jackknife_half(fit: FineFit, f: _Fit, present: np.ndarray) -> float:
    """95 % half-width of the hand method's shift with each 0.5 s piece of ``present`` (the blocks with informative
    motion) left out in turn: 1.96 jackknife standard errors (:func:`pointdata.sync.centroid.jackknife`). For a
    combination of two fits (the bands', or the split centroid's with the ordinary one) each fit is made again
    without the piece and the two shifts combined with the combination's weights. With a drift applied, the kept fit
    alone on the drifting model's grid (as for the biweight)."""
    if f.applied:
        grid, slope = _gate_grid(fit, f)
        return 1.96 * fit.cfit.jackknife_se(grid, present, slope)
    loo = sum(w * part.cfit.loo_shifts(part.grid, present) for part, w in (fit.parts or ((fit, 1.0),)))
    return 1.96 * jackknife(loo) / (1.0 - fit.band_slope)  # the band's pull (BAND_SLOPE_STEP_S) taken in


def _jackknife_need(fit: FineFit) -> float:
    """The jackknife's required 95 % half-width: the precision gate's, of a single fit or of a combination."""
    return COMBINED_MAX_CI_S if fit.parts else max_ci_s("centroid")


def _jackknife_ok(take: Take, c: tuple) -> bool:
    """A fine candidate of the hand method that the jackknife gate (``JACKKNIFE_MOTION_S``) would let through (no
    drift: the fine pass comes before it)."""
    if JACKKNIFE_MOTION_S <= 0 or take.motion_s >= JACKKNIFE_MOTION_S or c[0].cfit is None:
        return True
    return _jackknife_half(c[0], _Fit(c[3], c[6], c[7], [], float("nan")), c[5]) <= _jackknife_need(c[0])


def _check_jackknife(take: Take, fit: FineFit, f: _Fit, present: np.ndarray) -> float:
    """The hand method's second precision gate (``JACKKNIFE_MOTION_S``): on a take with under that many seconds of
    informative motion, the estimate's 95 % half-width with each 0.5 s piece of the take left out in turn (the fit,
    offset and shift, made again without it: the jackknife) must be within the half-width its own gate asks
    (``MAX_CI_S``, or ``COMBINED_MAX_CI_S`` for a combination). The fit's own half-width comes from the residuals at
    the fitted shift; where a move of the hand goes one way only (a take of holds between a few moves), an offset of
    that move's change from the hand's line trades against the shift, the residuals at the fitted shift hide it, and
    the half-width is too narrow (docs/sync.md "How the gates were set", fifteenth round).
    Leaving the move out moves the shift, and the jackknife sees that. On takes with more motion the fit rests on many
    moves and the jackknife, wider than it needs to be there, is reported but not gated. A fit refused here is the
    reference of the arm method's cross-check and of the hand+arm combination with the wider of its two half-widths.
    Returns the half-width (NaN when off)."""
    if JACKKNIFE_MOTION_S <= 0 or fit.cfit is None:
        return float("nan")
    half = _jackknife_half(fit, f, present)
    need = _jackknife_need(fit)
    if take.motion_s < JACKKNIFE_MOTION_S and not half <= need:
        # the fit's own half-width is too narrow: the arm method that follows checks against (and combines with) this
        # fit with the wider one
        take.hand_fit = replace(f, ci=max(f.ci, half))
        hc = take.hand_candidate
        if hc is not None:
            take.hand_candidate = hc[:7] + (max(hc[7], half),) + hc[8:]
        raise take.refuse(f"the estimate {f.shift * 1000:.1f} ms is not precise enough with each {BLOCK_S:g} s piece "
                          f"of the take left out in turn (95 % +-{half * 1000:.1f} ms, jackknife over "
                          f"{len(present)} pieces; need +-{need * 1000:.0f} ms with under "
                          f"{JACKKNIFE_MOTION_S:g} s of motion, here {take.motion_s:.1f} s){_widened(fit)}: it rests "
                          f"on a few moves of the hand")
    return float(half)


def _precise(f: _Fit, method: str) -> bool:
    """The agreement and precision gates of :func:`_check_constant` pass (drift aside)."""
    return f.stable >= MIN_STABLE and f.ci <= max_ci_s(method) and f.stable >= PRECISE_MIN_STABLE


def _joint(take: Take, arm: tuple) -> tuple | None:
    """The arm method's fine candidate ``arm`` combined with the hand method's of the same take (``JOINT_MAX_CI_S``),
    judged afterwards as one fit (its combined draws at its peak, its half-width). None when off, when a drift was
    claimed, when the hand fit did not pass its edge, fit and ambiguity gates, or its biweight or offset gate (run
    here: the hand method refused it before them), or when the two do not agree (:func:`combine_bands`: both fits'
    draws agree, ``MIN_STABLE``, and their shifts within ``BAND_AGREE_SIGMAS``). The hand fit's bias gates do not mark
    it biased for the arm's cross-check here: that stays as without the combination."""
    h, hf = take.hand_candidate, take.hand_fit
    if JOINT_MAX_CI_S <= 0 or h is None or hf is None or not take.hand_peak_ok or hf.applied or hf.detected or \
            not (_agrees_inside(h) and _agrees_inside(arm)):  # (combine_bands asks this too: here before the refits)
        return None
    biased = take.hand_biased
    try:
        _check_robust(take, h[0], h[2], hf)
        _check_offset(take, h[0], hf)
    except SyncError:
        return None
    finally:
        take.hand_biased = biased
    return combine_bands(h, arm, different_evidence=True)


def _check_shape_free(take: Take, f: _Fit, combined: bool = False) -> str:
    """The arm method's cross-check (``ARM_CROSS_CHECK``): its capsule model assumes an arm's shape, and its bootstrap
    half-width cannot see the bias of a wrong shape (a bent arm, a sleeve that matches the background), so where the
    shape-free hand fit of the same take (refused by the hand method's own gates, typically for precision) is
    consistent over the take (its draws agree, ``MIN_STABLE``, and its peak is inside its grid), the arm's estimate is
    refused outside that fit's 95 % interval widened ``ARM_CHECK_WIDEN`` times (the refused hand fits' intervals are
    too narrow: widened that much they hold their truth 95 % of the time on the zoos): one of the two is biased, and which cannot
    be told. Between the fit's own interval and the widened one the hand fit is no evidence either way, and the arm
    stands alone (issue 12's eighteenth round); ``combined`` (hand+arm, the arm's own shift): refused there too, as the
    combination weighs the hand fit by its own half-width. Where the hand fit's draws do not agree, or its peak is on
    its grid's edge, or the hand method was not tried (method "arm" alone) or made no fit, there is no shape-free
    evidence either way and the arm method stands alone, as before (on the zoos looked at, every arm estimate in that
    case was right: docs/sync.md "How the gates were set"). So it does where the hand fit was refused as biased
    (``take.hand_biased``: its frames under the biweight, or with the offset taken as 0, put its shift elsewhere): its
    interval is then no reference for the shift (issue 12's tenth round). Returns "checked" (inside the hand fit's own
    interval), "alone" (no hand fit to check it against) or "between" (between the two intervals: it stands alone
    too); where it stands alone :func:`_check_arm_jackknife` judges it."""
    h = take.hand_fit
    if not ARM_CROSS_CHECK or h is None or take.hand_biased or \
            not (h.stable >= MIN_STABLE and take.hand_inside and np.isfinite(h.ci)):
        return "alone"
    off = abs(f.shift - h.shift)
    if off <= h.ci:
        return "checked"
    wide = h.ci * (1.0 if combined else ARM_CHECK_WIDEN)
    if not off <= wide:
        within = "" if combined or ARM_CHECK_WIDEN == 1 else f", nor inside it widened {ARM_CHECK_WIDEN:g}x (+- " \
                                                             f"{wide * 1000:.1f} ms)"
        what = " (its own fit, combined with the hand fit's)" if combined else ""
        raise take.refuse(f"the arm method's estimate {f.shift * 1000:.1f} ms{what} lies outside the 95 % interval "
                          f"{h.shift * 1000:.1f} +- {h.ci * 1000:.1f} ms of the shape-free hand fit, whose draws agree "
                          f"({h.stable:.0%}){within}: the arm's assumed shape, or the hand fit, is biased")
    return "between"


def _check_arm_jackknife(take: Take, c: tuple, f: _Fit, check: str) -> float:
    """The arm method's jackknife (``ARM_JACKKNIFE``): 1.96 jackknife standard errors of its shift with each 0.5 s
    piece with informative motion left out in turn (the pieces' Pearson sums without it: no pass over the frames
    again). Where the arm stands alone (``check``, :func:`_check_shape_free`'s answer: "alone", no hand fit to check it
    against, or "between", its shift between that fit's interval and the widened one) on a take with under
    ``ARM_JACKKNIFE_MOTION_S`` of motion (every take since the twentieth round) it must be within ``ARM_MAX_CI_S``:
    its bootstrap half-width, from a few moves of the hand, is too narrow where one move's change lies to one side of
    the drawn arm (issue 12's seventeenth round). A piece without which the fit peaks on its grid's edge makes it
    infinite (refused where it is gated), as in the hand method's. Returns the half-width (NaN with a drift applied,
    whose fit is on the drifting model's grid, or with ``JACKKNIFE_MOTION_S`` 0)."""
    if JACKKNIFE_MOTION_S <= 0 or f.applied:
        return float("nan")
    fit, score, present = c[0], c[1], c[5]
    loo = [interior_peak(fit.grid, score(np.delete(present, i))) for i in range(len(present))]  # NaN on the edge
    half = 1.96 * jackknife(loo)  # infinite with such a piece, or with fewer than 2 pieces
    need = max_ci_s("arm")
    if ARM_JACKKNIFE and check != "checked" and take.motion_s < ARM_JACKKNIFE_MOTION_S and not half <= need:
        why = (f"outside the shape-free hand fit's 95 % interval but inside it widened {ARM_CHECK_WIDEN:g}x, so "
               f"standing alone," if check == "between" else "with no shape-free hand fit to check it against,")
        scope = (f" with under {ARM_JACKKNIFE_MOTION_S:g} s of motion" if np.isfinite(ARM_JACKKNIFE_MOTION_S) else
                 " where it stands alone")
        raise take.refuse(f"the arm method's estimate {f.shift * 1000:.1f} ms, {why} is not precise enough with each "
                          f"{BLOCK_S:g} s piece of the take left out in turn (95 % +-{half * 1000:.1f} ms, jackknife over {len(present)} pieces; need "
                          f"+-{need * 1000:.0f} ms{scope}, here {take.motion_s:.1f} s of motion): it rests on a few "
                          f"moves of the hand")
    return float(half)


def estimate_shift(
    session: Session,
    camera: PoseTrack,
    finger: PoseTrack,
    frames: Callable[[], Iterable[Frame]],
    *,
    search_s: tuple[float, float] | None = None,
    window_s: float = WINDOW_S,
    time_range_s: tuple[float, float] | None = None,
    method: str | None = None,
) -> tuple[SyncEstimate, Evidence]:
    """Estimate ``s = latency_s + clock_offset_s`` of a session from its images and MoCap (docs/sync.md).

    ``frames``: a callable returning a fresh iterator over the recording's frames. ``search_s``:
    the range of s searched (default :func:`default_search`). ``time_range_s``: only the frames
    stamped in ``[first stamp + a, first stamp + b]`` seconds (``--sync-window``; e.g. where the
    sync gesture is). With ``[sync] clock_drift_ppm = "auto"`` the drift found over the windows is
    applied. The methods of ``method`` (default :data:`METHOD`: the shape-free hand method, then the
    arm method, alone or combined with the hand fit) are tried in turn; the first whose evidence passes
    its confidence gates gives the estimate. Raises :class:`SyncError`, saying why and what the user can do, when none does.
    """
    take = _open_take(session, camera, finger, frames, search_s, time_range_s)  # refusals common to all methods
    errors: list[SyncError] = []
    for m in (method or METHOD).split(","):
        try:
            return _estimate_with(take, m, window_s)
        except SyncError as err:
            if "clock_drift_ppm" in (err.item or ""):
                raise
            errors.append(err)
    first = errors[0]
    if len(errors) > 1:
        why = "; ".join(str(e).split("shift: ", 1)[-1].split("; record")[0] for e in errors)
        raise SyncError(f"cannot estimate the camera time shift: {why}; " + ADVICE.format(keys=take.keys),
                        path=first.path, item=first.item)
    raise first


def fine_candidate(take: Take, fit) -> tuple | None:
    """One fine fit scored: its curve, peak and block bootstrap over the blocks with informative motion (all its
    blocks when none has). Returns (fit, score, curve, shift, index, blocks, stable, ci, rng), None when the curve
    has no peak. (The band bench, tests/bench/bench_sync_bands.py, scores its radii with it too.)"""
    score = fit.prepare(fit.grid)
    r = score()
    shift, j = peak(fit.grid, r)
    if j < 0:
        return None
    rng = np.random.default_rng(0)
    present = np.intersect1d(np.unique(fit.blocks), take.motion_blocks())
    if len(present) == 0:
        present = np.unique(fit.blocks)
    stable, ci = _confidence(fit, score, fit.grid, shift, present, rng)
    return fit, score, r, shift, j, present, stable, ci, rng


def _agrees_inside(c: tuple) -> bool:
    """A fine candidate whose bootstrap draws agree (``MIN_STABLE``) and whose peak is inside its grid."""
    return c[6] >= MIN_STABLE and 0 < c[4] < len(c[0].grid) - 1


def _passes(c: tuple, need: float) -> bool:
    """A fine candidate whose draws agree, whose peak is inside its grid and whose half-width is under ``need``."""
    return _agrees_inside(c) and c[7] <= need


def combine_bands(a: tuple, b: tuple, different_evidence: bool = False) -> tuple | None:
    """Two fine candidates of one take (the hand method's fits in two bands) combined: the inverse-variance weights
    of their half-widths with the correlation of their shifts over common block-bootstrap draws, clipped to [0, 1]
    (two fits of nearly the same pixels are not two measurements). None unless both fits' draws agree, the two
    shifts agree within ``BAND_AGREE_SIGMAS`` standard errors of their difference, and both lie inside the combined
    95 % interval (a band that lets clutter in, or one that cuts a wide arm, moves its shift: they then disagree, and
    the half-widths do not see that bias). Returns the candidate of the fit with the larger weight with the combined
    shift and half-width, and the lower of the two agreements. ``different_evidence``: two fits that read different
    evidence from the take (the hand and the arm methods, :func:`_joint`): the agreement test alone (the weaker fit's
    shift may lie outside the combined interval by chance), the correlation taken as at least 0, None unless both
    weights are inside (0, 1) and the combined half-width is under both fits' (else it is one fit alone, which its own
    gates judge), and as the agreement that of the combined estimate, as a single fit's is measured (the share of the
    common draws whose combination, with the same weights, lies within ``JUMP_S`` of the combined shift), but no more
    than the heavier fit's own."""
    if not all(_agrees_inside(c) and np.isfinite(c[7]) for c in (a, b)):
        return None
    present = np.intersect1d(a[5], b[5])
    if len(present) < 2:
        return None
    rng = np.random.default_rng(2)
    draws = np.array([[peak(c[0].grid, c[1](bl))[0] for c in (a, b)]
                      for bl in (rng.choice(present, len(present)) for _ in range(BOOTSTRAP))])
    near = np.isfinite(draws).all(axis=1) & (np.abs(draws - [a[3], b[3]]) <= JUMP_S).all(axis=1)
    if near.sum() < 10:
        return None
    rho = float(np.clip(np.nan_to_num(np.corrcoef(draws[near].T)[0, 1], nan=1.0), 0.0 if different_evidence else -1.0,
                        1.0))  # two fits of one take's frames: a negative correlation is not taken as extra precision
    se = np.array([a[7], b[7]]) / 1.96
    cov = se[0] * se[1] * rho
    var_diff = se[0] ** 2 + se[1] ** 2 - 2 * cov  # also the denominator of the inverse-variance weight
    if abs(a[3] - b[3]) > BAND_AGREE_SIGMAS * np.sqrt(max(var_diff, 0.0)):
        return None
    w = float(np.clip((se[1] ** 2 - cov) / var_diff, 0.0, 1.0)) if var_diff > 0 else float(se[0] <= se[1])
    shift = w * a[3] + (1 - w) * b[3]
    var = w * w * se[0] ** 2 + (1 - w) ** 2 * se[1] ** 2 + 2 * w * (1 - w) * cov
    half = 1.96 * float(np.sqrt(max(var, 0.0)))
    if different_evidence:
        if not (0 < w < 1 and half < min(a[7], b[7])):  # not a combination: one fit alone (its own gates judge it)
            return None
        # the combined estimate's own draws (each draw's two shifts with the same weights), and no more than the
        # heavier fit's own share: a combination that one fit dominates does not re-measure that fit's agreement
        share = float(np.mean(np.isfinite(draws).all(axis=1) & (np.abs(draws @ [w, 1 - w] - shift) <= JUMP_S)))
        stable = min(share, (a if w >= 0.5 else b)[6])
    elif max(w, 1 - w) * abs(a[3] - b[3]) > half:  # both bands' shifts inside the combined interval
        return None
    else:
        stable = min(a[6], b[6])
    main, other = (a, b) if w >= 0.5 else (b, a)
    j = int(np.argmin(np.abs(main[0].grid - shift)))
    fit = replace(main[0], combined_band_m=other[0].band_m, parts=((a[0], w), (b[0], 1 - w)))
    return fit, main[1], main[2], float(shift), j, main[5], stable, half, main[8]


def _fine_pass(take: Take, meth, s1: float) -> tuple:
    """Pass 2 (:func:`_fine_pass_at`) around the wide pass's ``s1``; the hand method's, where its fit (or combination)
    passes the precision gate, drawn again around its own shift until it moves by at most ``RECENTRE_TOL_S`` (at most
    ``RECENTRE_PASSES`` times): change in the band that is not the arm's has its centroid near the line the band is drawn
    around, and pulls the fit towards that line's shift. Where the last fit passes the precision gate, its half-width
    is then divided by 1 - its band's slope (:func:`_band_slope`, ``BAND_SLOPE_STEP_S``): at that fixed point its noise
    is that much larger than one band shows (the windows' standard errors and, with a drift applied, the drifting
    model's half-width are not widened). Where that widening makes it fail the gate (``WIDENED_CHECKS``), the checks
    that a fit refused for precision goes on to (the split centroid, the narrower band) are made around its band's
    centre, each combination judged widened by its own band's slope (:func:`_fine_pass_at` with ``checks``), and the
    first that passes, re-centred in the same way, is kept. Returns the last fit, which the gates judge."""
    c = _fine_pass_at(take, meth, s1)
    if getattr(meth, "check_band", None) is None:
        return c
    need = max(max_ci_s(meth.name), COMBINED_MAX_CI_S)
    c = _recentre(take, meth, s1, c, need, checks=False)
    if BAND_SLOPE_STEP_S <= 0 or not _passes(c, need):
        return c
    c = _widen(take, meth, c)
    if _passes(c, need) or not WIDENED_CHECKS:
        return c
    alt = _fine_pass_at(take, meth, c[0].centre_s, checks=True)
    if not alt[0].parts:  # no check passes
        return c
    alt = _recentre(take, meth, c[0].centre_s, alt, need, checks=True)  # keeps a combination
    return alt if _passes(alt, need) and _jackknife_ok(take, alt) else c


def _recentre(take: Take, meth, s1: float, c: tuple, need: float, checks: bool) -> tuple:
    """The fit ``c`` made around ``s1`` drawn again around its own shift while it passes the precision gate, until it
    moves by at most ``RECENTRE_TOL_S`` (at most ``RECENTRE_PASSES`` times) (:func:`_fine_pass`). ``checks``: a
    combination of the checks, judged widened (:func:`_fine_pass_at`); the last that passes is kept where one drawn
    again has none."""
    for _ in range(RECENTRE_PASSES):
        if not _passes(c, need) or abs(c[3] - s1) <= RECENTRE_TOL_S:
            break
        s1 = c[3]
        nxt = _fine_pass_at(take, meth, s1, checks)
        if checks and not nxt[0].parts:
            break
        c = nxt
    return c


def _widen(take: Take, meth, c: tuple) -> tuple:
    """A hand fit (or combination) with its band's slope (:func:`_band_slope`) and its half-width divided by 1 - it."""
    a = _band_slope(take, meth, c[0])
    return (replace(c[0], band_slope=a),) + c[1:7] + (c[7] / (1.0 - a),) + c[8:]


def _band_slope(take: Take, meth, fit: FineFit) -> float:
    """How far the hand method's shift moves per unit its band's centre moves: each fit of ``fit`` (its parts, for a
    combination; their weights) made again with the band drawn ``BAND_SLOPE_STEP_S`` before and after its centre, the
    slope of the two shifts, in [0, ``BAND_SLOPE_MAX``] (``BAND_SLOPE_MAX`` where a fit has no peak inside its grid).
    Change in the band that is not the arm's has its centroid near the line the band is drawn around, so its share of
    the change is how much the fit follows the band (``gates.BAND_SLOPE_STEP_S``)."""
    total = 0.0
    for part, w in fit.parts or ((fit, 1.0),):
        shifts = []
        for d in (-BAND_SLOPE_STEP_S, BAND_SLOPE_STEP_S):
            f = meth.fine(take, part.centre_s + d, part.band_m, split=part.split)
            shifts.append(interior_peak(f.grid, f.prepare(f.grid)()))
        a = (shifts[1] - shifts[0]) / (2 * BAND_SLOPE_STEP_S)
        total += w * (a if np.isfinite(a) else BAND_SLOPE_MAX)
    return float(np.clip(total, 0.0, BAND_SLOPE_MAX))


def _fine_pass_at(take: Take, meth, s1: float, checks: bool = False) -> tuple:
    """Pass 2 around ``s1``: each of the method's fine fits, its peak and its block bootstrap (over the blocks with
    informative motion); the fit kept is the most precise (smallest 95 % half-width) of those whose draws agree
    (``MIN_STABLE``) and whose peak is inside its grid, else the most precise of all. The hand method, when that fit
    fails the precision gate: the fit of the split centroid (the mean of the brightening and darkening change's
    centroids, ``SPLIT_CHECK``) in the 0.14 m band, combined with it when the two agree (:func:`combine_bands`) and the
    combination's half-width is under ``COMBINED_MAX_CI_S``; when that fails, a second ordinary fit in the narrower
    band ``CHECK_BAND_RADIUS_M`` combined with it in the same way (``BAND_CHECK``), then the split centroid's fit in
    the narrower band combined with the ordinary one there. (``SPLIT_FIRST`` False: the two bands first, then the
    split centroid in the 0.14 m band and in the 0.07 m one, the order until issue 12's sixteenth round.) On a take
    with under ``JACKKNIFE_MOTION_S`` of informative motion a fit or combination passes only with its jackknife too
    (:func:`_jackknife_ok`), so a fit that rests on a few moves goes on to the other bands and the split centroid as a
    fit refused for precision does. ``checks``: the checks are made even where the fit passes (:func:`_fine_pass`: a fit
    that its band's slope widens past the gate). Returns (fit, score, curve, shift, index, blocks, stable, ci, rng)."""
    out = [c for c in (fine_candidate(take, fit) for fit in meth.fines(take, s1)) if c is not None]
    if not out:
        raise take.refuse(NO_CHANGE)
    best = min(out, key=lambda c: (not c[6] >= MIN_STABLE, not 0 < c[4] < len(c[0].grid) - 1,
                                   c[7] if np.isfinite(c[7]) else np.inf))
    check = getattr(meth, "check_band", None)
    if check is None or COMBINED_MAX_CI_S <= 0 or (not checks and _passes(best, max_ci_s(meth.name))
                                                   and _jackknife_ok(take, best)):
        return best
    split = getattr(meth, "split_check", None)
    split = split if SPLIT_CHECK else None

    def ok(c: tuple | None) -> bool:
        return c is not None and c[7] <= COMBINED_MAX_CI_S and _jackknife_ok(take, c)

    def with_split(c: tuple | None) -> tuple | None:
        """The split centroid's fit in ``c``'s band, combined with ``c`` (None unless that passes)."""
        if c is None or split is None:
            return None
        sp = fine_candidate(take, split(take, s1, c[0].band_m))
        comb = combine_bands(sp, c) if sp is not None else None
        if comb is None or comb[7] > COMBINED_MAX_CI_S:  # (its slope only where it can pass)
            return None
        comb = (replace(comb[0], combined_band_m=float("nan"), combined_split=True),) + comb[1:]
        if checks:  # judged as the gate will judge it: widened by its band's slope
            comb = _widen(take, meth, comb)
        return comb if ok(comb) else None

    if SPLIT_FIRST and (comb := with_split(best)) is not None:
        return comb
    other = fine_candidate(take, check(take, s1))
    both = combine_bands(other, best) if BAND_CHECK and other is not None else None
    if checks and both is not None and both[7] <= COMBINED_MAX_CI_S:  # likewise
        both = _widen(take, meth, both)
    if ok(both):
        return both
    # the split centroid checked against the ordinary one: the 0.14 m band, then 0.07 m
    for c in ((other,) if SPLIT_FIRST else (best, other)):
        if (comb := with_split(c)) is not None:
            return comb
    return best


def _estimate_with(take: Take, name: str, window_s: float) -> tuple[SyncEstimate, Evidence]:
    """One method of :func:`estimate_shift`: wide search, fine fit, bootstrap, windows and drift, gates.
    Raises SyncError when one of its gates refuses."""
    meth = method_named(name)
    method = meth.name
    if method == "centroid":
        take.hand_fit, take.hand_biased, take.hand_candidate, take.hand_peak_ok = None, "", None, False  # until made
    # pass 1: the whole search range
    wide = meth.wide(take)
    if not np.isfinite(wide.r).any():
        raise take.refuse(NO_CHANGE)
    s1, i1 = peak(wide.grid, wide.r)
    r_wide = float(wide.r[i1])
    second = _second_peak(wide, i1, take.period)
    elsewhere = _ambiguity(take, wide, s1)
    if elsewhere is not None:
        second = max(second, elsewhere)
    # pass 2: around the first estimate (hand method: one fit per band radius, the most precise one is kept)
    c = _fine_pass(take, meth, s1)
    fit, score, r, shift, j, present, stable, ci, rng = c
    if method == "centroid":  # kept for the arm method's cross-check, whichever gate refuses below
        take.hand_fit, take.hand_candidate = _Fit(shift, stable, ci, [], float("nan")), c
    contrast = float(r[j] - np.nanmedian(r))
    side = np.interp([shift - take.period, shift + take.period], fit.grid, r)
    sharp = float((r[j] - np.nanmax(side)) / abs(r[j])) if r[j] != 0 else float("nan")
    _check_peak(take, method, shift, j, fit.grid, r_wide, second)
    if method == "centroid":
        take.hand_peak_ok = True
    # windows and drift, from the blocks with informative motion
    wins = _Windows(take, fit, present, rng, window_s)
    fine = np.arange(shift - 3 * take.period, shift + 3 * take.period + GRID_STEP_S / 2, GRID_STEP_S)
    windows = wins.estimates(fit.prepare(fine, blocks=present), fine)  # the windows score only these blocks
    f = _Fit(shift, stable, ci, windows, _spread(np.array([w["shift_s"] for w in windows])))
    f = _drift(take, method, fit, wins, present, rng, f)
    if method == "centroid":
        take.hand_fit = f
    arm_own, tried = None, ""
    if method == "arm" and not (f.applied or f.detected) and not _precise(f, method):
        joint = _joint(take, c)
        both = replace(f, shift=joint[3], stable=joint[6], ci=joint[7]) if joint is not None else None
        if both is not None and _precise(both, "hand+arm"):  # the arm's fit combined with the hand's, as one
            arm_own, method, f = f, "hand+arm", both
        elif both is not None:  # say how near the combination came
            tried = (f" (the arm's fit combined with the take's hand fit: {both.shift * 1000:.1f} ms "
                     f"+-{both.ci * 1000:.1f} ms, {both.stable:.0%} of its draws at its peak; need "
                     f"+-{max_ci_s('hand+arm') * 1000:.0f} ms and {PRECISE_MIN_STABLE:.0%})")
    _check_constant(take, method, f, wins.n, tried, _widened(fit) if method == "centroid" else "")
    robust = _check_robust(take, fit, r, f) if method == "centroid" else float("nan")
    free, offset = _check_offset(take, fit, f) if method == "centroid" else (float("nan"), float("nan"))
    jack = _check_jackknife(take, fit, f, present) if method == "centroid" else float("nan")
    check = "checked"
    if method in ("arm", "hand+arm"):
        check = _check_shape_free(take, arm_own or f, combined=arm_own is not None)  # the arm's own shift
    if method == "arm":
        jack = _check_arm_jackknife(take, c, f, check)
    # the evidence: image change in the ROI at the hand, and the MoCap hand motion, at the estimate
    ev = measure_evidence(take.frames(), take.hand, take.keep, take.t0, f.shift, f.drift_ppm * 1e-6 if f.applied else 0.0)
    est = SyncEstimate(
        shift_s=float(f.shift),
        drift_ppm=f.drift_ppm if (f.applied or f.detected) else 0.0,
        t_ref_ns=take.t0,
        peak_r=r_wide,
        contrast=contrast,
        sharpness=sharp,
        spread_s=f.spread,
        window_ns=(int(take.stamps[0]), int(take.stamps[-1])),
        frames_used=fit.frames_used,
        search_s=(take.lo, take.hi),
        windows=f.windows,
        drift_applied=f.applied,
        drift_detected=f.detected,
        ci_s=f.ci,
        stable=f.stable,
        motion_s=take.motion_s,
        second_peak_ratio=second,
        wide_shift_s=float(s1),
        band_centre_s=fit.centre_s,
        band_slope=fit.band_slope if method == "centroid" and BAND_SLOPE_STEP_S > 0 else float("nan"),
        method=meth.public if method == "centroid" else method,
        drift_se_ppm=f.drift_se_ppm,
        band_m=fit.band_m,
        combined_band_m=fit.combined_band_m,
        combined_split=fit.combined_split,
        robust_shift_s=robust,
        offset_free_shift_s=free,
        offset_px=offset,
        jackknife_ci_s=jack,
        arm_alone=method == "arm" and check != "checked",
        arm_outside_hand=method == "arm" and check == "between",
        **({"hand_shift_s": take.hand_fit.shift, "hand_ci_s": take.hand_fit.ci, "hand_stable": take.hand_fit.stable,
            "hand_biased": take.hand_biased} if method in ("arm", "hand+arm") and take.hand_fit is not None else {}),
        **({"hand_band_slope": take.hand_candidate[0].band_slope if BAND_SLOPE_STEP_S > 0 else float("nan")}
           if method in ("arm", "hand+arm") and take.hand_candidate is not None else {}),
        **({"arm_shift_s": arm_own.shift, "arm_ci_s": arm_own.ci} if arm_own is not None else {}),
        **({"arm_radius_m": meth.radius_m} if method in ("arm", "hand+arm") else {}),
    )
    return est, ev


def resolve_sync(sync: SyncConfig, est: SyncEstimate) -> SyncConfig:
    """A :class:`SyncConfig` with the "auto" keys replaced by the estimate.

    - only ``latency_s`` auto: ``latency_s = s - clock_offset_s``;
    - only ``clock_offset_s`` auto: ``clock_offset_s = s - latency_s``;
    - both auto: they cannot be told apart, so ``clock_offset_s = s`` and ``latency_s = 0``.
    A drift applied by the estimate sets ``clock_drift_ppm`` and its reference stamp.
    """
    s = est.shift_s
    lat, off = sync.latency_s, sync.clock_offset_s
    if sync.latency_auto and sync.clock_offset_auto:
        lat, off = 0.0, s
    elif sync.latency_auto:
        lat = s - off
    elif sync.clock_offset_auto:
        off = s - lat
    out = replace(sync, latency_s=float(lat), clock_offset_s=float(off), latency_auto=False, clock_offset_auto=False,
                  estimated=True)
    if est.drift_applied:
        out = replace(out, clock_drift_ppm=est.drift_ppm, drift_auto=False, drift_ref_ns=est.t_ref_ns)
    return out
