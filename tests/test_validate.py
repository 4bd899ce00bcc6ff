"""pointdata validate finds each kind of problem, and passes a fresh dataset."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.dataset import validate
from pointdata.dataset.writer import write_samples
from pointdata.errors import DatasetError
from tests.factories import make_dataset

runner = CliRunner()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("v"), {"sess-a": {"seconds": 0.5}})


@pytest.fixture
def copy(dataset, tmp_path):
    import shutil

    dst = tmp_path / "ds"
    shutil.copytree(dataset, dst)
    return dst


def samples(ds):
    return pd.read_parquet(ds / "samples.parquet")


def checks(ds):
    return {p.check: p for p in validate(ds)}


def test_fresh_dataset_is_valid_and_cli_says_ok(dataset):
    assert validate(dataset) == []
    res = runner.invoke(app, ["validate", str(dataset)])
    assert res.exit_code == 0 and "OK" in res.output


def test_missing_and_wrong_size_images(copy):
    df = samples(copy)
    (copy / df["image"][0]).unlink()
    cv2.imwrite(str(copy / df["image"][1]), np.zeros((10, 20, 3), np.uint8))
    (copy / df["image"][2]).write_bytes(b"not an image")
    msgs = [str(p) for p in validate(copy)]
    assert any("image file missing" in m and df["sample_id"][0] in m for m in msgs)
    assert any("size differs" in m and "is 20x10" in m for m in msgs)
    assert any("not a readable JPEG/PNG" in m for m in msgs)
    res = runner.invoke(app, ["validate", str(copy)])
    assert res.exit_code == 3 and "3 problems" in res.output


def test_duplicate_ids_and_values_out_of_range(copy):
    df = samples(copy)
    df.loc[3, "yaw_deg"] = 200.0
    df.loc[4, "distance_m"] = 99.0
    df.loc[5, "label_issue"] = "odd"
    df = pd.concat([df, df.iloc[[0]]], ignore_index=True)
    write_samples(copy / "samples.parquet", df)
    msgs = "\n".join(str(p) for p in validate(copy))
    assert "duplicate sample_id" in msgs and "yaw_deg outside (-180, 180]" in msgs
    assert "distance_m is not |(x, y, z)|" in msgs and "label_ok true with a label_issue" in msgs


def test_schema_version_and_missing_columns(copy):
    info = json.loads((copy / "pointdata.json").read_text())
    info["schema_version"] = 99
    (copy / "pointdata.json").write_text(json.dumps(info))
    (p,) = validate(copy)
    assert p.check == "info" and "schema version 99" in p.message
    info["schema_version"] = 1
    (copy / "pointdata.json").write_text(json.dumps(info))
    samples(copy).drop(columns=["yaw_deg"]).to_parquet(copy / "samples.parquet")
    assert any("column 'yaw_deg' is missing" in str(p) for p in validate(copy))


def test_mask_problems(copy):
    df = samples(copy)
    (copy / "masks").mkdir()
    cv2.imwrite(str(copy / "masks" / "a.png"), np.full((288, 384), 7, np.uint8))
    cv2.imwrite(str(copy / "masks" / "b.png"), np.zeros((288, 384), np.uint8))  # all-zero: a valid label
    df["mask"] = None
    df.loc[0, "mask"] = "masks/a.png"
    df.loc[1, "mask"] = "masks/b.png"
    write_samples(copy / "samples.parquet", df)
    (p,) = validate(copy)
    assert "mask is not single-channel 0/255" in str(p) and p.count == 1


def test_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="not a pointdata dataset"):
        validate(tmp_path)
    res = runner.invoke(app, ["validate", str(tmp_path)])
    assert res.exit_code == 1 and "not a pointdata dataset" in res.output
