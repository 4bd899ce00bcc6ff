"""Benchmark: the estimation loader (7 channels C = I + D + B from the stored files: JPEG + 16-bit depth PNG
+ mask PNG; resize, hflip on all channels, photometric parameters for I, batch) against the decode floor of
the same files on the same worker count, by CPU time, interleaved rounds (tests/bench/loader_timing.py).

    nice -n 15 .venv/bin/pytest -m bench tests/bench/bench_estimation_loader.py -s
"""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.bench


@pytest.fixture(scope="module")
def pds(tmp_path_factory):
    from typer.testing import CliRunner

    from pointdata.cli import app
    from pointdata.curation.masks import import_masks
    from pointdata.depth import compute_depth
    from tests.factories import make_dataset

    tmp = tmp_path_factory.mktemp("est-loader")
    ds = make_dataset(tmp, {f"b{i}": {"participant": f"P0{i}", "seed": i, "seconds": 1.0} for i in (1, 2, 3, 4)})
    for i in (1, 2, 3, 4):
        import_masks(ds, tmp / f"b{i}" / "truth" / "masks.json", fmt="coco")
    compute_depth(ds, "truth")
    assert CliRunner().invoke(app, ["split", str(ds), "--name", "main", "--test-fraction", "0.25", "--val-fraction",
                                    "0.25"]).exit_code == 0
    return ds


@pytest.mark.parametrize("workers", [0, 2])
def test_estimation_loader_vs_decode_floor(pds, workers):
    from pointdata.splits import load_split
    from pointdata.tasks import get_task
    from pointdata.train.recipe import load_recipe
    from tests.bench.loader_timing import loader_rate

    task = get_task("estimation")
    frame = load_split(pds, "main", set="P").train
    rows = []
    print()
    for inputs, size in (("C", None), ("C", (72, 96)), ("I+D", None)):
        recipe = load_recipe("recipes/e-pointingnet-C.toml")
        recipe = recipe.replace(task={"inputs": inputs, "mask": "annotated"}, batch=16)
        k = 3 + 3 * ("D" in inputs or inputs == "C") + (inputs in ("C", "I+B"))
        recipe = recipe.replace(input=recipe.input.__class__(height=(size or (288, 384))[0], width=(size or (288, 384))[1],
                                                             channels=k))
        rows.append(loader_rate(pds, frame, recipe, task, label=f"e {inputs} {recipe.input.height}x{recipe.input.width} +photo",
                                workers=workers))
        print(rows[-1].line())
    assert all(r.ratio >= 0.9 for r in rows), [(r.label, round(r.ratio, 2)) for r in rows]
