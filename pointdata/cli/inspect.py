"""``pointdata inspect``: argument parsing only; the work is in :mod:`pointdata.inspect`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import fail, friendly


def register(app: typer.Typer) -> None:
    @app.command()
    @friendly
    def inspect(
        path: Annotated[Path, typer.Argument(help="A dataset folder, or a session folder (raw recording, before ingest).")],
        session: Annotated[Optional[str], typer.Option("--session", "-s", help="Dataset session to show.")] = None,
        where: Annotated[Optional[str], typer.Option(help="Sample query (see `--where` syntax); its first session is shown.")] = None,
        save: Annotated[Optional[Path], typer.Option(help="Write the recording to this .rrd file (a folder with --all-sessions).")] = None,
        all_sessions: Annotated[bool, typer.Option("--all-sessions", help="Every selected session, one .rrd each (one at a time).")] = False,
        spawn: Annotated[bool, typer.Option("--spawn", help="Open the native Rerun viewer (bound to 127.0.0.1).")] = False,
        serve: Annotated[bool, typer.Option("--serve", help="Serve a web viewer on 127.0.0.1 until Ctrl-C.")] = False,
        every: Annotated[int, typer.Option(help="Log every N-th frame.")] = 1,
        rate: Annotated[Optional[float], typer.Option(help="Log at most this many frames per second of recording.")] = None,
        max_frames: Annotated[Optional[int], typer.Option(help="Log at most this many frames.")] = None,
        floor_height: Annotated[Optional[float], typer.Option(help="Camera height above the floor, m: show the floor target g.")] = None,
        world_up: Annotated[Optional[str], typer.Option(help="The MoCap world's up axis, y (Motive) or z. Raw recordings: default y. Datasets: show the MoCap world (re-reads the session's recording) instead of the camera frame.")] = None,
        no_video: Annotated[bool, typer.Option("--no-video", help="Raw recordings from an MP4: log JPEG frames, not the video.")] = False,
        web_port: Annotated[int, typer.Option(help="--serve: HTTP port of the web viewer.")] = 9090,
        grpc_port: Annotated[int, typer.Option(help="--spawn/--serve: gRPC port of the viewer.")] = 9876,
    ):
        """Show a dataset session or a raw recording in Rerun: image + labels, 3D scene, time series.

        Without --save/--spawn/--serve it writes ./<session>.rrd.
        """
        from ..inspect import FrameSelection, default_rrd, inspect_all_sessions, inspect_path, open_viewer

        if spawn and serve:
            fail("give --spawn or --serve, not both")
        is_dataset = (path / "pointdata.json").is_file()
        selection = FrameSelection(every=every, rate_hz=rate, max_frames=max_frames)
        if all_sessions:
            if not is_dataset or session is not None:
                fail("--all-sessions applies to a dataset, without --session")
            folder = save or (default_rrd(path).with_suffix("") if (spawn or serve) else Path(f"{path.resolve().name}-rrd"))
            results = inspect_all_sessions(path, folder, where=where, selection=selection, floor_height_m=floor_height)
            for res in results:
                typer.echo(res.message())
            files = [res.rrd for res in results]
            if spawn or serve:
                if serve:
                    typer.echo(f"serving the web viewer at http://127.0.0.1:{web_port} (this machine only); Ctrl-C to stop")
                open_viewer(files, "spawn" if spawn else "serve", web_port=web_port, grpc_port=grpc_port)
            else:
                typer.echo(f"open them all with:  rerun {folder}/*.rrd")
            return
        if save is None:
            name = session
            if is_dataset and name is None:  # the session that will be shown names the file
                from ..inspect.dataset import load, pick_sessions

                root, info, samples = load(path)
                name = pick_sessions(samples, info, root, session=None, where=where)[1][0]
            if not is_dataset and (path / "session.toml").is_file():
                from ..session import load_session

                name = load_session(path).name
            name = name or path.resolve().name
            save = default_rrd(path, name) if (spawn or serve) else Path(f"{name}.rrd")
        kwargs = dict(out=save, selection=selection, floor_height_m=floor_height)
        if is_dataset:
            kwargs.update(session=session, where=where, world_up=world_up)
        else:
            if session is not None or where is not None:
                fail(f"--session/--where apply to datasets; {path} is not one (no pointdata.json)")
            kwargs.update(world_up=world_up or "y", video=not no_video)
        res = inspect_path(path, **kwargs)
        typer.echo(res.message())
        if spawn or serve:
            mode = "spawn" if spawn else "serve"
            if serve:
                typer.echo(f"serving the web viewer at http://127.0.0.1:{web_port} (this machine only); Ctrl-C to stop")
            else:
                typer.echo(f"starting the Rerun viewer on {res.rrd} (listening on 127.0.0.1:{grpc_port} only)")
            open_viewer(res.rrd, mode, web_port=web_port, grpc_port=grpc_port)
