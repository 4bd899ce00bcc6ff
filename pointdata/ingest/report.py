"""What an ingest tells its caller: one :class:`SessionReport` per session, one :class:`IngestReport`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..sync import Evidence
from ..sync.estimate import band_slope_words
from ..sync.gates import ARM_CHECK_WIDEN, ARM_MAX_CI_S, JACKKNIFE_MOTION_S, MAX_CI_S, OFFSET_AGREE_S, ROBUST_AGREE_S


@dataclass
class SessionReport:
    session: str
    frames: int = 0
    labelled: int = 0
    issues: dict[str, int] = field(default_factory=dict)
    skipped: list[dict] = field(default_factory=list)  # frames that could not be stored (policy "skip")
    sync_estimate: dict | None = None  # SyncEstimate.to_dict() when [sync] had "auto" values
    sync: dict | None = None  # the sync values used (after estimation)
    evidence: Evidence | None = field(default=None, repr=False)
    damaged: dict | None = None  # a damaged recording read up to the damage (on_error="skip")
    carried: dict | None = None  # re-ingest: what the previous rows' annotations gave the new ones (carried_over)


@dataclass
class IngestReport:
    dataset: Path
    sessions: list[SessionReport]
    total_samples: int

    def sync_report(self) -> str:
        """One block per session: the sync values used and, where estimated, the estimate."""
        lines = []
        for s in self.sessions:
            sy = s.sync or {}
            lines.append(f"{s.session}: latency_s {sy.get('latency_s', float('nan')):.4f}, clock_offset_s "
                         f"{sy.get('clock_offset_s', float('nan')):.4f}, clock_drift_ppm {sy.get('clock_drift_ppm', 0.0):g}"
                         + (" (estimated)" if s.sync_estimate else " (from session.toml)"))
            e = s.sync_estimate
            if e:
                lines += _estimate_lines(e)
        return "\n".join(lines)

    def summary(self) -> str:
        lines = []
        for s in self.sessions:
            iss = ", ".join(f"{k}: {v}" for k, v in sorted(s.issues.items())) or "none"
            lines.append(f"{s.session}: {s.frames} frames, {s.labelled} labelled (label_ok), unlabelled by reason: {iss}")
            if s.skipped:
                lines.append(f"  {len(s.skipped)} frames skipped (not stored): first: {s.skipped[0]}")
            if s.carried:
                c = s.carried
                lines.append(f"  re-ingested: kept {c['masks']} masks, {c['pointing']} pointing labels, "
                             f"{c['tagged']} samples' added tags"
                             + (f"; {c['dropped']} annotated samples are no longer in the recording and lost their "
                                f"annotations ({', '.join(c['dropped_ids'])}{', ...' if c['dropped'] > len(c['dropped_ids']) else ''})"
                                if c["dropped"] else ""))
            if s.damaged:
                d = s.damaged
                lines.append(f"  WARNING damaged recording read up to byte {d['stopped_at_byte']} of {d['size_bytes']} "
                             f"({d['messages']} messages, last log time {d['last_log_time_ns']} ns): {d['reason']}")
        lines.append(f"dataset {self.dataset}: {self.total_samples} samples")
        return "\n".join(lines)


def _estimate_lines(e: dict) -> list[str]:
    """The lines of :meth:`IngestReport.sync_report` for one estimated shift (``SyncEstimate.to_dict()``)."""
    lines = [f"  shift {e['shift_s'] * 1000:.2f} ms = latency + offset, +-{e.get('ci_s', float('nan')) * 1000:.2f} ms "
             f"(95 %), {e.get('stable', float('nan')):.0%} of bootstrap draws agree; "
             f"{e.get('motion_s', float('nan')):.1f} s of hand motion; peak r {e['peak_r']:.3f}, "
             f"spread {e['spread_s'] * 1000:.2f} ms over {len(e['windows'])} windows",
             f"  window {e['window_ns'][0]} .. {e['window_ns'][1]} ns, {e['frames_used']} frames, "
             f"searched [{e['search_s'][0]:.3f}, {e['search_s'][1]:.3f}] s"]
    lines.append(_method_line(e))
    if e["drift_applied"] or e["drift_detected"]:
        state = "applied" if e["drift_applied"] else "DETECTED, not applied (set clock_drift_ppm = \"auto\")"
        lines.append(f"  clock drift {e['drift_ppm']:+.1f} +- {e.get('drift_se_ppm', float('nan')):.1f} ppm: {state}")
    else:
        lines.append("  clock drift: none detected")
    return lines


def _method_line(e: dict) -> str:
    """Which method made the estimate and what it was checked against (docs/sync.md "How the estimate works")."""
    nan = float("nan")
    method = e.get("method", "")
    if method in ("hand", "hand-connected"):
        band, other = e.get("band_m", nan), e.get("combined_band_m", nan)
        kind = ("hand-connected (shape-free; only the image change connected to the hand's predicted line, where the "
                "whole band's fit and the arm method were refused)" if method == "hand-connected" else "hand (shape-free)")
        line = f"  method {kind}, {band:.2f} m band" if band == band else f"  method {kind}"
        if e.get("combined_split"):
            line += ": combined with the split centroid's fit of the same band (the two agree)"
        elif other == other:
            line += f": combined with the {other:.2f} m band's fit (the two agree)"
        rob = e.get("robust_shift_s", nan)
        if rob == rob:
            line += (f"; the same frames under Tukey's biweight: {rob * 1000:.2f} ms (must lie within "
                     f"{ROBUST_AGREE_S * 1000:.0f} ms)")
        free, b = e.get("offset_free_shift_s", nan), e.get("offset_px", nan)
        if free == free:
            b = 0.0 if abs(b) < 0.05 else b  # no "-0.0 px"
            line += (f"; with the arm's offset from the finger axis ({b:+.1f} px) taken as 0: {free * 1000:.2f} ms "
                     f"(must lie within {OFFSET_AGREE_S * 1000:.0f} ms)")
        centre, wide = e.get("band_centre_s", nan), e.get("wide_shift_s", nan)
        if centre == centre and wide == wide:
            line += (f"; the band drawn around {centre * 1000:.2f} ms" + (
                f" (the whole range's first estimate {wide * 1000:.2f} ms, then the fit's own shift: change in the band "
                f"that is not the arm's pulls the fit towards the shift the band is drawn around)"
                if abs(centre - wide) > 1e-9 else " (the whole range's first estimate)"))
        slope = e.get("band_slope", nan)
        if slope == slope and slope > 0:
            line += f"; its half-widths {band_slope_words(slope)}"
        jack = e.get("jackknife_ci_s", nan)
        if jack == jack:
            line += (f"; with each 0.5 s piece left out in turn: +- {jack * 1000:.2f} ms (jackknife, 95 %; must be within "
                     f"{MAX_CI_S * 1000:.0f} ms on takes with under {JACKKNIFE_MOTION_S:g} s of motion)")
        return line
    rad = e.get("arm_radius_m", nan)
    capsule = f"a drawn capsule of {rad * 100:.1f} cm radius" if rad == rad else "a drawn capsule"
    if method == "hand+arm":
        h, hci, a, aci = (e.get(k, nan) for k in ("hand_shift_s", "hand_ci_s", "arm_shift_s", "arm_ci_s"))
        return (f"  method hand+arm: the arm method's fit ({capsule}; {a * 1000:.2f} +- {aci * 1000:.2f} ms) and the "
                f"shape-free hand fit of the take ({h * 1000:.2f} +- {hci * 1000:.2f} ms), neither precise enough "
                f"alone, agree and are combined")
    if method == "arm":
        h, ci, st = e.get("hand_shift_s", nan), e.get("hand_ci_s", nan), e.get("hand_stable", nan)
        biased = e.get("hand_biased", "")  # the hand gate that refused it as biased: "biweight" or "offset"
        line = f"  method arm ({capsule}); "
        fit = f"the shape-free hand fit of the take: {h * 1000:.2f} +- {ci * 1000:.2f} ms, {st:.0%} of its draws agree"
        if biased and h == h:
            line += (f"the shape-free hand fit of the take ({h * 1000:.2f} ms) was refused as biased by the {biased} "
                     f"gate, so it was not checked against it")
        elif h == h and ci == ci and e.get("arm_outside_hand"):
            line += (f"{fit}; the arm's shift lies outside that interval but inside it widened {ARM_CHECK_WIDEN:g}x "
                     f"(+- {ci * ARM_CHECK_WIDEN * 1000:.2f} ms, as much as such hand fits' intervals are too narrow on "
                     f"the test zoo), so it is no evidence either way and the arm stands alone")
        elif h == h and ci == ci and e.get("arm_alone"):
            line += (f"{fit}; its draws disagree or its peak lies on its grid's edge, so it is no evidence either way "
                     f"and the arm stands alone")
        elif h == h and ci == ci:
            line += f"{fit} (the arm's shift must lie inside it, widened {ARM_CHECK_WIDEN:g}x, when they do)"
        else:
            line += "no shape-free hand fit to check it against"
        jack = e.get("jackknife_ci_s", nan)
        if jack == jack:
            gated = e.get("arm_alone") and e.get("motion_s", nan) < JACKKNIFE_MOTION_S
            rule = (f"within {ARM_MAX_CI_S * 1000:.0f} ms: required, the arm standing alone on under "
                    f"{JACKKNIFE_MOTION_S:g} s of motion" if gated else
                    f"reported; required within {ARM_MAX_CI_S * 1000:.0f} ms where the arm stands alone on under "
                    f"{JACKKNIFE_MOTION_S:g} s of motion")
            line += f"; with each 0.5 s piece left out in turn: +- {jack * 1000:.2f} ms (jackknife, 95 %; {rule})"
        return line
    return f"  method {method}"


def issue_kind(issue: str) -> str:
    """'finger gap 0.083s > 0.050s; camera untracked' -> 'camera untracked, finger gap' (for counting).

    Pose reasons keep two words (body and reason); quality reasons (docs/quality.md) keep two
    words for "fast ..." and one otherwise ("out_of_range", "out_of_view", "mocap_error").
    """
    def kind(p: str) -> str:
        w = p.split()
        k = " ".join(w[:2]) if w and w[0] in ("camera", "finger", "fast") else (w[0] if w else "")
        return k + " (zero quaternion)" if p.endswith("(zero quaternion)") else k

    return ", ".join(sorted(kind(p) for p in issue.split("; ")))


def count_issues(issues) -> dict[str, int]:
    """Unlabelled frames per reason kind (:func:`issue_kind`), from their ``label_issue`` strings."""
    out: dict[str, int] = {}
    for iss in issues:
        k = issue_kind(iss)
        out[k] = out.get(k, 0) + 1
    return out
