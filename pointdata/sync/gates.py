"""The estimator's search settings and its gates: when an estimate is refused, and the refusal's wording.

The thresholds of the gates (docs/sync.md "Gates") are set on the test zoo of tests/zoo.py so that an
accepted estimate is within 5 ms of the truth; docs/sync.md says on which sessions they were set and on
which they are reported.
"""

from __future__ import annotations

from ..errors import SyncError
from ..session import Session, SyncConfig

# search
GRID_STEP_S = 0.001  # candidate spacing
FINE_HALF_RANGE_S = 0.12  # correlation methods: the tight ROI covers the first estimate +- this
CENTROID_HALF_RANGE_S = 0.04  # hand method: the tight centroid band covers the first estimate +- this
HAND_RADIUS_M = 0.14  # the band / ROI around the hand points (in the image, at the hand's depth): the hand method's
# wide pass and the correlation methods' ROI
FINE_BAND_RADII_M = (HAND_RADIUS_M,)  # hand method, fine pass: one fit per band radius, the most precise one whose draws agree is
# kept. (0.07, 0.14) met the refusal goal on zoo 0 without a wrong estimate but was 5.3 ms off on held-out z1010 (a
# holds take, +-4.1 ms): not the default (docs/sync.md "How the gates were set")
CONNECTED_LINE_SHARE = 0.5  # the third method, "hand-connected" (tried where the hand and arm methods both refused): only
# the change of the band's connected parts that touch the hand's predicted segments drawn this share of the band's width
# counts (images.centroid_pass(connected=True)), so that a second person or another moving thing inside the band but
# apart from the pointing arm does not pull the centroid (issue 12's twenty-third round, docs/sync.md)
CHECK_BAND_RADIUS_M = 0.07  # hand method: when the fit in the 0.14 m band fails the precision gate, a second fit in this
# narrower band (less clutter beside a thin arm, but biased on wide ones); the two are combined only when they agree
# (BAND_AGREE_SIGMAS) and the combination is precise (COMBINED_MAX_CI_S) (docs/sync.md "How the gates were set")
BAND_CHECK = True  # hand method: the two bands' combination is tried (False: only the split centroid's combinations,
# whose 0.07 m one still needs the 0.07 m fit; issue 12's sixteenth round)
BAND_AGREE_SIGMAS = 1.96  # the two bands' shifts may differ by this many standard errors of their difference
COMBINED_MAX_CI_S = 0.004  # required 95 % half-width of the two bands' combination
SPLIT_CHECK = True  # hand method: when the 0.14 m fit fails (in the order of SPLIT_FIRST), the split centroid (the mean of the brightening
# and the darkening change's centroids: an arm's two edges weigh alike however unequal their contrast) is fitted in the
# 0.14 m band, then the 0.07 m one, and combined with the ordinary centroid's fit of that band when they agree, under
# the same BAND_AGREE_SIGMAS and COMBINED_MAX_CI_S (issue 12's fifth round, docs/sync.md "How the gates were set")
SPLIT_FIRST = True  # hand method: the split centroid's combination in the 0.14 m band is tried before the two bands'
# combination (issue 12's sixteenth round; False: the rounds before). The split and the ordinary centroid read other
# errors of the same pixels (on z7054 their shifts correlate at 0.28), the two bands nearly the same ones (0.91 there;
# the weight is clipped on 178 of 322 bands' combinations, and the "combination" is then one fit alone, on 89 the
# 0.07 m one, not a default fit); both wrong estimates of the fifteenth round's estimator on the eighteen zoos were
# bands' combinations, whose intervals predicted 0.13 (docs/sync.md, sixteenth round)
RETRIM_MADS = 0.0  # hand method, fine pass (0: off, the default): after the first fit, drop the frame pairs whose
# distance from the fitted line at that shift lies more than this many (1.4826) MADs from the median, and fit again.
# The first trim (at the wide pass's shift) allows for the hand's motion across the line, so it lets through the change
# of a second person in the band during fast motion. Tried at 4 in issue 12's eighth round (docs/sync.md): it moved the
# three wrong estimates of z5000/z6000 within 2.5 ms and zoo 0 to 52 / 12 / 0, but on the unseen z7000 it made one
# refusal wrong (z7002, 6.6 ms off with +-4.7 ms): not the default
RECENTRE_PASSES = 4  # hand method (0: off, the rounds before the nineteenth): the fine band is drawn around the hand's
# line at the first estimate (the wide pass's, within +-CENTROID_HALF_RANGE_S), so change in it that is not the arm's
# (a second person, the body, the band's edges cutting the arm) has its centroid near that line and pulls the fitted
# shift towards the first estimate by its share of the change: the fine fit is drawn again around its own shift, up to
# this many times, until it moves by at most RECENTRE_TOL_S. On the three wrong hand estimates of the twenty-six zoos
# the wide pass was 14-21 ms off, the fine fit 5.0-6.3 ms, all its windows on the same side (issue 12's nineteenth
# round, docs/sync.md "How the gates were set")
BAND_SLOPE_STEP_S = 0.010  # hand method (0: off): where the fit passes the precision gate, it is made again with the
# band drawn this much earlier and later; the slope a of its shift against the band's centre is the share of the change
# in the band that follows the band rather than the arm, and at the re-centred fit (a fixed point, s = s_true +
# (b + e) / (1 - a)) the fit's noise e and bias b are 1 / (1 - a) times what a fixed band shows, so its 95 %
# half-widths (the precision gate's and the jackknife's) are widened by that (a taken in [0, 0.9]; issue 12's
# nineteenth round, docs/sync.md "How the gates were set")
WIDENED_CHECKS = True  # hand method (False: the nineteenth round): where the widening makes a fit that passed the
# precision gate fail it, the checks of a fit refused for precision (the split centroid, the narrower band) are made
# around its band's centre, re-centred and widened in the same way, and kept when they pass: a narrower band lets in
# less change that is not the arm's (issue 12's twentieth round, docs/sync.md "How the gates were set")
BAND_SLOPE_MAX = 0.9  # a band slope at or beyond this counts as this (the half-width widened tenfold: refused)
RECENTRE_TOL_S = 0.001  # hand method: the re-centring stops when the fine fit moves by at most this (the grid's step)
ROBUST_AGREE_S = 0.003  # hand method (0: off): the accepted shift and the shift of the main fit's frames under Tukey's
# biweight (TUKEY_C) may differ by at most this. Least squares weighs a frame pair by its squared distance from the
# line, so a few pairs with change that is not the arm's (a second person in the band) can carry the fit while its
# half-width stays small; the biweight gives them no weight. Issue 12's ninth round: set on the cached fits of zoo 0,
# z1000, z2000 and the three wrong of z5000/z6000 (3 ms: those three and 5 of 110 right accepted estimates refused),
# reported on zoos it was not set on (docs/sync.md "How the gates were set")
OFFSET_AGREE_S = 0.005  # hand method (0: off): the accepted shift, and the shift of the same frames with the arm taken
# as centred on the finger axis (offset 0 instead of fitted), may differ by at most this. The offset is fitted with the
# shift; where the hand crosses its line more one way than the other the two trade against each other, so an offset
# that is not one constant (a bent arm or a hand, whose centroid moves about the axis with the pose) moves the shift by
# up to this much per offset's worth of error. Issue 12's tenth round (docs/sync.md "How the gates were set")
JACKKNIFE_MOTION_S = 4.0  # hand method (0: off): on a take with under this many seconds of informative motion, the
# estimate's 95 % half-width with each 0.5 s piece of the take left out in turn (the jackknife: the fit made again
# without it) must be within the precision gate's half-width too. The fit's own half-width comes from the residuals at
# the fitted shift, and where the fit rests on a few moves, each going one way (holds between moves), an offset of one
# move's change from the line trades against the shift and hides in them: 18 % of the accepted holds estimates held
# their truth outside their own 95 % interval. On takes with more motion the jackknife is wider than it needs to be
# (it refused right sweeping estimates on zoo 0): there the fit rests on many moves. Issue 12's fifteenth round
# (docs/sync.md "How the gates were set")
ARM_JACKKNIFE = True  # arm method standing alone (no shape-free hand fit to check it against, ARM_CROSS_CHECK): on
# a take with under JACKKNIFE_MOTION_S of informative motion its jackknife 95 % half-width (each 0.5 s piece left out
# in turn) must be within ARM_MAX_CI_S too, as the hand method's must within its gate: a drawn arm's fit on a few moves
# of the hand has the same trade of a move's one-sided change against the shift (issue 12's seventeenth round,
# docs/sync.md "How the gates were set"; False: the rounds before)
ARM_JACKKNIFE_MOTION_S = float("inf")  # ARM_JACKKNIFE judges an arm estimate that stands alone on a take with under this
# many seconds of informative motion: on every take since issue 12's twentieth round (JACKKNIFE_MOTION_S, 4 s, before).
# Its only evidence that it does not rest on a few moves is its jackknife, however long the take: the fresh zoo z31000
# had an arm estimate alone on a 12 s holds take with 4.2 s of motion 7.0 ms off with +-3.0 ms, its jackknife
# +-13.0 ms. Over the twenty-nine zoos it refuses that one and 13 right ones (7 on sweeping takes: 5 read off the rows
# in the twentieth round, 8 more from rows that had no jackknife, run again in the twenty-first; docs/sync.md "How the
# gates were set")
TUKEY_C = 4.685  # the biweight's cut-off in scales (1.4826 MAD): 95 % efficiency on Gaussian residuals
CLIP_FRACTION = 0.03  # wide search: a centroid farther than this (x image width) from the line counts as this far
ARM_STEP_S = 0.002  # arm method: candidate spacing of its fine pass
ARM_RADII_M = (0.045, 0.0675, 0.09)  # arm method: the capsule radii tried in its wide pass; the one whose curve peaks
# highest is kept. Issue 12's twelfth round: a 4.5 cm capsule alone, the arm method before, reads arms over 2.5x the
# zoo's 7 cm forearm as two peaks or no agreement, so 4.5 and 9 cm; the thirteenth round adds 6.75 cm. A 3 cm capsule
# (narrower than most arms) rescued more refusals but was biased where the hand fit was too (zoo 0's z46: 5.8 ms off
# with +-2.8 ms alone; its half-width scaled by 1.5, 5.7 ms off as hand+arm) (docs/sync.md "How the gates were set")
DEFAULT_LATENCY_RANGE_S = (-0.05, 0.5)  # search range of latency_s = "auto", added to the known offset
DEFAULT_OFFSET_RANGE_S = (-0.5, 0.5)  # search range of clock_offset_s = "auto", around the known latency

