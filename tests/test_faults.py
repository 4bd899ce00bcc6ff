"""kill -9 on every writing command (tests/faults.py): after each kill validate passes, the dataset is
exactly as before or exactly as finished, and re-running the command finishes the work.
CI runs a few kills per command; tests/bench/bench_faults.py runs >= 20 per command."""

from __future__ import annotations

import pytest

from tests.faults import campaign, make_template

KILLS = 2


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    return make_template(tmp_path_factory.mktemp("faults"))


@pytest.mark.parametrize("command", ["ingest", "add-images", "masks import", "labels import", "labels set",
                                     "tags add", "crops", "split"])
def test_kill_9_at_random_moments(template, tmp_path, command):
    ds, cases = template
    out = campaign(ds, cases[command], KILLS, tmp_path, seed=10)
    assert not out.failures, out.failures
    assert out.kills == out.reruns_ok == KILLS
    assert out.before_commit + out.after_commit == KILLS
