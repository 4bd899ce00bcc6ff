"""Fault campaign: kill -9 every writing command at random moments (shared by the CI test and the bench).

For each command: run it once to completion on a copy of a template dataset (the reference "after"
state); then, for each kill, on a fresh copy: start the command in a child process, ``SIGKILL`` it
after a random delay in [0, T] or, every other kill, in [0.85 T, 1.3 T] around the commit (T: the
reference run's duration), and check

1. ``validate`` finds no problem;
2. the dataset is exactly as before (the kill came before the commit) or exactly the reference
   state (it came after): nothing that was there before is missing or changed, nothing half-written;
3. running the same command again exits 0 and gives exactly the reference state (and leaves no
   staging folder behind).

Children are forked from a process that has pointdata imported (a real process, killed for real, but
without 2-4 s of Python start-up per run), and run the real CLI (``pointdata.cli.app``).
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq

VOLATILE_INFO = ("updated_at", "pointdata_version")
VOLATILE_SESSION = ("ingested_at", "added_at")


def run_cli(args: list[str], log: Path, kill_after_s: float | None = None) -> tuple[int | None, float]:
    """Run ``pointdata ARGS`` in a forked child; SIGKILL it after ``kill_after_s``. Returns (exit code or
    None if killed, seconds it ran)."""
    sys.stdout.flush()
    sys.stderr.flush()
    t0 = time.monotonic()
    pid = os.fork()
    if pid == 0:  # the child: the real CLI, its output to a log
        code = 1
        try:
            fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            from pointdata.cli import app

            try:
                app(args=[str(a) for a in args], prog_name="pointdata")
                code = 0
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except BaseException:  # noqa: BLE001 - anything else: report and fail
            import traceback

            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status), time.monotonic() - t0
        if kill_after_s is not None and time.monotonic() - t0 >= kill_after_s:
            os.kill(pid, signal.SIGKILL)
            _, status = os.waitpid(pid, 0)
            code = os.waitstatus_to_exitcode(status)
            return (None if code == -signal.SIGKILL else code), time.monotonic() - t0
        time.sleep(0.002)


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def state(ds: Path) -> dict:
    """Everything a user can see in a dataset, comparable with ``==`` (volatile timestamps left out)."""
    from pointdata.splits import list_splits, read_split

    t = pq.read_table(ds / "samples.parquet").replace_schema_metadata(None).sort_by("sample_id")
    info = json.loads((ds / "pointdata.json").read_text())
    for k in VOLATILE_INFO:
        info.pop(k, None)
    for s in info.get("sessions", {}).values():
        for k in VOLATILE_SESSION:
            s.pop(k, None)
    files = {}
    for sub in ("images", "masks", "views", "sync"):
        for p in sorted((ds / sub).rglob("*")) if (ds / sub).is_dir() else []:
            rel = p.relative_to(ds)
            if p.is_file() and not any(x.startswith(".") for x in rel.parts) and not p.name.endswith(".tmp"):
                files[rel.as_posix()] = _sha(p)
    splits = {}
    for name in list_splits(ds):
        table, doc = read_split(ds, name)
        splits[name] = (doc["assignment_sha256"], json.dumps(doc["config"], sort_keys=True),
                        hashlib.sha256(table.sort_values("sample_id").to_csv(index=False).encode()).hexdigest())
    return {"samples": t.to_pydict(), "schema": str(t.schema), "info": info, "files": files, "splits": splits}


@dataclass
class Case:
    name: str
    args: list[str]  # "{ds}" is replaced by the dataset folder


@dataclass
class Outcome:
    command: str
    kills: int = 0
    before_commit: int = 0  # the dataset was exactly as before
    after_commit: int = 0  # the dataset was exactly the finished state
    finished_first: int = 0  # the command ended before the kill came
    reruns_ok: int = 0
    ref_s: float = 0.0
    failures: list[str] = field(default_factory=list)


def make_template(root: Path) -> tuple[Path, dict[str, Case]]:
    """A small dataset (two recorded sessions, an image collection with masks) and the writing commands."""
    from pointdata.curation.images import add_images, scan_folder
    from pointdata.curation.masks import import_masks
    from pointdata.ingest import ingest
    from tests.factories import make_session

    s0 = make_session(root / "rec", "s0", seconds=0.5, participant="P03", seed=3)
    s1 = make_session(root / "rec", "s1", seconds=1.0, participant="P01", seed=1)
    s2 = make_session(root / "rec", "s2", seconds=1.5, participant="P04", seed=2)
    rng = np.random.default_rng(0)

    def shots(folder: Path, names) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        for n in names:
            cv2.imwrite(str(folder / n), rng.integers(0, 255, (240, 320, 3), dtype=np.uint8))
        return folder

    def masks(folder: Path, names) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        for n in names:
            m = np.zeros((240, 320), np.uint8)
            m[60:200, 100:220] = 255
            cv2.imwrite(str(folder / n), m)
        return folder

    sh1 = shots(root / "shots1", [f"img_{i}.png" for i in range(6)])
    sh2 = shots(root / "shots2", [f"pic_{i}.png" for i in range(6)])
    m1 = masks(root / "masks1", ["img_0.png", "img_1.png"])
    m2 = masks(root / "masks2", ["img_2.png", "img_3.png", "img_4.png"])
    (root / "labels.csv").write_text("original_name,pointing\nimg_0.png,true\nimg_1.png,false\nimg_2.png,true\n")
    ds = root / "template"
    ingest([s0, s1], ds, progress=False, jobs=1)
    add_images(scan_folder(sh1, participant="P02", environment="lab"), ds)
    import_masks(ds, m1, fmt="png")
    cases = {c.name: c for c in [
        Case("ingest", ["ingest", str(s2), "--out", "{ds}", "-q", "--jobs", "1"]),
        Case("add-images", ["add-images", str(sh2), "--dataset", "{ds}", "--participant", "P05", "--environment", "park"]),
        Case("masks import", ["masks", "import", "{ds}", str(m2), "--format", "png"]),
        Case("labels import", ["labels", "import", "{ds}", str(root / "labels.csv")]),
        Case("labels set", ["labels", "set", "{ds}", "--where", "session == 's1'", "--pointing", "true"]),
        Case("tags add", ["tags", "add", "{ds}", "--tag", "gloves", "--all"]),
        Case("crops", ["crops", "{ds}", "--name", "arm", "--all-samples", "--overwrite"]),
        Case("split", ["split", "{ds}", "--name", "main", "--test-fraction", "0.34"]),
    ]}
    return ds, cases


def campaign(template: Path, case: Case, kills: int, work: Path, seed: int = 0) -> Outcome:
    from pointdata.dataset import validate

    rnd = random.Random(f"{seed}:{case.name}")
    out = Outcome(case.name)
    work.mkdir(parents=True, exist_ok=True)
    before = state(template)

    def args(ds: Path) -> list[str]:
        return [a.replace("{ds}", str(ds)) for a in case.args]

    ref_ds = work / "ref"
    shutil.copytree(template, ref_ds)
    code, out.ref_s = run_cli(args(ref_ds), work / "ref.log")
    if code != 0:
        out.failures.append(f"reference run exited {code}: {(work / 'ref.log').read_text()[-2000:]}")
        return out
    ref = state(ref_ds)
    assert ref != before, f"{case.name}: the command changes nothing; the campaign would prove nothing"
    for k in range(kills):
        ds = work / f"k{k}"
        shutil.copytree(template, ds)
        # half anywhere in the run, half around its end (where the commit is)
        delay = out.ref_s * (rnd.uniform(0.0, 1.0) if k % 2 == 0 else rnd.uniform(0.85, 1.3))
        code, _ = run_cli(args(ds), work / f"k{k}.log", kill_after_s=delay)
        out.kills += 1
        if code is not None:
            out.finished_first += 1
            if code != 0:
                out.failures.append(f"kill {k}: ended by itself with exit {code}")
        problems = validate(ds)
        if problems:
            out.failures.append(f"kill {k} at {delay:.3f}s: validate: {problems[:3]}")
        now = state(ds)
        if now == before:
            out.before_commit += 1
        elif now == ref:
            out.after_commit += 1
        else:
            out.failures.append(f"kill {k} at {delay:.3f}s: the dataset is neither as before nor as finished")
        code, _ = run_cli(args(ds), work / f"k{k}.rerun.log")
        if code == 0 and state(ds) == ref and not list(ds.glob(".staging-*")):
            out.reruns_ok += 1
        else:
            out.failures.append(f"kill {k}: rerun exited {code}, state {'=' if state(ds) == ref else '!='} reference, "
                                f"staging left: {[p.name for p in ds.glob('.staging-*')]}: "
                                f"{(work / f'k{k}.rerun.log').read_text()[-500:]}")
        shutil.rmtree(ds, ignore_errors=True)
    return out
