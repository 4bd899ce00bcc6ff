"""``pointdata inspect``: argument parsing only; the work is in :mod:`pointdata.inspect`."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import fail, friendly


class WorldUp(str, Enum):
    """``inspect --world-up`` (pointdata.inspect.world.WORLD_UP)."""

    y = "y"
    z = "z"


def register(app: typer.Typer) -> None:
    @app.command()
    @friendly
    def inspect(
        path: Annotated[Path, typer.Argument(help="A dataset folder, or a session folder (raw recording, before ingest).")],
        session: Annotated[Optional[list[str]], typer.Option("--session", "-s", help="Dataset session to show; give it several times for several sessions in one .rrd.")] = None,
        where: Annotated[Optional[str], typer.Option(help="Sample query (see `--where` syntax); its first session is shown.")] = None,
        save: Annotated[Optional[Path], typer.Option(help="Write the recording to this .rrd file (with --all-sessions: a folder gives one .rrd per session).")] = None,
        all_sessions: Annotated[bool, typer.Option("--all-sessions", help="Every selected session in one .rrd (one recording each, picked in the viewer).")] = False,
        spawn: Annotated[bool, typer.Option("--spawn", help="Open the native Rerun viewer (bound to 127.0.0.1; needs a display).")] = False,
        serve: Annotated[bool, typer.Option("--serve", help="Serve a web viewer on 127.0.0.1 until Ctrl-C; prints the address that shows the data.")] = False,
        every: Annotated[int, typer.Option(help="Log every N-th frame.")] = 1,
        rate: Annotated[Optional[float], typer.Option(help="Log at most this many frames per second of recording.")] = None,
        max_frames: Annotated[Optional[int], typer.Option(help="Log at most this many frames.")] = None,
        floor_height: Annotated[Optional[float], typer.Option(help="Camera height above the floor, m: show the floor target g and the floor plane.")] = None,
        world_up: Annotated[Optional[WorldUp], typer.Option(help="The MoCap world's up axis, y (Motive) or z. Raw recordings: default y. Datasets: show the MoCap world (re-reads the session's recording) instead of the camera frame.")] = None,
        no_video: Annotated[bool, typer.Option("--no-video", help="Raw recordings from an MP4: log JPEG frames, not the video.")] = False,
        mask_opacity: Annotated[float, typer.Option(help="Opacity of the arm-mask overlay, 0..1 (hide/show it with its eye icon in the viewer).")] = 0.55,
        web_port: Annotated[int, typer.Option(help="--serve: HTTP port of the web viewer.")] = 9090,
        grpc_port: Annotated[int, typer.Option(help="--spawn/--serve: gRPC port of the viewer.")] = 9876,
    ):
        """Show a dataset session or a raw recording in Rerun: image + labels, 3D scene, time series.

        Without --save/--spawn/--serve it writes ./<session>.rrd. Rerun's usage analytics are off in
        the viewers it starts (POINTDATA_RERUN_ANALYTICS=1 leaves them as Rerun is configured).
        """
        world_up = world_up.value if world_up is not None else None
        from ..inspect import (FrameSelection, inspect_all_sessions, inspect_path, inspect_sessions,
                               no_display_reason, open_viewer, private_rrd, web_url)

        if spawn and serve:
            fail("give --spawn or --serve, not both")
        if spawn and (reason := no_display_reason()):
            fail(f"{reason}: use --save FILE.rrd (and open it where there is a display) or --serve "
                 "(a web viewer on 127.0.0.1, reachable through an ssh tunnel)")
        if not 0.0 <= mask_opacity <= 1.0:
            fail(f"--mask-opacity must be within 0..1, got {mask_opacity}")
        is_dataset = (path / "pointdata.json").is_file()
        selection = FrameSelection(every=every, rate_hz=rate, max_frames=max_frames)
        sessions = list(session or [])
        viewer = spawn or serve
        if all_sessions or len(sessions) > 1:
            if not is_dataset:
                fail(f"--all-sessions and several --session apply to datasets; {path} is not one (no pointdata.json)")
            if all_sessions and sessions:
                fail("give --all-sessions or --session, not both")
            if all_sessions and save is not None and save.suffix != ".rrd":  # a folder: one .rrd per session
                results = inspect_all_sessions(path, save, where=where, selection=selection,
                                               floor_height_m=floor_height, world_up=world_up,
                                               mask_opacity=mask_opacity)
                for res in results:
                    typer.echo(res.message())
                files = [res.rrd for res in results]
                if viewer:
                    _view(files, spawn, web_port, grpc_port, open_viewer, web_url)
                else:
                    typer.echo(f"open them all with:  rerun {save}/*.rrd")
                return
            name = f"{path.resolve().name}-sessions"
            out = save or (private_rrd(name) if viewer else Path(f"{name}.rrd"))
            res = inspect_sessions(path, out, sessions=sessions or None, where=where, selection=selection,
                                   floor_height_m=floor_height, world_up=world_up, mask_opacity=mask_opacity)
            typer.echo(res.message())
            if viewer:
                _view(res.rrd, spawn, web_port, grpc_port, open_viewer, web_url, temporary=save is None)
            return
        one = sessions[0] if sessions else None
        temporary = save is None and viewer
        if save is None:
            name = one
            if is_dataset and name is None:  # the session that will be shown names the file
                from ..inspect.dataset import load, pick_sessions

                root, info, samples = load(path)
                name = pick_sessions(samples, info, root, session=None, where=where)[1][0]
            if not is_dataset and (path / "session.toml").is_file():
                from ..session import load_session

                name = load_session(path).name
            name = name or path.resolve().name
            save = private_rrd(name) if viewer else Path(f"{name}.rrd")
        kwargs = dict(out=save, selection=selection, floor_height_m=floor_height)
        if is_dataset:
            kwargs.update(session=one, where=where, world_up=world_up, mask_opacity=mask_opacity)
        else:
            if one is not None or where is not None:
                fail(f"--session/--where apply to datasets; {path} is not one (no pointdata.json)")
            kwargs.update(world_up=world_up or "y", video=not no_video)
        res = inspect_path(path, **kwargs)
        typer.echo(res.message())
        if viewer:
            _view(res.rrd, spawn, web_port, grpc_port, open_viewer, web_url, temporary=temporary)


def _view(rrd, spawn: bool, web_port: int, grpc_port: int, open_viewer, web_url, temporary: bool = False) -> None:
    """Open the viewer. ``temporary``: ``rrd`` is in a private temporary folder (no --save); the
    served viewer's is removed when the server stops (the native viewer reads it after we return)."""
    if spawn:
        typer.echo(f"starting the Rerun viewer (listening on 127.0.0.1:{grpc_port} only)")
        open_viewer(rrd, "spawn", web_port=web_port, grpc_port=grpc_port)
        return
    typer.echo(f"serving the web viewer (this machine only); open\n  {web_url(web_port, grpc_port)}\n"
               "Ctrl-C stops the server")
    try:
        open_viewer(rrd, "serve", web_port=web_port, grpc_port=grpc_port)
    finally:
        if temporary:
            import shutil

            shutil.rmtree(Path(rrd).parent, ignore_errors=True)
