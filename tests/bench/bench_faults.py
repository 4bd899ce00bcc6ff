"""The long fault campaign: >= 20 kill -9 per writing command at random moments (tests/faults.py).

    .venv/bin/python tests/bench/bench_faults.py --kills 20
    pytest -m bench tests/bench/bench_faults.py -s

Prints one row per command: kills, how many landed before the commit (dataset exactly as before),
after it (exactly as finished), how many ended before the kill came, reruns that finished the work,
and failures (must be 0). The table in docs/scale.md comes from this script.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.faults import campaign, make_template  # noqa: E402


def run(kills: int, seed: int = 0) -> list:
    rows = []
    with tempfile.TemporaryDirectory(prefix="pointdata-faults-") as tmp:
        ds, cases = make_template(Path(tmp))
        for name, case in cases.items():
            t = time.monotonic()
            out = campaign(ds, case, kills, Path(tmp) / name.replace(" ", "-"), seed=seed)
            rows.append(out)
            print(f"| {name} | {out.kills} | {out.before_commit} | {out.after_commit} | {out.finished_first} | "
                  f"{out.reruns_ok} | {len(out.failures)} | {out.ref_s:.2f} | {time.monotonic() - t:.0f} |", flush=True)
            for f in out.failures:
                print("   FAILURE:", f, flush=True)
    return rows


HEADER = ("| command | kills | as before | as finished | ended before the kill | reruns finished | failures "
          "| one run s | campaign s |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |")


@pytest.mark.bench
def test_fault_campaign():
    print("\n" + HEADER)
    rows = run(20)
    assert all(not r.failures and r.kills == r.reruns_ok == 20 for r in rows)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    print(HEADER)
    rows = run(a.kills, a.seed)
    sys.exit(0 if all(not r.failures for r in rows) else 1)
