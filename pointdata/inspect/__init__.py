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
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

import rerun as rr

from ..errors import PointdataError
from .dataset import load as _load_dataset
from .dataset import is_still, log_dataset_session, log_still_session, pick_sessions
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
    "inspect_sessions",
    "no_display_reason",
    "open_viewer",
    "private_rrd",
    "save_rrd",
    "stop_viewer",
    "viewer_command",
    "viewer_env",
    "web_url",
]

ViewerMode = Literal["spawn", "serve"]
BIND = "127.0.0.1"  # viewers and servers started by pointdata listen on this machine only
WEB_PORT = 9090
GRPC_PORT = 9876
ANALYTICS_ENV = "POINTDATA_RERUN_ANALYTICS"  # =1: leave Rerun's usage analytics as the user configured them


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
                         f" rerun --serve-web --bind {BIND} {self.rrd}, then the 'connect at' address it prints)")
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
                    world_up: str | None = None, mask_opacity: float | None = None) -> InspectResult:
    """Log one session of a dataset (``session``, or the first one ``where`` selects) to Rerun.

    Writes ``out`` (an .rrd) or logs into ``recording``. Only the selected rows are logged; when
    they span several sessions, the first (by name) is logged and the others are listed in the
    result. ``floor_height_m``: the camera's height above the floor, for the floor target g
    (CONVENTIONS: the floor is the plane z = -H of the camera frame O_c). ``world_up`` ("y"/"z"):
    show the scene in the MoCap world, reading the camera and finger poses again from the session's
    recording folder (recorded in pointdata.json); None: the camera frame O_c, from the dataset alone.
    A still-image collection (add-images) shows each image with its mask, H label and tags (no 3D).
    ``mask_opacity``: of the arm-mask overlay (default 0.55).
    """
    selection = selection or FrameSelection()
    path = _check_out(out, recording)
    root, info, samples = _load_dataset(dataset)
    rows, sessions = pick_sessions(samples, info, root, session=session, where=where)
    name = sessions[0]
    t0 = time.perf_counter()
    with _stream(recording, path) as rec:
        scene = _log_one(rec, root, info, rows[rows["session"] == name], name, selection=selection,
                         floor_height_m=floor_height_m, where=where, world_up=world_up, mask_opacity=mask_opacity)
        _finish(rec, scene)
    return InspectResult(path, [name], {name: scene.frames}, time.perf_counter() - t0, scene.image_bytes,
                         skipped_sessions=sessions[1:])


def _log_one(rec, root, info, rows, name, *, selection, floor_height_m, where, world_up, mask_opacity):
    if is_still(rows):
        if world_up is not None:
            raise PointdataError(f"--world-up needs a recording; session {name!r} holds still images (add-images)")
        return log_still_session(rec, root, info, rows, name, selection=selection, where=where,
                                 mask_opacity=mask_opacity)
    return log_dataset_session(rec, root, info, rows, name, selection=selection, floor_height_m=floor_height_m,
                               where=where, world_up=world_up, mask_opacity=mask_opacity)


