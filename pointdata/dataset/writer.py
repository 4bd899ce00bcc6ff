"""Safe writes to a dataset folder: stage everything, then commit in a few renames.

A failed or interrupted ingest leaves the dataset as it was (new datasets are built in a
hidden sibling folder and renamed into place; existing ones get new session folders staged
inside ``.staging-*`` and swapped in, with samples.parquet and pointdata.json replaced last).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Iterable

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .. import _fs
from .._version import __version__
from ..errors import DatasetError
from .lock import pid_alive, writer_lock
from .schema import COLUMNS, IMAGES_DIR, INFO_FILE, SAMPLES_FILE, SCHEMA, DatasetInfo


def now_iso() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def is_dataset(path: Path) -> bool:
    return (path / INFO_FILE).is_file()


def check_target(out: Path) -> bool:
    """True when ``out`` is an existing dataset, False when it is absent or an empty folder.

    Anything else (a file, a folder holding other things) is refused: pointdata never writes
    into a folder it did not create.
    """
    if not out.exists():
        return False
    if not out.is_dir():
        raise DatasetError("exists and is not a folder", path=out)
    if is_dataset(out):
        DatasetInfo.load(out)  # schema version check
        return True
    if any(out.iterdir()):
        raise DatasetError(
            "folder holds something other than a pointdata dataset (no pointdata.json); "
            "give a new or empty folder",
            path=out,
        )
    return False


def to_table(df: pd.DataFrame) -> pa.Table:
    """samples DataFrame -> arrow table with the contract's schema (column order and types)."""
    missing = [c for c in COLUMNS if c not in df.columns]
    required = [c for c in missing if not COLUMNS[c][1]]
    if required:
        raise DatasetError(f"samples lack required columns {required}")
    if missing:  # nullable columns added by a later schema: null until a tool sets them
        df = df.assign(**{c: pd.Series([None] * len(df), dtype=object, index=df.index) for c in missing})
    extra = [c for c in df.columns if c not in COLUMNS]
    schema = SCHEMA
    for c in extra:  # columns added by later tools are kept, after the contract's
        schema = schema.append(pa.field(c, pa.Table.from_pandas(df[[c]], preserve_index=False).schema.field(c).type))
    return pa.Table.from_pandas(df[list(COLUMNS) + extra], schema=schema, preserve_index=False)


def write_samples(path: Path, df: pd.DataFrame) -> None:
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(to_table(df), tmp)
    os.replace(tmp, path)


def write_info(dataset: Path, info: DatasetInfo) -> None:
    info.pointdata_version = __version__
    info.updated_at = now_iso()
    tmp = dataset / (INFO_FILE + ".tmp")
    tmp.write_text(info.to_json(), encoding="utf-8")
    os.replace(tmp, dataset / INFO_FILE)


OWNER_FILE = ".owner-pid"


JOURNAL_FILE = "COMMIT.json"  # in a staging folder: the commit had begun; the next writer finishes it


def publish(stage: Path, out: Path, replace: list[str], remove: list[str] = ()) -> None:
    """Move ``replace`` (paths relative to ``stage``: folders, then files) into ``out``, replacing what is
    there, and move ``remove`` (relative to ``out``) away; then delete ``stage``.

    A journal is written first, so a writer killed half-way through these renames leaves a staging
    folder that the next writer rolls forward (:func:`remove_stale_staging`): the dataset goes from
    the old state to the new one, never stays between them. Put samples.parquet and pointdata.json
    last in ``replace``.
    """
    tmp = stage / (JOURNAL_FILE + ".tmp")
    tmp.write_text(json.dumps({"replace": list(replace), "remove": list(remove)}), encoding="utf-8")
    os.replace(tmp, stage / JOURNAL_FILE)
    roll_forward(stage, out)