# motion gate
MIN_SPEED_RAD_S = 0.1  # informative motion: the hand moves faster than this in the image (px/s / fx)
MIN_MOTION_S = 1.0  # required seconds of informative motion
MIN_FRAMES = 30  # required frames in the window

# fit and ambiguity gates
MIN_PEAK_R = 0.2  # hand method: required share of the centroids explained by the line (wide search)
ARM_MIN_PEAK_R = 0.05  # arm method: required correlation at the peak
SECOND_PEAK_RATIO = 0.85  # refuse when another peak (>= 2 frame periods away) reaches this fraction of the best

# agreement and precision gates (block bootstrap)
BLOCK_S = 0.5  # bootstrap block length
BOOTSTRAP = 200  # draws
JUMP_S = 0.010  # a bootstrap draw farther than this from the estimate has jumped to another peak
MIN_STABLE = 0.75  # required share of bootstrap draws within JUMP_S of the estimate: set on zoo 0 (right sessions
# refused at 0.90 had 78-87 % of draws, wrong point estimates 58 %), reported on the held-out zoo (docs/sync.md)
MAX_CI_S = 0.004  # hand method: required 95 % half-width of the shift. 5 ms until issue 12's fourteenth round: a 95 %
# half-width of 5 ms lets an estimate be over 5 ms off one time in twenty by its own account, and the three wrong hand
# estimates of the zoos then were 5.1-6.1 ms off with +-2.1-4.7 ms; at 4 ms (as COMBINED_MAX_CI_S and ARM_MAX_CI_S) a
# fit at the gate is over 5 ms off 1.4 % of the time, and the fits it refuses go on to the band and split checks and
# the arm method (docs/sync.md "How the gates were set")
PRECISE_MIN_STABLE = 0.95  # precision gate: a 95 % half-width describes the draws at the peak, and stands for the take
# only when at least this share of the draws is there (the interval's own level: with more of them at other peaks the
# take's shift is not known to that half-width with 95 % confidence). Issue 12's seventh round: the three wrong hand
# estimates of the default on the fresh zoos z2000-z4000 had 76-88 %; on the unseen z5000/z6000 it refused one wrong
# and six right estimates (docs/sync.md "How the gates were set")
ARM_MAX_CI_S = 0.004  # arm method: required bootstrap 95 % half-width
JOINT_MAX_CI_S = 0.005  # (0: off) where the arm method fails its precision gate, the hand method's fit of the same
# take (refused, typically for precision, but past its fit, ambiguity, agreement, biweight and offset gates) and the
# arm's fit are combined when they agree (``combine_bands(different_evidence=True)``: inverse-variance weights with the
# correlation, at least 0, of their block-bootstrap draws; both weights inside (0, 1) and the combination more precise
# than either): the two read different evidence from the same frames (the centroid of the change across the hand's
# line; a drawn arm's change), so together they pin the shift where neither does alone. The combination ("hand+arm")
# is judged as one fit: 95 % of its combined bootstrap draws within JUMP_S, and no fewer than the heavier fit's own
# (PRECISE_MIN_STABLE), this 95 % half-width, and the arm's own shift inside the hand fit's interval (ARM_CROSS_CHECK)
# (issue 12's eleventh round, docs/sync.md "How the gates were set")
ARM_CROSS_CHECK = True  # arm method (shape-dependent: a drawn capsule): where the shape-free hand method's fine fit of
# the same take (refused by its own gates) is consistent (its draws agree, MIN_STABLE, and its peak is inside its grid),
# the arm's shift must lie inside that fit's 95 % interval (widened ARM_CHECK_WIDEN times since the eighteenth round);
# without such a fit the arm stands alone (issue 12's sixth round, docs/sync.md "How the estimate works")
ARM_CHECK_WIDEN = 1.38  # (1: the rounds before) the hand fits the arm is checked against are refused by the hand
# method's own gates, and their 95 % intervals are too narrow: over the twenty-two zoos, of the 197 hand fits that an
# arm estimate past its own gates was checked against (174 with the arm inside, 23 refused), 88 % held their truth
# inside their own interval, and 95 % inside it widened 1.38x (the 95th percentile of |error| / half-width,
# tests/bench/bench_sync_zoo.py check_calibration; two right estimates it rescues lie at 1.35x). An arm shift outside
# the hand fit's own interval but inside it widened this much is no evidence of bias either way at 95 %: the arm then
# stands alone (on under 4 s of motion ARM_JACKKNIFE judges it) instead of being refused; beyond it, refused as
# before. hand+arm keeps the own interval: the combination weighs the hand fit by its own half-width, which such an
# arm says is too narrow (unmeasured: no hand+arm take of the zoos lies between the two). Issue 12's eighteenth round
# (docs/sync.md "How the gates were set")