def inspect_sessions(dataset: str | Path, out: str | Path, *, sessions: list[str] | None = None,
                     where: str | None = None, selection: FrameSelection | None = None,
                     floor_height_m: float | None = None, world_up: str | None = None,
                     mask_opacity: float | None = None) -> InspectResult:
    """Several sessions in ONE .rrd: one Rerun recording per session, picked in the viewer's recording list.

    ``sessions``: these names (in this order); None: every session ``where`` selects (all by default).
    Each session is logged on its own into a private temporary folder, then the parts and one blueprint
    (framing every session) are merged with ``rerun rrd merge``; memory while logging stays that of one session.
    """
    selection = selection or FrameSelection()
    path = _check_out(out, None)
    root, info, samples = _load_dataset(dataset)
    if sessions:
        for name in sessions:
            pick_sessions(samples, info, root, session=name, where=None)  # names an unknown session clearly
        rows, picked = pick_sessions(samples[samples["session"].isin(sessions)], info, root, session=None,
                                     where=where)
        order = [n for n in dict.fromkeys(sessions) if n in picked]
    else:
        rows, order = pick_sessions(samples, info, root, session=None, where=where)
    t0 = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="pointdata-inspect-"))
    try:
        scenes, frames, image_bytes, notes = [], {}, 0, []
        for i, name in enumerate(order):
            rec = rr.RecordingStream(APPLICATION_ID)
            part = work / f"{i:04d}.rrd"
            rec.save(part)
            try:
                scene = _log_one(rec, root, info, rows[rows["session"] == name], name, selection=selection,
                                 floor_height_m=floor_height_m, where=where, world_up=world_up,
                                 mask_opacity=mask_opacity)
                rec.flush()
            finally:
                rec.disconnect()
            scenes.append(scene)
            frames[name] = scene.frames
            image_bytes += scene.image_bytes
            notes += scene.notes
        _union_blueprint(scenes).save(APPLICATION_ID, work / "blueprint.rbl")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp_out = work / "merged.rrd"
        parts = [str(work / f"{i:04d}.rrd") for i in range(len(order))] + [str(work / "blueprint.rbl")]
        run = subprocess.run([sys.executable, "-m", "rerun", "rrd", "merge", *parts, "-o", str(tmp_out)],
                             capture_output=True, text=True, env=viewer_env())
        if run.returncode != 0 or not tmp_out.is_file():
            tail = (run.stderr or run.stdout).strip().splitlines()[-1:] or ["no output"]
            raise PointdataError(f"rerun rrd merge failed: {tail[0]}", path=path)
        shutil.move(str(tmp_out), path)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    res = InspectResult(path, order, frames, time.perf_counter() - t0, image_bytes, notes=notes)
    if len(order) > 1:
        res.notes.append(f"{len(order)} sessions, one recording each: pick one in the viewer's recording list")
    return res


def _union_blueprint(scenes: list) -> "rr.blueprint.Blueprint":
    """One blueprint that fits every session: the union of their plots, a 3D eye framing them all."""
    recorded = [s for s in scenes if isinstance(s, Scene)]
    if not recorded:
        return scenes[0].blueprint()
    u = Scene(rec=None, intrinsics=recorded[0].intrinsics, floor_height_m=recorded[0].floor_height_m)  # type: ignore[arg-type]
    u.up = recorded[0].up
    for s in recorded:
        u.series += [p for p in s.series if p not in u.series]
        u.camera_forward += s.camera_forward
        if s.bounds is not None:
            u.bounds = s.bounds if u.bounds is None else np.stack([np.minimum(u.bounds[0], s.bounds[0]),
                                                                   np.maximum(u.bounds[1], s.bounds[1])])
    return u.blueprint()


def inspect_all_sessions(dataset: str | Path, out_dir: str | Path, *, where: str | None = None,
                         selection: FrameSelection | None = None, floor_height_m: float | None = None,
                         world_up: str | None = None, mask_opacity: float | None = None) -> list[InspectResult]:
    """Every session ``where`` selects (all by default), one after the other: ``out_dir/<session>.rrd`` each.

    One file per session (the viewer opens several: ``rerun out_dir/*.rrd``). For one file holding
    them all, see :func:`inspect_sessions`. ``world_up``: as in :func:`inspect_dataset`.
    """
    root, info, samples = _load_dataset(dataset)
    _, sessions = pick_sessions(samples, info, root, session=None, where=where)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise PointdataError("exists and is not a folder; --all-sessions writes one .rrd per session into a folder",
                             path=out)
    return [inspect_dataset(root, session=name, where=where, out=out / f"{name}.rrd", selection=selection,
                            floor_height_m=floor_height_m, world_up=world_up, mask_opacity=mask_opacity)
            for name in sessions]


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
    """Where a viewer-only run (``--spawn``/``--serve`` without ``--save``) puts its .rrd: see :func:`private_rrd`."""
    return private_rrd(session or Path(path).resolve().name)


def private_rrd(stem: str) -> Path:
    """A new private temporary folder (mode 700, its own per run and user) and ``<stem>.rrd`` in it."""
    return Path(tempfile.mkdtemp(prefix="pointdata-inspect-")) / f"{stem}.rrd"