def roll_forward(stage: Path, out: Path) -> None:
    """Finish the commit journalled in ``stage`` (idempotent: any step may already be done)."""
    j = json.loads((stage / JOURNAL_FILE).read_text(encoding="utf-8"))
    old = stage / ".replaced"
    old.mkdir(exist_ok=True)
    for rel in j.get("remove", []):
        dst = out / rel
        if dst.exists():
            bak = old / rel.replace("/", "__")
            if bak.exists():
                shutil.rmtree(bak, ignore_errors=True)
            os.rename(dst, bak)
    for rel in j.get("replace", []):
        src, dst = stage / rel, out / rel
        if not src.exists():
            continue  # moved already
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_dir():
            if dst.exists():  # still the old one: the new one has not been moved yet
                bak = old / rel.replace("/", "__")
                if bak.exists():
                    shutil.rmtree(bak, ignore_errors=True)
                os.rename(dst, bak)
            os.rename(src, dst)
        else:
            os.replace(src, dst)
    shutil.rmtree(stage, ignore_errors=True)


def remove_stale_staging(parent: Path, prefix: str) -> list[Path]:
    """Clean up staging folders left by a killed writer (its process is gone): finish a commit that
    had begun (its journal is there), delete the others. Never touches a live one. Call it holding
    the dataset's writer lock: then a staging folder without its owner file is a writer's that was
    killed between creating it and naming itself (no other writer can be creating one now)."""
    removed = []
    for d in parent.glob(prefix + "*"):
        if not d.is_dir():
            continue
        try:
            pid = int((d / OWNER_FILE).read_text().strip())
        except (OSError, ValueError):
            pid = None
        if pid is None or (pid != os.getpid() and not pid_alive(pid)):
            if (d / JOURNAL_FILE).is_file():
                roll_forward(d, parent)
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


class StagedWrite:
    """Context manager: ``stage`` is where new files go; ``commit()`` publishes them atomically enough.

    Without a commit (an exception, Ctrl-C) the staged files are removed and the dataset is untouched.
    """

    def __init__(self, out: Path, command: str = "write"):
        self.out = Path(out)
        # the dataset's writer lock (re-entrant: callers that took it already keep it), held until exit
        self._lock = writer_lock(self.out, command)
        self._lock.__enter__()
        try:
            self.existing = check_target(self.out)
            parent = self.out if self.existing else self.out.resolve().parent
            parent.mkdir(parents=True, exist_ok=True)
            prefix = ".staging-" if self.existing else f".{self.out.name}.staging-"
            remove_stale_staging(parent, prefix)
            self.stage = Path(_fs.mkdtemp(prefix=prefix, dir=parent))
            (self.stage / OWNER_FILE).write_text(f"{os.getpid()}\n")
        except BaseException:
            self._lock.__exit__(None, None, None)
            raise
        self.committed = False

    def __enter__(self) -> StagedWrite:
        return self

    def __exit__(self, *exc) -> None:
        try:
            if not self.committed:
                shutil.rmtree(self.stage, ignore_errors=True)
        finally:
            self._lock.__exit__(None, None, None)

    def commit(self, samples: pd.DataFrame, info: DatasetInfo, sessions: Iterable[str] = (), *,
               replace: Iterable[str] | None = None) -> None:
        """Publish the staged files with ``samples`` and ``info`` (written here, last).

        ``replace``: the staged paths (relative, folders or files) that replace the dataset's; by default
        the image folders of ``sessions``, a session whose folder is not staged losing its folder
        (``remove``). Anything else in the stage is published only for a new dataset.
        """
        if not self.existing:
            info.created_at = info.created_at or now_iso()
            write_samples(self.stage / SAMPLES_FILE, samples)
            write_info(self.stage, info)
            (self.stage / OWNER_FILE).unlink(missing_ok=True)
            if self.out.exists():
                self.out.rmdir()  # empty (checked)
            os.rename(self.stage, self.out)
        else:  # everything staged first, then a journalled commit (rolled forward if killed half-way)
            write_samples(self.stage / SAMPLES_FILE, samples)
            write_info(self.stage, info)
            if replace is None:
                folders = [f"{IMAGES_DIR}/{s}" for s in sessions]
                replace = [f for f in folders if (self.stage / f).exists()]
                remove = [f for f in folders if not (self.stage / f).exists()]
            else:
                replace, remove = list(replace), []
            self.committed = True  # from here on the journal decides: never delete the stage on an error
            publish(self.stage, self.out, [*replace, SAMPLES_FILE, INFO_FILE], remove)
        self.committed = True