# windows and drift
WINDOW_S = 5.0  # windows for the per-window estimates and the drift
WINDOW_BOOTSTRAP = 50  # draws per window (its standard error)
DRIFT_MIN_CHANGE_S = 0.008  # a drift is reported when the fitted shift changes more than this over the take ...
DRIFT_MIN_SIGMAS = 5.0  # ... and more than this many standard errors of the fitted change
WINDOW_MIN_SE_S = 0.001  # a window's shift is never taken as more precise than this
MIN_WINDOW_BLOCKS = 1  # a window votes on the drift only with this many blocks of motion

ADVICE = ("record a few seconds of quick pointing sweeps in view (or the sync gesture of docs/sync.md and point "
          "`--sync-window` at it), or give {keys} in seconds in [sync] instead of \"auto\"")


def auto_keys(sync: SyncConfig) -> str:
    """The [sync] keys being estimated, as a refusal names them ("latency_s and clock_offset_s")."""
    keys = " and ".join(k for k, a in (("latency_s", sync.latency_auto), ("clock_offset_s", sync.clock_offset_auto)) if a)
    return keys or "latency_s"


def refusal(session: Session, keys: str, why: str) -> SyncError:
    """The error of a refused estimate: why, and what the user can do."""
    return SyncError(
        f"cannot estimate the camera time shift: {why}; " + ADVICE.format(keys=keys),
        path=session.directory / "session.toml",
        item=f"sync.{keys.split()[0]}",
    )


def min_peak_r(method: str) -> float:
    return ARM_MIN_PEAK_R if method == "arm" else MIN_PEAK_R


def max_ci_s(method: str) -> float:
    return {"arm": ARM_MAX_CI_S, "hand+arm": JOINT_MAX_CI_S}.get(method, MAX_CI_S)


def default_search(sync: SyncConfig) -> tuple[float, float]:
    """The range of s = latency + offset searched when [sync] search_s is not set."""
    if sync.search_s is not None:
        return float(sync.search_s[0]), float(sync.search_s[1])
    if sync.clock_offset_auto:
        lat = 0.0 if sync.latency_auto else sync.latency_s
        return lat + DEFAULT_OFFSET_RANGE_S[0], lat + DEFAULT_OFFSET_RANGE_S[1] + (
            DEFAULT_LATENCY_RANGE_S[1] if sync.latency_auto else 0.0)
    return sync.clock_offset_s + DEFAULT_LATENCY_RANGE_S[0], sync.clock_offset_s + DEFAULT_LATENCY_RANGE_S[1]
