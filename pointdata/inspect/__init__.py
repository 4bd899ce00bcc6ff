"""``pointdata inspect``: see a dataset's labels, or a raw recording, in the Rerun viewer.

From a notebook::

    from pointdata.inspect import inspect_dataset, inspect_session
    res = inspect_dataset("ds", session="demo-P01", out="demo.rrd")   # write an .rrd
    print(res.message())                                              # how to open it
    rec = rr.RecordingStream("pointdata"); rec.spawn()                 # or log into your own stream
    inspect_dataset("ds", recording=rec)

One session becomes one Rerun recording (application id ``pointdata``, recording name = the
session). The entity layout, frames and timelines are documented in :mod:`pointdata.inspect.scene`
and docs/inspect.md.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import rerun as rr

from ..errors import PointdataError
from .dataset import load as _load_dataset
from .dataset import log_dataset_session, pick_sessions
from .recording import log_recording_session
from .scene import APPLICATION_ID, Scene
from .select import FrameSelection

__all__ = [
    "FrameSelection",
    "default_rrd",
    "InspectResult",
    "ViewerMode",
    "inspect_all_sessions",
    "inspect_dataset",
    "inspect_path",
    "inspect_session",
    "open_viewer",
    "save_rrd",
    "viewer_command",
]

ViewerMode = Literal["spawn", "serve"]
BIND = "127.0.0.1"  # viewers and servers started by pointdata listen on this machine only
WEB_PORT = 9090
GRPC_PORT = 9876


@dataclass
class InspectResult:
    """What was logged. ``rrd``: the file written (None when logging into a caller's stream)."""

    rrd: Path | None
    sessions: list[str]
    frames: dict[str, int]
    seconds: float
    image_bytes: int  # stored/encoded image bytes logged (JPEG as stored)
    skipped_sessions: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def total_frames(self) -> int:
        return sum(self.frames.values())

    @property
    def rrd_bytes(self) -> int | None:
        return self.rrd.stat().st_size if self.rrd is not None and self.rrd.exists() else None

    def message(self) -> str:
        n = self.total_frames
        lines = [f"logged {n} frames of session{'s' if len(self.sessions) > 1 else ''} {', '.join(self.sessions)}"
                 f" in {self.seconds:.1f} s"]
        if self.rrd is not None:
            size = self.rrd_bytes or 0
            lines.append(f"wrote {self.rrd} ({size / 1e6:.1f} MB, {size / max(n, 1) / 1e3:.1f} kB/frame;"
                         f" images as stored: {self.image_bytes / max(n, 1) / 1e3:.1f} kB/frame)")
            lines.append(f"open it with:  rerun {self.rrd}   (a web viewer on this machine:"
                         f" rerun --serve-web --bind {BIND} {self.rrd})")
        if self.skipped_sessions:
            lines.append(f"not logged (one session at a time): {', '.join(self.skipped_sessions)};"
                         " pick one with --session, or give --all-sessions")
        lines += self.notes
        return "\n".join(lines)


@contextlib.contextmanager
def _stream(recording: rr.RecordingStream | None, out: Path | None):
    """The caller's stream, or a new one saving to ``out``; a failed run leaves no partial file."""
    if recording is not None:
        yield recording
        return
    assert out is not None
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APPLICATION_ID)
    rec.save(out)
    try:
        yield rec
    except BaseException:
        rec.disconnect()
        out.unlink(missing_ok=True)
        raise
    rec.disconnect()  # closes the file sink: the .rrd is complete on return


def _finish(rec: rr.RecordingStream, scene: Scene) -> None:
    rec.send_blueprint(scene.blueprint())
    rec.flush()


def _check_out(out: str | Path | None, recording) -> Path | None:
    if recording is not None:
        return None
    if out is None:
        raise PointdataError("give an output .rrd path (or a RecordingStream to log into)")
    p = Path(out)
    if p.suffix != ".rrd":
        raise PointdataError("the output file must end in .rrd", path=p)
    if p.is_dir():
        raise PointdataError("is a folder; give a file name ending in .rrd", path=p)
    return p


def inspect_dataset(dataset: str | Path, *, session: str | None = None, where: str | None = None,
                    out: str | Path | None = None, recording: rr.RecordingStream | None = None,
                    selection: FrameSelection | None = None, floor_height_m: float | None = None,
                    world_up: str | None = None) -> InspectResult:
    """Log one session of a dataset (``session``, or the first one ``where`` selects) to Rerun.

    Writes ``out`` (an .rrd) or logs into ``recording``. Only the selected rows are logged; when
    they span several sessions, the first (by name) is logged and the others are listed in the
    result. ``floor_height_m``: the camera's height above the floor, for the floor target g
    (CONVENTIONS: the floor is the plane z = -H of the camera frame O_c). ``world_up`` ("y"/"z"):
    show the scene in the MoCap world, reading the camera and finger poses again from the session's
    recording folder (recorded in pointdata.json); None: the camera frame O_c, from the dataset alone.
    """
    selection = selection or FrameSelection()
    path = _check_out(out, recording)
    root, info, samples = _load_dataset(dataset)
    rows, sessions = pick_sessions(samples, info, root, session=session, where=where)
    name = sessions[0]
    t0 = time.perf_counter()
    with _stream(recording, path) as rec:
        scene = log_dataset_session(rec, root, info, rows[rows["session"] == name], name, selection=selection,
                                    floor_height_m=floor_height_m, where=where, world_up=world_up)
        _finish(rec, scene)
    return InspectResult(path, [name], {name: scene.frames}, time.perf_counter() - t0, scene.image_bytes,
                         skipped_sessions=sessions[1:])


