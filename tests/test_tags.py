"""Edge-case tags: validation, add / remove by query, has_tag() in --where, counts, the CLI."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.curation.tags import KNOWN_TAGS, TagError, edit_tags, parse_tags, tag_counts
from pointdata.dataset import read_samples, validate
from pointdata.dataset.schema import SAMPLES_FILE
from pointdata.dataset.writer import write_samples
from pointdata.query import select
from tests.factories import make_dataset, synthetic_samples


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("tags")
    ds = make_dataset(root, {"t1": {"participant": "P01", "seconds": 6 / 30, "tags": ("sitting",)}})
    df = read_samples(ds)
    df["extra"] = "x"
    write_samples(ds / SAMPLES_FILE, df)
    return ds


@pytest.fixture
def ds(base, tmp_path) -> Path:
    return Path(shutil.copytree(base, tmp_path / "ds"))


def _tags(ds: Path) -> list[list[str]]:
    return [list(t) for t in read_samples(ds)["tags"]]


def test_known_tags_are_the_documented_ones():
    assert set(KNOWN_TAGS) >= {"gloves", "out-of-frame", "occlusion", "multi-user", "sitting", "dual-arm", "outdoor"}
    doc = Path(__file__).resolve().parents[1] / "docs" / "curation-labels.md"
    if doc.is_file():
        text = doc.read_text()
        assert all(f"`{t}`" in text for t in KNOWN_TAGS)


def test_parse_tags():
    assert parse_tags("occlusion, gloves,gloves") == ["gloves", "occlusion"]
    assert parse_tags(["a,b", "c"]) == ["a", "b", "c"]
    for bad in ("Gloves", "two words", "-x", "a/b"):
        with pytest.raises(TagError, match="bad tag name"):
            parse_tags(bad)


def test_add_remove_by_query(ds):
    e = edit_tags(ds, "add", "gloves,occlusion", where="frame_index < 2")
    assert (e.selected, e.changed, e.unknown_tags) == (2, 2, ())
    assert edit_tags(ds, "add", "gloves", where="frame_index < 2").changed == 0  # already there
    assert _tags(ds)[:3] == [["gloves", "occlusion", "sitting"]] * 2 + [["sitting"]]
    e = edit_tags(ds, "remove", ["occlusion"], where="has_tag('gloves')")
    assert (e.selected, e.changed) == (2, 1 + 1)
    assert _tags(ds)[:3] == [["gloves", "sitting"]] * 2 + [["sitting"]]
    e = edit_tags(ds, "add", "my-rig", where=None)
    assert e.changed == 6 and e.unknown_tags == ("my-rig",) and "not a known tag" in e.summary()
    # list<string> on disk, unknown column kept, still valid
    assert pq.read_schema(ds / SAMPLES_FILE).field("tags").type == pa.list_(pa.string())
    assert (read_samples(ds)["extra"] == "x").all()
    assert validate(ds, check_images=False) == []


def test_dry_run_and_bad_action(ds):
    before = (ds / SAMPLES_FILE).read_bytes()
    assert edit_tags(ds, "add", "outdoor", where="frame_index == 0", dry_run=True).changed == 1
    assert (ds / SAMPLES_FILE).read_bytes() == before
    with pytest.raises(TagError):
        edit_tags(ds, "toggle", "outdoor", where=None)
    with pytest.raises(TagError, match="no tag"):
        edit_tags(ds, "add", " , ", where=None)


def test_has_tag_in_queries_and_counts():
    df = synthetic_samples(6)
    df["tags"] = [["gloves"], [], ["gloves", "outdoor"], ["sitting"], [], ["outdoor"]]
    assert list(select(df, "has_tag('gloves')").index) == [0, 2]
    assert list(select(df, "has_tag('gloves', 'sitting')").index) == [0, 2, 3]
    assert list(select(df, "not has_tag('gloves') and has_tag('outdoor')").index) == [5]
    assert list(select(df, "has_tag('nothing')").index) == []
    counts = tag_counts(df)
    assert counts["gloves"] == 2 and counts["outdoor"] == 2 and counts["sitting"] == 1 and counts["occlusion"] == 0
    assert list(counts)[:2] == ["gloves", "outdoor"]  # most frequent first


def test_cli_tags(ds):
    r = CliRunner()
    res = r.invoke(app, ["tags", "add", str(ds), "--tag", "gloves", "-t", "dual-arm", "--where", "frame_index >= 4"])
    assert res.exit_code == 0 and "2 of 2" in res.output, res.output
    assert _tags(ds)[5] == ["dual-arm", "gloves", "sitting"]
    res = r.invoke(app, ["tags", "remove", str(ds), "--tag", "sitting", "--all"])
    assert res.exit_code == 0 and "6 of 6" in res.output
    res = r.invoke(app, ["tags", "add", str(ds), "--tag", "gloves"])
    assert res.exit_code == 1 and "--where" in res.output
    res = r.invoke(app, ["tags", "add", str(ds), "--tag", "Gloves", "--all"])
    assert res.exit_code == 1 and "bad tag name" in res.output and "Traceback" not in res.output
    res = r.invoke(app, ["tags", "list", str(ds)])
    assert res.exit_code == 0 and "gloves" in res.output and "out-of-frame" in res.output


def test_where_cannot_write_files_or_run_functions(tmp_path):
    import pytest

    from pointdata.errors import PointdataError
    from pointdata.query import select
    from tests.factories import synthetic_samples

    df = synthetic_samples(20)
    target = tmp_path / "x.csv"
    for q in (f"sample_id.to_csv('{target}') == 1", "yaw_deg.__class__ == 1", "tags.apply(lambda t: 1) == 1",
              "yaw_deg > @limit"):
        with pytest.raises(PointdataError, match="not allowed"):
            select(df, q)
    assert not target.exists()
    assert len(select(df, "environment.str.startswith('env') and abs(yaw_deg) < 300")) == 20
