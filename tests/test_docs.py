"""Every code example in README.md and docs/*.md runs, so the docs cannot drift from the program.

Per markdown file, its ```bash / ```sh and ```python blocks run in order in one temporary folder
(later blocks see what earlier ones made):

- shell blocks are split into commands (``\\`` continuations joined, ``#`` comments dropped);
  ``pointdata ...`` runs in this process through the CLI (typer's runner: no interpreter start-up
  per command) and must exit 0, or the code given by a comment ``# exit N`` ending the line; any other
  command runs in bash (``python`` is this interpreter);
- python blocks run with ``exec`` in a fresh namespace;
- ``source .venv/bin/activate`` is skipped (the test runs inside the environment already).

Markers, an HTML comment on the line before the opening fence (invisible on GitHub):

- ``<!-- no-test -->``: illustrative (needs files or hardware the test does not have: a viewer,
  a real calibration rig, a vendor's recording); the block is not run;
- ``<!-- test-setup: ... -->``: shell commands, one per line, run first (hidden setup, e.g. a
  synthetic session standing in for the user's recording; ``$POINTDATA_REPO`` is the repository);
- ``<!-- test-fresh -->``: run this block in a new empty folder (it makes files that earlier
  blocks of the page already made);
- ``<!-- test-sub: OLD => NEW -->``: replace OLD by NEW in the block before running it, to keep
  the test fast (``--seconds 20 => --seconds 2``): the commands are the page's, on less data.
  ``POINTDATA_DOCS_FULL=1`` runs the pages as written, to regenerate the numbers they quote.

Other fences (```text, ```toml, bare ``` with program output) are not run.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^(?P<marks>(?:<!--(?:(?!-->).)*-->\n)*)```(?P<lang>[\w-]*)\n(?P<body>.*?)^```\s*$", re.S | re.M)
RUN = {"bash": "sh", "sh": "sh", "shell": "sh", "python": "py"}


def blocks(page: str) -> list[dict]:
    text = (ROOT / page).read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        kind = RUN.get(m.group("lang"))
        if kind is None:
            continue
        marks = m.group("marks")
        setup = [c.strip() for t in re.findall(r"<!-- test-setup:(.*?)-->", marks, re.S) for c in t.splitlines()
                 if c.strip()]
        body = m.group("body")
        if not os.environ.get("POINTDATA_DOCS_FULL"):
            for old, new in re.findall(r"<!-- test-sub: (.*?) => (.*?) -->", marks):
                assert old in body, f"{page}: test-sub {old!r} is not in its block"
                body = body.replace(old, new)
        out.append({"kind": kind, "body": body, "line": text[:m.start()].count("\n") + marks.count("\n") + 1,
                    "skip": "<!-- no-test -->" in marks, "setup": setup, "fresh": "<!-- test-fresh -->" in marks})
    return out


def commands(body: str) -> list[tuple[str, int]]:
    """(command line, expected exit code) for each command of a shell block."""
    out = []
    for line in re.sub(r"\\\n\s*", " ", body).splitlines():
        code = 0
        m = re.search(r"#\s*exit (\d+)\s*$", line)
        if m:
            code = int(m.group(1))
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        out.append((line, code))
    return out


def _glob(word: str, cwd: Path) -> list[str]:
    """The shell's pathname expansion of one word (a pattern that matches nothing stays as written)."""
    if word.startswith("-") or not any(c in word for c in "*?"):
        return [word]
    hits = sorted(str(p.relative_to(cwd)) for p in cwd.glob(word))
    return hits or [word]


def run_shell(line: str, code: int, cwd: Path, where: str) -> None:
    words = shlex.split(line, comments=True)
    if not words or words[:2] == ["source", ".venv/bin/activate"]:
        return
    if words[0] == "pointdata" and not any(w in ("|", ">", "&&", ";") for w in words):
        from typer.testing import CliRunner

        words = [x for w in words for x in _glob(w, cwd)]

        from pointdata.cli import app

        old = Path.cwd()
        os.chdir(cwd)
        try:
            r = CliRunner().invoke(app, words[1:])
        finally:
            os.chdir(old)
        assert r.exit_code == code, f"{where}: `{line.strip()}` exited {r.exit_code}:\n{r.output[-3000:]}"
        return
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "POINTDATA_REPO": str(ROOT)}
    p = subprocess.run(["bash", "-c", "set -euo pipefail\n" + line], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == code, f"{where}: `{line.strip()}` exited {p.returncode}:\n{p.stdout[-2000:]}{p.stderr[-2000:]}"


def run_python(body: str, cwd: Path, where: str) -> None:
    old = Path.cwd()
    os.chdir(cwd)
    try:
        exec(compile(body, where, "exec"), {"__name__": "__docs__"})
    finally:
        os.chdir(old)


@pytest.mark.parametrize("page", PAGES)
def test_docs_examples_run(page, tmp_path):
    todo = [b for b in blocks(page) if not b["skip"]]
    if not todo:
        pytest.skip(f"{page} has no runnable examples")
    cwd = tmp_path / "work"
    cwd.mkdir()
    for i, b in enumerate(todo):
        where = f"{page}:{b['line']}"
        if b["fresh"]:
            cwd = tmp_path / f"fresh{i}"
            cwd.mkdir()
        for cmd in b["setup"]:
            run_shell(cmd, 0, cwd, f"{where} (setup)")
        if b["kind"] == "py":
            run_python(b["body"], cwd, where)
        else:
            for line, code in commands(b["body"]):
                run_shell(line, code, cwd, where)


def test_every_runnable_looking_block_is_marked_or_run():
    """A bare ``` fence whose lines start with `pointdata ` is a command example: it must be ```bash
    (run) or marked <!-- no-test --> explicitly, so new examples are run by default."""
    bad = []
    for page in PAGES:
        text = (ROOT / page).read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            if m.group("lang") == "" and re.match(r"\s*pointdata ", m.group("body")):
                bad.append(f"{page}:{text[:m.start()].count(chr(10)) + 1}")
    assert not bad, f"command examples in bare fences (use ```bash): {bad}"