def inspect_all_sessions(dataset: str | Path, out_dir: str | Path, *, where: str | None = None,
                         selection: FrameSelection | None = None,
                         floor_height_m: float | None = None) -> list[InspectResult]:
    """Every session ``where`` selects (all by default), one after the other: ``out_dir/<session>.rrd`` each.

    One file per session (one Rerun recording each; the viewer opens several: ``rerun out_dir/*.rrd``),
    so memory stays that of one session.
    """
    root, info, samples = _load_dataset(dataset)
    _, sessions = pick_sessions(samples, info, root, session=None, where=where)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise PointdataError("exists and is not a folder; --all-sessions writes one .rrd per session into a folder",
                             path=out)
    return [inspect_dataset(root, session=name, where=where, out=out / f"{name}.rrd", selection=selection,
                            floor_height_m=floor_height_m) for name in sessions]


def inspect_session(session_dir: str | Path, *, out: str | Path | None = None,
                    recording: rr.RecordingStream | None = None, selection: FrameSelection | None = None,
                    floor_height_m: float | None = None, world_up: str = "y", video: bool = True) -> InspectResult:
    """Log a raw session folder (before ingest): labelled with its constants, MoCap bodies in the world.

    ``world_up``: the MoCap world's up axis, "y" (Motive's default) or "z". ``video``: frames from an
    MP4 Rerun can play are logged as one AssetVideo + a VideoFrameReference per frame (False: JPEG).
    """
    selection = selection or FrameSelection()
    path = _check_out(out, recording)
    t0 = time.perf_counter()
    with _stream(recording, path) as rec:
        scene, sess = log_recording_session(rec, session_dir, selection=selection, floor_height_m=floor_height_m,
                                            world_up=world_up, video=video)
        _finish(rec, scene)
    return InspectResult(path, [sess.name], {sess.name: scene.frames}, time.perf_counter() - t0, scene.image_bytes,
                         notes=scene.notes)


def inspect_path(path: str | Path, **kwargs) -> InspectResult:
    """A dataset folder (pointdata.json) or a session folder (session.toml), whichever ``path`` is."""
    p = Path(path)
    if (p / "pointdata.json").is_file():
        return inspect_dataset(p, **kwargs)
    if (p / "session.toml").is_file() or p.suffix == ".toml":
        for key in ("session", "where"):
            if kwargs.pop(key, None) is not None:
                raise PointdataError(f"--{key} applies to datasets; {p} is a session folder", path=p)
        return inspect_session(p, **kwargs)
    if not p.exists():
        raise PointdataError("no such dataset or session folder", path=p)
    raise PointdataError("neither a dataset (no pointdata.json) nor a session folder (no session.toml)", path=p)


def save_rrd(dataset: str | Path, out_path: str | Path, session: str | None = None, **kwargs) -> InspectResult:
    """Write an .rrd of one dataset session (for ``pointdata demo``); ``res.message()`` says how to open it."""
    return inspect_dataset(dataset, session=session, out=out_path, **kwargs)


def default_rrd(path: str | Path, session: str | None = None) -> Path:
    """Where a viewer-only run (``--spawn``/``--serve`` without ``--save``) puts its .rrd."""
    stem = session or Path(path).resolve().name
    return Path(tempfile.gettempdir()) / "pointdata-inspect" / f"{stem}.rrd"


def viewer_command(rrd: str | Path | list[str | Path], mode: ViewerMode, *, web_port: int = WEB_PORT,
                   grpc_port: int = GRPC_PORT) -> list[str]:
    """The ``rerun`` command line that opens ``rrd`` (one file or several); always bound to 127.0.0.1.

    ``spawn``: the native viewer. ``serve``: a web viewer over HTTP on ``web_port`` (Rerun binds
    0.0.0.0 unless told otherwise, which would publish the data to the network).
    """
    base = [sys.executable, "-m", "rerun", "--bind", BIND]
    files = [str(p) for p in (rrd if isinstance(rrd, list) else [rrd])]
    if mode == "spawn":
        return [*base, "--port", str(grpc_port), *files]
    if mode == "serve":
        return [*base, "--serve-web", "--web-viewer-port", str(web_port), "--port", str(grpc_port), *files]
    raise PointdataError(f"unknown viewer mode {mode!r} (spawn or serve)")


def open_viewer(rrd: str | Path | list[str | Path], mode: ViewerMode, *, web_port: int = WEB_PORT, grpc_port: int = GRPC_PORT,
                wait: bool | None = None) -> subprocess.Popen:
    """Start a Rerun viewer on ``rrd``. ``spawn`` returns at once; ``serve`` waits until Ctrl-C."""
    cmd = viewer_command(rrd, mode, web_port=web_port, grpc_port=grpc_port)
    proc = subprocess.Popen(cmd, start_new_session=(mode == "spawn"), env=os.environ.copy())
    if wait if wait is not None else mode == "serve":
        try:
            proc.wait()
        except KeyboardInterrupt:
            proc.terminate()
            proc.wait(timeout=10)
    return proc
