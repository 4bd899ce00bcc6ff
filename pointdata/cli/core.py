"""synth, probe, ingest, validate, demo: argument parsing only; the work is in the library."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import EXIT_PROBLEMS, fail, friendly, items_not_imported, parse_size_hw


class SynthMode(str, Enum):
    """``synth --mode`` (calibration recordings: ``pointdata synth-calibration``)."""

    recording = "recording"
    markers = "markers"


class DropoutMode(str, Enum):
    """``synth --dropout-mode`` (pointdata.synth.session.DROPOUT_MODES)."""

    nan = "nan"
    zero = "zero"
    missing = "missing"


class ImageEncoding(str, Enum):
    """``synth --image-encoding`` (pointdata.synth.session.IMAGE_ENCODINGS)."""

    jpeg = "jpeg"
    png = "png"
    rgb8 = "rgb8"
    bgr8 = "bgr8"
    mono8 = "mono8"


class MarkerFormat(str, Enum):
    """``synth --marker-format`` (pointdata.synth.markers.MARKER_FORMATS)."""

    motive = "motive"
    c3d = "c3d"


class PointingSelection(str, Enum):
    """``synth --pointing`` (pointdata.synth.markers.POINTING_SELECTIONS)."""

    ranges = "ranges"
    detector = "detector"


class OnError(str, Enum):
    """``ingest --on-error`` (pointdata.ingest.ErrorPolicy)."""

    raise_ = "raise"
    skip = "skip"


def _size(value: str) -> tuple[int, int]:
    return parse_size_hw(value)


def register(app: typer.Typer) -> None:
    @app.command()
    @friendly
    def synth(
        out_dir: Annotated[Path, typer.Argument(help="Folder to create (must be new or empty).")],
        seconds: Annotated[float, typer.Option(help="Length of the recording.")] = 10.0,
        fps: Annotated[float, typer.Option(help="Camera frame rate.")] = 30.0,
        mocap_hz: Annotated[float, typer.Option(help="MoCap rate.")] = 120.0,
        latency_s: Annotated[float, typer.Option(help="Camera latency: stamp - exposure time.")] = 0.045,
        clock_offset_s: Annotated[float, typer.Option(help="Camera clock - MoCap clock.")] = 0.0,
        drift_ppm: Annotated[float, typer.Option(help="Camera clock rate error, ppm (stamps drift from the MoCap clock).")] = 0.0,
        jitter_s: Annotated[float, typer.Option(help="1-sigma irregularity of frame times.")] = 0.0,
        mocap_noise_mm: Annotated[float, typer.Option(help="1-sigma MoCap position noise.")] = 0.0,
        mocap_noise_deg: Annotated[float, typer.Option(help="1-sigma MoCap rotation noise.")] = 0.0,
        dropouts: Annotated[int, typer.Option("--dropout", "--dropouts", help="Number of finger dropouts.")] = 0,
        dropout_s: Annotated[float, typer.Option(help="Length of each dropout.")] = 0.3,
        dropout_mode: Annotated[DropoutMode, typer.Option(help="'nan' (NaN poses), 'zero' (all-zero poses: lost tracking) or 'missing' (no messages).")] = DropoutMode.nan,
        camera_motion: Annotated[float, typer.Option(help="Camera sway scale; 0 = static camera.")] = 1.0,
        image_encoding: Annotated[ImageEncoding, typer.Option(help="jpeg, png (CompressedImage) or rgb8, bgr8, mono8 (Image).")] = ImageEncoding.jpeg,
        participant: Annotated[str, typer.Option()] = "P01",
        environment: Annotated[str, typer.Option()] = "synth-lab",
        tags: Annotated[str, typer.Option(help="Comma-separated tags.")] = "",
        seed: Annotated[int, typer.Option(help="Random seed: same seed, same session.")] = 0,
        scenes: Annotated[bool, typer.Option("--scenes", help="Scripted phases: pointing, lifted arm not pointing, arm "
                                             "down, postures, a bystander (S / H truth with negatives).")] = False,
        mode: Annotated[SynthMode, typer.Option(help="'recording' (a pointing session) or 'markers' (a marker recording for "
                                               "`pointdata pointing-measures`). Calibration recordings of the same "
                                               "rig: `pointdata synth-calibration`.")] = SynthMode.recording,
        marker_format: Annotated[MarkerFormat, typer.Option(help="--mode markers: 'motive' (CSV) or 'c3d'.")] = MarkerFormat.motive,
        pointing: Annotated[PointingSelection, typer.Option(help="--mode markers: [pointing] of session.toml, 'ranges' (the "
                                                   "true holds) or 'detector' (quasi-static).")] = PointingSelection.ranges,
    ):
        """Write a synthetic recording session with known ground truth (session.toml, recording.mcap, truth.parquet)."""
        from tqdm.auto import tqdm

        if mode == SynthMode.markers:
            from ..synth.markers import MarkerSynthConfig, synthesize_markers

            synthesize_markers(out_dir, MarkerSynthConfig(seconds=seconds, rate_hz=mocap_hz, format=marker_format.value,
                                                          selection=pointing.value, noise_mm=mocap_noise_mm,
                                                          participant=participant, environment=environment, seed=seed))
            typer.echo(f"wrote {out_dir}/session.toml, take.{'csv' if marker_format == MarkerFormat.motive else 'c3d'}, "
                       "truth.parquet, truth.json")
            return
        from ..synth import SynthConfig, synthesize

        cfg = SynthConfig(
            seconds=seconds, fps=fps, mocap_hz=mocap_hz, latency_s=latency_s, clock_offset_s=clock_offset_s, drift_ppm=drift_ppm,
            jitter_s=jitter_s, mocap_noise_mm=mocap_noise_mm, mocap_noise_deg=mocap_noise_deg, dropouts=dropouts,
            dropout_s=dropout_s, dropout_mode=dropout_mode.value, camera_motion=camera_motion, image_encoding=image_encoding.value,
            participant=participant, environment=environment, tags=tuple(t for t in tags.split(",") if t), seed=seed,
            scenes=scenes,
        )
        with tqdm(total=int(seconds * fps), unit="frame", desc="synth", disable=None) as bar:
            s = synthesize(out_dir, cfg, progress=bar.update)
        typer.echo(f"wrote {out_dir}/session.toml, recording.mcap, truth.parquet, truth/ (masks.json, labels.csv, "
                   f"depth/) (session {s.name})")

    @app.command()
    @friendly
    def probe(
        path: Annotated[Path, typer.Argument(help="A recording file (.mcap, .bag, Motive .csv, .c3d, video), or a session folder.")],
        as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    ):
        """Describe a recording: each topic's message type, count, rate and time span."""
        from ..sources import probe as probe_fn

        rep = probe_fn(path)
        if as_json:
            typer.echo(json.dumps(rep.to_dict(), indent=2))
            return
        d = rep.to_dict()
        typer.echo(f"file:      {rep.path}")
        typer.echo(f"format:    {rep.format}, {rep.size_bytes / 1e6:.1f} MB")
        if rep.start_ns is not None:
            typer.echo(f"duration:  {d['duration_s']:.3f} s  ({rep.start_ns} .. {rep.end_ns} ns)")
        typer.echo(f"messages:  {rep.message_count}")
        w = max([len(t.topic) for t in rep.topics] + [5])
        wt = max([len(t.message_type) for t in rep.topics] + [4])
        shares = any(t.tracked_share is not None for t in rep.topics)
        typer.echo(f"{'topic':<{w}}  {'type':<{wt}}  {'count':>7}  {'rate':>9}  {'span s':>8}"
                   + ("  tracked" if shares else ""))
        for t in rep.topics:
            rate = f"{t.rate_hz:.2f} Hz" if t.rate_hz else "-"
            share = f"  {t.tracked_share * 100:6.1f} %" if t.tracked_share is not None else ""
            typer.echo(f"{t.topic:<{w}}  {t.message_type:<{wt}}  {t.count:>7}  {rate:>9}  {t.duration_s:>8.3f}{share}")

    @app.command()
    @friendly
    def ingest(
        sessions: Annotated[list[Path], typer.Argument(help="Session folders (each with a session.toml).")],
        out: Annotated[Path, typer.Option("--out", "-o", help="Dataset folder (created, or added to).")],
        size: Annotated[str, typer.Option(help="Stored image size HEIGHTxWIDTH.")] = "288x384",
        jpeg_quality: Annotated[int, typer.Option(min=1, max=100)] = 95,
        workers: Annotated[Optional[int], typer.Option(help="Encoding threads (default: cores + 1, at most 8).")] = None,
        on_error: Annotated[OnError, typer.Option(help="'raise': stop, write nothing. 'skip': store what can be, list the rest.")] = OnError.raise_,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
        jobs: Annotated[Optional[int], typer.Option("--jobs", "-j", min=1,
                                                    help="Sessions ingested in parallel (default: the core count).")] = None,
        sync_report: Annotated[bool, typer.Option("--sync-report", help="Print each session's sync values and, "
                                                  "where [sync] said \"auto\", the estimate.")] = False,
        allow_duplicate: Annotated[bool, typer.Option("--allow-duplicate", help="Ingest a recording the dataset "
                                                      "already holds under another session name.")] = False,
        sync_window: Annotated[Optional[str], typer.Option("--sync-window", help="START:END seconds from each "
                                                           "session's first frame: estimate \"auto\" sync from these "
                                                           "frames only (e.g. 0:6 for a sync gesture at the start).")] = None,
    ):
        """Turn sessions into a dataset: every frame a sample, labelled at its exposure time."""
        from ..ingest import ingest as ingest_fn

        window = None
        if sync_window is not None:
            try:
                a, b = (float(v) for v in sync_window.split(":"))
            except ValueError:
                fail(f"--sync-window must be START:END in seconds such as 0:6, not {sync_window!r}")
            if not b > a:
                fail(f"--sync-window {sync_window}: END must be after START")
            window = (a, b)
        rep = ingest_fn(sessions, out, size_hw=_size(size), jpeg_quality=jpeg_quality, workers=workers,
                        on_error=on_error.value, progress=not quiet, jobs=jobs,  # type: ignore[arg-type]
                        allow_duplicate=allow_duplicate, sync_window=window)
        typer.echo(rep.summary())
        items_not_imported(sum(len(s.skipped) for s in rep.sessions), "frames",
                           f"{out}/pointdata.json sessions[...].skipped_frames")
        if sync_report:
            typer.echo(rep.sync_report())

    @app.command()
    @friendly
    def validate(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        no_images: Annotated[bool, typer.Option("--no-images", help="Skip the image file checks.")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print problems as JSON.")] = False,
    ):
        """Check a dataset against its schema; exit 3 and list the problems if any."""
        from ..dataset import validate as validate_fn
        from ..dataset.validate import problems_json

        problems = validate_fn(dataset, check_images=not no_images)
        if as_json:
            typer.echo(problems_json(problems))
        elif not problems:
            typer.echo(f"{dataset}: OK")
        else:
            typer.echo(f"{dataset}: {len(problems)} problems")
            for p in problems:
                typer.echo(f"  {p}")
        if problems:
            raise typer.Exit(EXIT_PROBLEMS)

    @app.command()
    @friendly
    def demo(
        out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the demo's session and dataset.")] = Path("pointdata-demo"),
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    ):
        """Synthesise a session, ingest, validate, and report the label error against the truth."""
        from ..demo import run_demo

        res = run_demo(out, progress=not quiet)
        typer.echo(res.summary())
        if not res.ok:
            raise typer.Exit(EXIT_PROBLEMS)