def viewer_env() -> dict[str, str]:
    """The environment for the Rerun programs pointdata starts: Rerun's usage analytics off.

    Rerun's native programs skip analytics when ``CI`` is set (re_analytics: "Analytics disabled on
    CI"), unless ``FORCE_RERUN_ANALYTICS`` is; this touches only the child's environment, never the
    user's Rerun config. ``POINTDATA_RERUN_ANALYTICS=1`` leaves the environment as it is.
    """
    env = os.environ.copy()
    if env.get(ANALYTICS_ENV) == "1":
        return env
    env["CI"] = "1"
    env.pop("FORCE_RERUN_ANALYTICS", None)
    return env


def web_url(web_port: int = WEB_PORT, grpc_port: int = GRPC_PORT) -> str:
    """The address that opens the served web viewer ON the data (the bare page shows Rerun's welcome screen)."""
    proxy = urllib.parse.quote(f"rerun+http://{BIND}:{grpc_port}/proxy", safe="")
    return f"http://{BIND}:{web_port}/?url={proxy}"


def no_display_reason() -> str | None:
    """Why a native viewer window cannot open here (Linux without $DISPLAY / $WAYLAND_DISPLAY), else None."""
    if not sys.platform.startswith("linux"):
        return None
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return None
    return "no display here ($DISPLAY and $WAYLAND_DISPLAY are unset), so the native viewer cannot open a window"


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


def stop_viewer(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """Stop a viewer started by :func:`open_viewer` and everything it started (its process group).

    ``python -m rerun`` is a wrapper: the viewer binary is its child, so stopping only the wrapper's
    pid would leave the server running.
    """
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            proc.wait(timeout=timeout)
            return
        except subprocess.TimeoutExpired:
            continue


def open_viewer(rrd: str | Path | list[str | Path], mode: ViewerMode, *, web_port: int = WEB_PORT, grpc_port: int = GRPC_PORT,
                wait: bool | None = None) -> subprocess.Popen:
    """Start a Rerun viewer on ``rrd`` in its own process group, analytics off (:func:`viewer_env`).

    ``spawn`` returns at once (the viewer lives on); ``serve`` waits until Ctrl-C (or SIGTERM /
    SIGHUP), then stops the whole group (:func:`stop_viewer`); a viewer that ends on its own with an
    error (a port in use) raises PointdataError.
    """
    cmd = viewer_command(rrd, mode, web_port=web_port, grpc_port=grpc_port)
    if not (wait if wait is not None else mode == "serve"):
        return subprocess.Popen(cmd, start_new_session=True, env=viewer_env())
    # the viewer has its own process group, so the terminal's signals do not reach it: a SIGTERM
    # (kill) or SIGHUP (terminal or ssh session closed) to pointdata must stop it as Ctrl-C does
    stopped = False
    with _stop_on_term() as term:
        proc = subprocess.Popen(cmd, start_new_session=True, env=viewer_env())
        try:
            term.arm()  # a signal that came while the viewer was starting is raised here, now proc can be stopped
            proc.wait()
        except (KeyboardInterrupt, _Terminated):
            stopped = True
        finally:
            stop_viewer(proc)
    if not stopped and proc.returncode:  # it ended on its own, failing (a port in use, a bad file)
        ports = f"127.0.0.1:{web_port} (web), 127.0.0.1:{grpc_port} (gRPC)" if mode == "serve" else f"127.0.0.1:{grpc_port}"
        raise PointdataError(f"the Rerun viewer exited with code {proc.returncode} (its message is above); if a port "
                             f"is in use ({ports}), give others with --web-port / --grpc-port")
    return proc


class _Terminated(Exception):
    """SIGTERM / SIGHUP while a served viewer runs."""


class _TermState:
    """SIGTERM / SIGHUP raise _Terminated once armed; before (the viewer still starting, inside
    subprocess.Popen, where an exception would lose the started process) they are held until arm()."""

    def __init__(self) -> None:
        self.armed = False
        self.pending: int | None = None

    def handler(self, signum, frame) -> None:
        if not self.armed:
            self.pending = signum
            return
        raise _Terminated(signum)

    def arm(self) -> None:
        self.armed = True
        if self.pending is not None:
            raise _Terminated(self.pending)


@contextlib.contextmanager
def _stop_on_term():
    state = _TermState()
    handler = state.handler

    old = {}
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is None:
            continue
        try:
            old[sig] = signal.signal(sig, handler)
        except ValueError:  # not the main thread: signals cannot be caught here
            pass
    try:
        yield state
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
