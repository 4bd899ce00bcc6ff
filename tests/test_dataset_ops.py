"""Dataset operations (sessions, remove, export, merge, --version, re-ingest report) and errors that say what to do."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pointdata.dataset import validate
from pointdata.dataset.ops import export_dataset, list_sessions, merge_datasets, remove_sessions
from pointdata.dataset.reader import read_samples
from pointdata.errors import DatasetError
from pointdata.ingest import ingest
from tests.factories import make_dataset, make_session

runner = CliRunner()


def cli(*args):
    from pointdata.cli import app

    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ops")
    return make_dataset(root, {
        "a1": {"participant": "P01", "environment": "lab", "seed": 1, "seconds": 0.4},
        "b1": {"participant": "P02", "environment": "lab", "seed": 2, "seconds": 0.4},
        "c1": {"participant": "P03", "environment": "park", "seed": 3, "seconds": 0.4},
    })


@pytest.fixture
def ds(base, tmp_path) -> Path:
    return Path(shutil.copytree(base, tmp_path / "ds"))


def _annotate(ds: Path) -> None:
    """A mask on a1's first frame, pointing labels on b1, a tag on c1."""
    import cv2

    from pointdata.curation.labels import set_labels
    from pointdata.curation.tags import edit_tags
    from pointdata.dataset.writer import write_samples

    df = read_samples(ds)
    (ds / "masks" / "a1").mkdir(parents=True)
    cv2.imwrite(str(ds / "masks" / "a1" / "000000.png"), np.zeros((288, 384), np.uint8))
    df.loc[df.sample_id == "a1:000000", "mask"] = "masks/a1/000000.png"
    write_samples(ds / "samples.parquet", df)
    set_labels(ds, "session == 'b1'", True)
    edit_tags(ds, "add", ["occlusion"], where="session == 'c1' and frame_index < 3")


def test_version_and_sessions(ds):
    from pointdata import __version__

    r = cli("--version")
    assert r.exit_code == 0 and r.output.strip() == f"pointdata {__version__}"
    _annotate(ds)
    t = list_sessions(ds)
    assert t["session"].tolist() == ["a1", "b1", "c1"] and t["samples"].tolist() == [12, 12, 12]
    assert t.set_index("session").loc["b1", "H"] == 12 and t.set_index("session").loc["a1", "S"] == 1
    r = cli("sessions", ds)
    assert r.exit_code == 0 and "3 sessions, 36 samples" in r.output and "park" in r.output


def test_remove_a_session_takes_everything_and_marks_splits(ds):
    from pointdata.splits import check_split, make_split

    _annotate(ds)
    make_split(ds, "m", test_participants=("P03",))
    r = cli("remove", ds, "--session", "a1")
    assert r.exit_code == 0, r.output
    assert "12 samples (1 masks, 0 pointing labels)" in r.output and "out of date: m" in r.output
    assert set(read_samples(ds)["session"]) == {"b1", "c1"} and "a1" not in json.loads((ds / "pointdata.json").read_text())["sessions"]
    assert not (ds / "images" / "a1").exists() and not (ds / "masks" / "a1").exists()
    assert validate(ds) == []
    assert [p.check for p in check_split(ds, "m")] == ["missing"]
    assert "OUT OF DATE: 12 samples no longer in the dataset" in cli("split", "list", ds).output
    r = cli("remove", ds, "--session", "b")
    assert r.exit_code == 1 and "no session 'b'" in r.output and "b1" in r.output


def test_export_a_selection_is_a_dataset_of_its_own(ds, tmp_path):
    _annotate(ds)
    rep = export_dataset(ds, tmp_path / "sub", where="participant != 'P01' or S")
    sub = tmp_path / "sub"
    assert validate(sub) == []
    df = read_samples(sub)
    assert len(df) == rep.samples == 25 and set(df["session"]) == {"a1", "b1", "c1"}
    assert df["pointing"].notna().sum() == 12 and df.loc[df.sample_id == "a1:000000", "mask"].notna().all()
    assert df["tags"].map(lambda t: "occlusion" in t).sum() == 3
    info = json.loads((sub / "pointdata.json").read_text())
    assert info["sessions"]["a1"]["exported_from"]["samples"] == 1
    with pytest.raises(DatasetError, match="not empty"):
        export_dataset(ds, sub)
    r = cli("export", ds, "--where", "participant == 'P9'", "--out", tmp_path / "none")
    assert r.exit_code == 1 and "P01" in r.output and not (tmp_path / "none").exists()


def test_merge_refuses_collisions_and_makes_a_valid_union(ds, tmp_path):
    export_dataset(ds, tmp_path / "x", where="session == 'a1'")
    export_dataset(ds, tmp_path / "y", where="session != 'a1'")
    merge_datasets([tmp_path / "x", tmp_path / "y"], tmp_path / "xy")
    assert validate(tmp_path / "xy") == [] and len(read_samples(tmp_path / "xy")) == 36
    r = cli("merge", tmp_path / "x", ds, "--out", tmp_path / "bad")
    assert r.exit_code == 1 and "both" in r.output and "'a1'" in r.output and not (tmp_path / "bad").exists()
    # the same recording under another name in a second dataset
    src = make_session(tmp_path, "a1-copy", participant="P01", environment="lab", seed=1, seconds=0.4)
    ingest([src], tmp_path / "z", progress=False)
    with pytest.raises(DatasetError, match="same recording"):
        merge_datasets([tmp_path / "x", tmp_path / "z"], tmp_path / "bad")


