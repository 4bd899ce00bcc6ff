"""Splits: group-disjoint assignment, balance, determinism, updates, the leakage audit, the CLI."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from pointdata.splits import (
    SplitConfig,
    SplitError,
    build_split,
    check_split,
    demo_split,
    dhash,
    load_split,
    make_split,
    read_split,
    write_split,
)
from pointdata.splits.assign import assign, seeded_order
from pointdata.splits.hashing import assignment_sha256
from pointdata.splits.check import hamming_pairs
from tests.factories import make_dataset, synthetic_samples

REPO = Path(__file__).resolve().parents[1]


def joined(samples: pd.DataFrame, res) -> pd.DataFrame:
    return samples.merge(res.assignment, on="sample_id", how="inner")


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    return synthetic_samples(6000, participants=12, sessions_per=2, environments=3, seed=3)


def block_table(n: int = 4000, seed: int = 0) -> pd.DataFrame:
    """12 participants in 6 environments, two participants per environment: clean participant+environment blocks."""
    df = synthetic_samples(n, participants=12, sessions_per=2, seed=seed)
    p = df["participant"].str[1:].astype(int)
    df["environment"] = [f"room-{i // 2}" for i in p]
    return df


# --- table level -----------------------------------------------------------------------------


def test_participant_disjoint_with_requested_group_counts(table):
    res = build_split(table, SplitConfig(test_fraction=0.25, val_fraction=0.1, seed=1))
    j = joined(table, res)
    assert len(j) == len(table)
    assert (j.groupby("participant")["side"].nunique() == 1).all()
    assert (j.groupby("session")["side"].nunique() == 1).all()
    per_side = j.groupby("side")["participant"].nunique()
    assert per_side.to_dict() == {"test": 3, "train": 8, "val": 1}
    assert res.stats["sides"]["test"]["participants"] == sorted(j.loc[j.side == "test", "participant"].unique())


def test_same_split_whatever_the_row_order_and_different_seeds_differ(table):
    a = build_split(table, SplitConfig(seed=5))
    b = build_split(table.sample(frac=1.0, random_state=1), SplitConfig(seed=5))
    assert a.assignment_sha256 == b.assignment_sha256
    pd.testing.assert_frame_equal(a.assignment, b.assignment)
    assert assignment_sha256(a.assignment.sample(frac=1.0, random_state=2)) == a.assignment_sha256
    moved = a.assignment.copy()
    moved.loc[0, "side"] = "val" if moved.loc[0, "side"] != "val" else "train"
    assert assignment_sha256(moved) != a.assignment_sha256
    tests = {tuple(build_split(table, SplitConfig(seed=s)).stats["sides"]["test"]["participants"]) for s in range(6)}
    assert len(tests) > 1, "the seed must change which participants are tested"


def test_split_is_independent_of_python_hash_seed(tmp_path):
    code = ("from tests.factories import synthetic_samples; from pointdata.splits import build_split, SplitConfig;"
            "print(build_split(synthetic_samples(3000, seed=2), SplitConfig(val_fraction=0.1, seed=4)).assignment_sha256)")
    out = set()
    for hs in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=hs)
        r = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, check=True)
        out.add(r.stdout.strip())
    assert len(out) == 1


def test_explicit_test_participants(table):
    res = build_split(table, SplitConfig(test_participants=("P10", "P11", "P02"), val_fraction=0.1))
    j = joined(table, res)
    assert sorted(j.loc[j.side == "test", "participant"].unique()) == ["P02", "P10", "P11"]
    assert not j.loc[j.side != "test", "participant"].isin(["P02", "P10", "P11"]).any()
    with pytest.raises(SplitError, match="P99 not in the samples"):
        build_split(table, SplitConfig(test_participants=("P99",)))


def test_too_few_participants_says_so():
    df = synthetic_samples(300, participants=1)
    with pytest.raises(SplitError, match="1 participants cannot make 2 disjoint sides"):
        build_split(df, SplitConfig())
    df = synthetic_samples(300, participants=2)
    with pytest.raises(SplitError, match="2 participants cannot make 3 disjoint sides"):
        build_split(df, SplitConfig(val_fraction=0.2))


def test_by_environment_when_the_data_allows_it():
    df = block_table()
    res = build_split(df, SplitConfig(by=("participant", "environment"), test_fraction=0.34, seed=2))
    j = joined(df, res)
    assert res.mode == "strict" and len(j) == len(df)
    assert (j.groupby("environment")["side"].nunique() == 1).all()
    assert (j.groupby("participant")["side"].nunique() == 1).all()
    assert res.stats["sides"]["test"]["groups"] == 2  # of 6 participant+environment blocks


def test_by_environment_infeasible_says_what_it_would_take(table):
    # synthetic_samples puts every participant in several environments: one connected block
    with pytest.raises(SplitError) as err:
        build_split(table, SplitConfig(by=("participant", "environment")))
    msg = str(err.value)
    assert "cannot keep both participants and environments disjoint" in msg
    assert "leaving out" in msg and "--drop-crossing" in msg


def test_drop_crossing_keeps_both_disjoint(table):
    res = build_split(table, SplitConfig(by=("participant", "environment"), drop_crossing=True, seed=1))
    j = joined(table, res)
    assert res.mode == "drop-crossing"
    assert (j.groupby("environment")["side"].nunique() == 1).all()
    assert (j.groupby("participant")["side"].nunique() == 1).all()
    assert res.dropped["left out by --drop-crossing"] == len(table) - len(j) > 0
    assert set(j["side"]) == {"train", "test"}
    assert sum(g.samples for g in res.groups) == len(j)
    assert {g.side for g in res.groups if "P00" in g.participants} == set(j.loc[j.participant == "P00", "side"])


def test_balance_is_better_than_sizes_only():
    # half of the participants have almost no valid labels: an unbalanced pick puts them all in one side
    df = synthetic_samples(8000, participants=16, seed=4)
    bad = df["participant"].isin([f"P{i:02d}" for i in range(0, 16, 2)])
    rng = np.random.default_rng(0)
    df.loc[bad, "label_ok"] = rng.uniform(size=int(bad.sum())) < 0.2
    gaps_bal, gaps_raw = [], []
    for seed in range(4):
        gaps_bal.append(build_split(df, SplitConfig(seed=seed)).balance["max_pp"]["sets"])
        gaps_raw.append(build_split(df, SplitConfig(seed=seed, balance=False)).balance["max_pp"]["sets"])
    assert np.mean(gaps_bal) < np.mean(gaps_raw)
    assert max(gaps_bal) < 5.0


def test_assign_keeps_fixed_groups_and_counts():
    X = np.arange(1, 21, dtype=float)[:, None] * np.ones((1, 3))
    scale = 1.0 / X.sum(0) ** 2
    fixed = np.full(20, -1)
    fixed[[0, 1]] = 2
    side = assign(X, scale, np.array([0.7, 0.1, 0.2]), np.array([14, 2, 4]), fixed, seeded_order([str(i) for i in range(20)], 0))
    assert side[0] == side[1] == 2
    assert np.bincount(side, minlength=3).tolist() == [14, 2, 4]
    share = np.bincount(side, weights=X[:, 0], minlength=3) / X[:, 0].sum()
    assert abs(share[0] - 0.7) < 0.05


def test_folds_and_leave_one_out(table):
    res = build_split(table, SplitConfig(folds=4, test_participants=("P00",)))
    j = joined(table, res)
    assert j.loc[j.side == "test", "fold"].isna().all()
    tr = j[j.side == "train"]
    assert (tr.groupby("participant")["fold"].nunique() == 1).all()
    assert sorted(tr.groupby("fold")["participant"].nunique().tolist()) == [2, 3, 3, 3]
    loo = joined(table, build_split(table, SplitConfig(leave_one_out=True)))
    assert loo.groupby("fold")["participant"].nunique().eq(1).all() and loo["fold"].nunique() == 12
    with pytest.raises(SplitError, match="--folds 20 needs at least 20"):
        build_split(table, SplitConfig(folds=20))


def test_test_tags_send_their_groups_to_test(table):
    df = table.copy()
    gloves = df["session"] == "P04-s1"
    df.loc[gloves, "tags"] = pd.Series([["gloves"]] * int(gloves.sum()), index=df.index[gloves])
    res = build_split(df, SplitConfig(test_tags=("gloves",)))
    j = joined(df, res)
    assert set(j.loc[j.participant == "P04", "side"]) == {"test"}
    assert (j.loc[j.session == "P04-s1", "subset"] == "gloves").all()
    assert j.loc[j.session != "P04-s1", "subset"].isna().all()
    assert res.subsets == {"gloves": int(gloves.sum())}
    everyone = table.copy()
    everyone["tags"] = [["gloves"]] * len(everyone)
    with pytest.raises(SplitError, match="occur in every group"):
        build_split(everyone, SplitConfig(test_tags=("gloves",)))


def test_where_restricts_the_samples_split(table):
    res = build_split(table, SplitConfig(where="label_ok and participant != 'P03'"))
    j = joined(table, res)
    assert len(j) == int((table.label_ok & (table.participant != "P03")).sum())
    assert "P03" not in set(j.participant)


def test_adding_sessions_later_keeps_existing_samples_on_their_side(table):
    old = table[table["participant"].isin([f"P{i:02d}" for i in range(9)]) & (table["session"].str.endswith("s0"))]
    first = build_split(old, SplitConfig(val_fraction=0.15, seed=3))
    second = build_split(table, SplitConfig(val_fraction=0.15, seed=3), prior=first.assignment)
    merged = first.assignment.merge(second.assignment, on="sample_id", suffixes=("_old", "_new"))
    assert len(merged) == len(first.assignment)
    assert (merged.side_old == merged.side_new).all()
    assert sorted(second.new_groups) == ["P09", "P10", "P11"]
    j = joined(table, second)
    assert (j.groupby("participant")["side"].nunique() == 1).all()  # P00-s1 follows P00-s0
    # a prior that put one participant on two sides cannot be updated silently
    broken = first.assignment.copy()
    p00 = broken.index[broken.sample_id.str.startswith("P00")]
    broken.loc[p00[0], "side"] = "train"
    broken.loc[p00[1], "side"] = "test"
    with pytest.raises(SplitError, match="--rebuild"):
        build_split(table, SplitConfig(val_fraction=0.15, seed=3), prior=broken)


def test_dhash_and_hamming():
    rng = np.random.default_rng(0)
    a = (rng.uniform(size=(96, 128)) * 255).astype(np.uint8)
    a = np.ascontiguousarray(np.repeat(np.repeat(a[::8, ::8], 8, 0), 8, 1))
    b = np.clip(a.astype(int) + 3, 0, 255).astype(np.uint8)  # brightness change: same hash
    c = a[:, ::-1].copy()
    assert dhash(a) == dhash(b)
    ha = np.array([dhash(a)], np.uint64)
    assert hamming_pairs(ha, np.array([dhash(b), dhash(c)], np.uint64), 4) == [(0, 0, 0)]


# --- dataset level, through the CLI ----------------------------------------------------------


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("splitds")
    sessions = {f"s{i}": {"participant": f"P{i:02d}", "environment": f"room-{i // 2}", "seed": i, "seconds": 0.5}
                for i in range(6)}
    sessions["s5"]["tags"] = ("gloves",)
    return make_dataset(root, sessions)


@pytest.fixture
def ds(dataset, tmp_path) -> Path:
    """A private copy (tests below corrupt files)."""
    return Path(shutil.copytree(dataset, tmp_path / "ds"))


runner = CliRunner()


def cli(*args: str):
    from pointdata.cli import app

    return runner.invoke(app, [str(a) for a in args])


def test_cli_split_writes_files_and_passes_check(ds):
    r = cli("split", ds, "--name", "main", "--val-fraction", "0.2", "--seed", "3")
    assert r.exit_code == 0, r.output
    assert "check: OK" in r.output
    table = pd.read_parquet(ds / "splits" / "main.parquet")
    doc = json.loads((ds / "splits" / "main.json").read_text())
    assert list(table.columns) == ["sample_id", "side"]
    assert doc["config"]["seed"] == 3 and doc["config"]["val_fraction"] == 0.2
    assert sum(doc["sides"][s]["samples"] for s in ("train", "val", "test")) == len(table) == 90
    assert sorted(sum((doc["sides"][s]["participants"] for s in doc["sides"]), [])) == [f"P{i:02d}" for i in range(6)]
    again = cli("split", ds, "--name", "main", "--val-fraction", "0.2", "--seed", "3")
    assert again.exit_code == 0
    assert json.loads((ds / "splits" / "main.json").read_text())["assignment_sha256"] == doc["assignment_sha256"]
    r = cli("split", "check", ds, "main", "--images")
    assert r.exit_code == 0, r.output
    assert "main: by participant" in cli("split", "list", ds).output
    other = cli("split", ds, "--name", "main", "--seed", "4")
    assert other.exit_code == 1 and "--rebuild" in other.output


def test_cli_check_fails_on_a_corrupted_split(ds):
    assert cli("split", ds, "--name", "main", "--test-participants", "P05").exit_code == 0
    pq_path = ds / "splits" / "main.parquet"
    table = pd.read_parquet(pq_path)
    p05 = table.index[table.sample_id.str.startswith("s5:")]
    table.loc[p05[::2], "side"] = "train"  # every other frame of P05's session into training
    table.to_parquet(pq_path, index=False)
    r = cli("split", "check", ds, "main")
    assert r.exit_code == 3, r.output
    assert "[leak]" in r.output and "participant on two sides" in r.output and "P05 (test" in r.output
    assert "session on two sides" in r.output and "s5 (" in r.output
    assert "[near-duplicate]" in r.output
    assert "does not match the hashes" in r.output


def test_check_names_each_problem_even_when_hashes_agree(ds):
    res = make_split(ds, "main", test_participants=("P04", "P05"), by=("participant", "environment"))
    assert res.mode == "strict" and not res.problems
    assert res.environment_sides == {}
    # rewrite through write_split so the hashes match: only the leak checks can catch it
    a = res.assignment
    moved = a.sample_id.str.startswith("s4:000000")
    res.assignment = a.assign(side=np.where(moved, "train", a.side))
    res.assignment = pd.concat([res.assignment, pd.DataFrame({"sample_id": ["gone:000001"], "side": ["train"]})],
                               ignore_index=True)
    write_split(ds, res)
    probs = {p.check: p for p in check_split(ds, "main")}
    assert set(probs) == {"leak", "missing", "near-duplicate"}  # frame 0 moved next to frame 1
    assert probs["missing"].items == ("gone:000001",)
    leaks = [str(p) for p in check_split(ds, "main") if p.check == "leak"]
    assert any("environment on two sides" in s and "room-2" in s for s in leaks)
    assert any("participant on two sides" in s and "P04" in s for s in leaks)


def test_dhash_finds_a_copied_image_across_sides(ds):
    res = make_split(ds, "main", test_participants=("P05",))
    frames = load_split(ds, "main")
    assert check_split(ds, "main", images=True) == []  # distinct synthetic scenes do not match
    src, dst = frames.test.iloc[3], frames.train.iloc[0]
    shutil.copyfile(ds / src["image"], ds / dst["image"])
    assert not check_split(ds, "main")  # hashes not asked: no image read
    probs = check_split(ds, "main", images=True)
    assert [p.check for p in probs] == ["dhash"]
    # the copy matches its source and its source's neighbours in the session, all in test
    assert all(dst["sample_id"] in item and "(test)" in item for item in probs[0].items)
    assert probs[0].count <= len(frames.test)
    assert res.problems == []


def test_cli_infeasible_environment_split_is_one_clear_line(ds):
    r = cli("split", ds, "--name", "env", "--by", "participant,environment", "--test-participants", "P04")
    assert r.exit_code == 1
    assert r.output.startswith("error: ") and "room-2" in r.output and "--drop-crossing" in r.output
    assert not (ds / "splits" / "env.json").exists()
    r = cli("split", ds, "--name", "env", "--by", "participant,environment", "--test-participants", "P04", "--drop-crossing")
    assert r.exit_code == 0, r.output
    assert "left out" in r.output


def test_cli_folds_tags_and_where(ds, tmp_path):
    r = cli("split", ds, "--name", "cv", "--folds", "3", "--test-participants", "P00")
    assert r.exit_code == 0, r.output
    t = pd.read_parquet(ds / "splits" / "cv.parquet")
    assert sorted(t["fold"].dropna().unique().tolist()) == [0, 1, 2]
    r = cli("split", ds, "--name", "lopo", "--folds", "loo", "--where", "participant != 'P01'")
    assert r.exit_code == 0, r.output
    frames = load_split(ds, "lopo")
    assert frames.folds == [0, 1, 2, 3, 4] and "P01" not in set(frames.train.participant)
    tr, held = frames.fold(2)
    assert held.participant.nunique() == 1 and held.participant.iloc[0] not in set(tr.participant)
    assert cli("split", ds, "--name", "bad", "--folds", "many").exit_code == 1


def test_load_split_and_torch_datasets(ds):
    make_split(ds, "main", test_fraction=0.34, val_fraction=0.17, seed=1)
    train, val, test = load_split(ds, "main", set="P")
    _, doc = read_split(ds, "main")
    assert len(train) == doc["sides"]["train"]["P"] and len(test) == doc["sides"]["test"]["P"]
    assert set(train.participant).isdisjoint(test.participant) and set(val.participant).isdisjoint(train.participant)
    assert {"x_m", "yaw_deg", "side"} <= set(train.columns)
    torch = pytest.importorskip("torch")
    from pointdata.splits import torch_datasets

    tds = torch_datasets(ds, "main", set="P")
    assert [len(d) for d in tds] == [len(train), len(val), len(test)]
    item = tds.test[0]
    assert item["image"].shape == (3, 288, 384) and item["image"].dtype == torch.float32
    assert item["v"].shape == (5,) and bool(item["label_ok"])
    row = tds.test.frame.iloc[0]
    assert item["sample_id"] == row["sample_id"] and row["side"] == "test"
    batch = next(iter(torch.utils.data.DataLoader(tds.train, batch_size=3)))
    assert batch["image"].shape == (3, 3, 288, 384) and len(batch["sample_id"]) == 3
    assert float(item["v"][4]) == pytest.approx(row["yaw_deg"], abs=1e-4)


def test_dhash_compares_folds_too(ds):
    make_split(ds, "cv", folds=3, test_fraction=0.0)
    frames = load_split(ds, "cv")
    a = frames.train[frames.train.fold == 0].iloc[0]
    b = frames.train[frames.train.fold == 1].iloc[0]
    shutil.copyfile(ds / a["image"], ds / b["image"])
    probs = check_split(ds, "cv", images=True)
    assert [p.check for p in probs] == ["dhash"]
    assert "train/fold 0" in probs[0].items[0] and "train/fold 1" in probs[0].items[0]


def test_demo_split_makes_and_audits_a_split(ds, tmp_path):
    res = demo_split(ds)
    assert res.result is not None and res.problems == []
    text = res.summary()
    assert "split demo: by participant" in text and "check: OK" in text and "image hashes" in text
    assert (ds / "splits" / "demo.json").is_file()
    one = make_dataset(tmp_path / "one", {"solo": {"participant": "P01", "seconds": 0.2}})
    skipped = demo_split(one)
    assert skipped.result is None and "1 participant (P01)" in skipped.summary()
    assert not (one / "splits").exists()


def test_ingesting_more_sessions_keeps_existing_sides(ds, tmp_path):
    from pointdata.ingest import ingest
    from tests.factories import make_session

    first = make_split(ds, "main", test_fraction=0.34, seed=2)
    more = [make_session(tmp_path, "s0-again", participant="P00", environment="room-0", seed=10, seconds=0.3),
            make_session(tmp_path, "s9", participant="P09", environment="room-9", seed=11, seconds=0.3)]
    ingest(more, ds, progress=False)
    second = make_split(ds, "main", test_fraction=0.34, seed=2)
    assert second.problems == [] and second.new_groups == ["P09"]
    old = first.assignment.merge(second.assignment, on="sample_id", suffixes=("_1", "_2"))
    assert len(old) == len(first.assignment) and (old.side_1 == old.side_2).all()
    frames = load_split(ds, "main")
    p00_side = first.assignment.set_index("sample_id").loc["s0:000000", "side"]
    allf = pd.concat(list(frames))
    assert set(allf.loc[allf.session == "s0-again", "side"]) == {p00_side}
    assert "P09" in set(allf.participant)
    rebuilt = make_split(ds, "main", test_fraction=0.34, seed=2, rebuild=True)
    assert not rebuilt.updated and rebuilt.problems == []


@settings(max_examples=30, deadline=None)
@given(participants=st.integers(1, 7), sessions=st.integers(1, 3), envs=st.integers(1, 4),
       test=st.sampled_from([0.2, 0.34, 0.5]), val=st.sampled_from([0.0, 0.2]), seed=st.integers(0, 50),
       by_env=st.booleans(), drop=st.booleans())
def test_property_never_leaks_and_covers_everything(participants, sessions, envs, test, val, seed, by_env, drop):
    df = synthetic_samples(400, participants=participants, sessions_per=sessions, environments=envs, seed=seed)
    by = ("participant", "environment") if by_env else ("participant",)
    cfg = SplitConfig(by=by, test_fraction=test, val_fraction=val, seed=seed, drop_crossing=drop and by_env)
    try:
        res = build_split(df, cfg)
    except SplitError as err:
        assert "cannot" in str(err) or "no environment" in str(err)
        return
    j = joined(df, res)
    for key in by + ("session",):
        assert (j.groupby(key)["side"].nunique() == 1).all(), key
    assert res.mode == "drop-crossing" or len(j) == len(df)
    assert (j.side == "test").any() and (j.side == "train").any()
    assert not val or (j.side == "val").any()
    assert sum(res.stats["sides"][s]["samples"] for s in ("train", "val", "test")) == len(j)


def test_balance_figures_match_a_direct_computation(table):
    df = table.copy()
    rng = np.random.default_rng(1)
    df["mask"] = np.where(rng.uniform(size=len(df)) < 0.3, "masks/x.png", None)
    df["pointing"] = pd.Series(np.where(rng.uniform(size=len(df)) < 0.5, rng.uniform(size=len(df)) < 0.6, None), dtype=object)
    res = build_split(df, SplitConfig(test_participants=("P01", "P02", "P03")))
    j = joined(df, res)
    test = j[j.side == "test"]
    s_gap = abs(test["mask"].notna().mean() - j["mask"].notna().mean()) * 100
    p_gap = abs(test["label_ok"].mean() - j["label_ok"].mean()) * 100
    h_gap = abs(test["pointing"].notna().mean() - j["pointing"].notna().mean()) * 100
    assert res.balance["by_side"]["test"]["sets"] == pytest.approx(max(s_gap, p_gap, h_gap), abs=1e-3)
    yes = lambda f: f["pointing"].dropna().astype(bool).mean()  # noqa: E731
    assert res.balance["by_side"]["test"]["pointing"] == pytest.approx(abs(yes(test) - yes(j)) * 100, abs=1e-3)
    bins = [-180, -125, -75, -25, 25, 75, 125, 180.0001]
    hist = lambda f: np.histogram(f.loc[f.label_ok, "yaw_deg"].astype(float), bins)[0] / f.label_ok.sum()  # noqa: E731
    assert res.balance["by_side"]["test"]["yaw"] == pytest.approx(np.abs(hist(test) - hist(j)).max() * 100, abs=1e-3)
    assert res.stats["sides"]["test"]["S"] == int(test["mask"].notna().sum())
    assert res.stats["sides"]["test"]["pointing_yes"] == int((test["pointing"] == True).sum())  # noqa: E712


def test_cli_test_tags_on_a_dataset(ds):
    r = cli("split", ds, "--name", "edge", "--test-tags", "gloves,occlusion", "--seed", "1")
    assert r.exit_code == 0, r.output
    assert "gloves 15" in r.output and "occlusion 0" in r.output
    frames = load_split(ds, "edge")
    assert set(frames.test.participant) >= {"P05"} and "P05" not in set(frames.train.participant)
    assert len(frames.subsets["gloves"]) == 15 and set(frames.subsets["gloves"].session) == {"s5"}
    assert frames.test.loc[frames.test.session != "s5", "subset"].isna().all()
    assert cli("split", ds, "--name", "none", "--test-tags", "snow").exit_code == 1
    res = make_split(ds, "edge", test_tags=("gloves", "occlusion"), seed=1)
    res.assignment.loc[res.assignment.sample_id == "s5:000003", "side"] = "train"
    write_split(ds, res)
    probs = {p.check: p for p in check_split(ds, "edge")}
    assert probs["tags"].items == ("s5:000003",) and "leak" in probs


def test_split_list_on_a_missing_dataset_is_an_error(tmp_path):
    from typer.testing import CliRunner

    from pointdata.cli import app

    res = CliRunner().invoke(app, ["split", "list", str(tmp_path / "nope")])
    assert res.exit_code == 1 and "not a pointdata dataset" in res.output


@pytest.mark.parametrize("folds", [2, 3])
def test_drop_crossing_with_folds_keeps_environments_in_one_fold(folds):
    """Issue 10: --drop-crossing with --folds: participants and environments disjoint between test and
    train, and between the folds (a held-out fold shares no environment with the folds it is tested on)."""
    df = synthetic_samples(6000, participants=12, sessions_per=2, environments=6, seed=5)
    cfg = SplitConfig(by=("participant", "environment"), drop_crossing=True, folds=folds, test_fraction=0.25, seed=2)
    res = build_split(df, cfg)
    j = joined(df, res)
    assert res.mode == "drop-crossing" and 0 < len(j) < len(df)
    assert (j.groupby("environment")["side"].nunique() == 1).all()
    assert (j.groupby("participant")["side"].nunique() == 1).all()
    tr = j[j["side"] == "train"]
    assert tr["fold"].notna().all() and tr["fold"].nunique() == folds
    assert (tr.groupby("environment")["fold"].nunique() == 1).all()
    assert (tr.groupby("participant")["fold"].nunique() == 1).all()
    assert set(res.environment_sides.values()) == {"test", *(f"train fold {k}" for k in range(folds))}
    with pytest.raises(SplitError, match="no environment can be given to train fold .* fewer --folds"):
        build_split(df, SplitConfig(by=("participant", "environment"), drop_crossing=True, folds=6, test_fraction=0.25))


def test_cli_drop_crossing_with_folds_passes_its_check(tmp_path):
    from pointdata.dataset.schema import DatasetInfo
    from pointdata.dataset.writer import write_info

    df = synthetic_samples(1200, participants=8, sessions_per=2, environments=4, seed=7)
    ds = tmp_path / "ds"
    ds.mkdir()
    write_info(ds, DatasetInfo())
    df.to_parquet(ds / "samples.parquet")  # a table only (no images): the split and its check need no more
    r = cli("split", ds, "--name", "cv", "--by", "participant,environment", "--folds", "2", "--test-fraction", "0.25",
            "--drop-crossing")
    assert r.exit_code == 0 and "check: OK" in r.output, r.output
    r = cli("split", "check", ds, "cv")
    assert r.exit_code == 0, r.output