def test_reingest_reports_what_it_kept(ds, tmp_path):
    _annotate(ds)
    info = json.loads((ds / "pointdata.json").read_text())
    src = Path(info["sessions"]["b1"]["directory"])
    from pointdata.dataset.writer import write_samples

    df = read_samples(ds)
    first = df.index[df["session"] == "b1"][0]
    df["depth"] = df["depth"].astype(object)
    df.loc[first, "depth"] = "depth/b1/000000.png"  # set by `pointdata depth`: a re-ingest keeps it
    write_samples(ds / "samples.parquet", df)
    rep = ingest([src], ds, progress=False)
    assert rep.sessions[0].carried == {"masks": 0, "pointing": 12, "tagged": 0, "dropped": 0, "dropped_ids": []}
    after = read_samples(ds)
    assert after.loc[after["sample_id"] == df.at[first, "sample_id"], "depth"].tolist() == ["depth/b1/000000.png"]
    assert "re-ingested: kept 0 masks, 12 pointing labels" in rep.summary()


# --- errors that leave the user guessing ------------------------------------------------------


def test_label_file_format_is_detected_by_content(ds, tmp_path):
    js = tmp_path / "ls.json"
    js.write_text(json.dumps([{"id": 1, "data": {"image": "/data/upload/a1_000000.jpg"},
                               "annotations": [{"result": [{"type": "choices", "value": {"choices": ["pointing"]}}]}]}]))
    r = cli("labels", "import", ds, js, "--dry-run")
    assert r.exit_code == 0 and "(labelstudio)" in r.output
    r = cli("labels", "import", ds, js, "--format", "csv")
    assert r.exit_code == 1 and "is JSON, not CSV" in r.output


def test_session_key_typos_are_named(tmp_path):
    from pointdata.errors import SessionError
    from pointdata.session import load_session

    d = make_session(tmp_path, "t", seconds=0.2)
    toml = (d / "session.toml").read_text()
    (d / "session.toml").write_text(toml.replace("latency_s", "latncy_s"))
    with pytest.raises(SessionError, match=r"sync.latency_s.*unknown key 'latncy_s'"):
        load_session(d)
    (d / "session.toml").write_text(toml.replace("[sync]", "[sync]\nclock_drift_pmm = 1.0"))
    with pytest.raises(SessionError, match="did you mean 'clock_drift_ppm'"):
        load_session(d)


def test_truncated_mcap_suggests_skip_and_skip_warns_in_one_line(tmp_path):
    d = make_session(tmp_path, "cut", seconds=1.0)
    rec = d / "recording.mcap"
    rec.write_bytes(rec.read_bytes()[: rec.stat().st_size // 2])
    r = cli("ingest", d, "--out", tmp_path / "ds", "-q")
    assert r.exit_code == 1 and "--on-error skip" in r.output and len(r.output.strip().splitlines()) == 1
    r = cli("ingest", d, "--out", tmp_path / "ds", "-q", "--on-error", "skip")
    assert r.exit_code == 0, r.output
    assert "warning: " in r.output and "UserWarning" not in r.output


def test_probe_and_ingest_of_the_wrong_folder_say_what_to_give(ds, tmp_path):
    r = cli("probe", ds)
    assert r.exit_code == 1 and "is a pointdata dataset" in r.output and "unknown recording format" not in r.output
    make_session(tmp_path / "parent", "s1", seconds=0.2)
    make_session(tmp_path / "parent", "s2", seconds=0.2, seed=4)
    r = cli("ingest", tmp_path / "parent", "--out", tmp_path / "o")
    assert r.exit_code == 1 and f"{tmp_path / 'parent'}/*" in r.output and "s1, s2" in r.output


def test_probe_into_a_closed_pipe_is_quiet(tmp_path):
    import subprocess
    import sys

    d = make_session(tmp_path, "p", seconds=0.2)
    out = subprocess.run(f"{sys.executable} -c 'from pointdata.cli import main; main()' probe {d} | head -1",
                         shell=True, capture_output=True, text=True, executable="/bin/bash")
    assert out.stdout.startswith("file:") and "Broken pipe" not in out.stderr and "Error" not in out.stderr


def test_changed_split_arguments_say_was_and_now(ds):
    from pointdata.splits import SplitError, make_split

    make_split(ds, "m", test_fraction=0.34)
    with pytest.raises(SplitError, match=r"--test-fraction 0.34 when made, --test-fraction 0.5 now"):
        make_split(ds, "m", test_fraction=0.5)


def test_size_is_height_by_width_everywhere_and_absurd_sizes_are_refused(tmp_path):
    from pointdata.cli._common import parse_size_hw

    assert parse_size_hw("288x384") == (288, 384)
    for bad in ("10x10", "288", "288x99999"):
        r = cli("ingest", tmp_path, "--out", tmp_path / "o", "--size", bad)
        assert r.exit_code == 1 and r.output.startswith("error: [--size]") and "HEIGHTxWIDTH" in r.output, r.output
    r = cli("synth-calibration", tmp_path / "cal", "--size", "10x10")
    assert r.exit_code == 1 and "each side must be 32 to 8192 px" in r.output and not (tmp_path / "cal").exists()


def test_split_warns_about_a_side_without_p(ds, tmp_path):
    import cv2

    shots = tmp_path / "shots"
    shots.mkdir()
    for i in range(4):
        cv2.imwrite(str(shots / f"img_{i}.jpg"), np.full((60, 80, 3), 40 * i, np.uint8))
    r = cli("add-images", shots, "--dataset", ds, "--participant", "P09", "--environment", "park")
    assert r.exit_code == 0, r.output
    r = cli("split", ds, "--name", "m", "--test-participants", "P09")
    assert r.exit_code == 0 and "warning: test has no P samples (train 36)" in r.output, r.output
