"""Group-disjoint splits and the leakage audit.

No participant, session or (when asked) environment is on two sides; S/H/P, the pointing label and
distance/yaw bins are balanced across sides where the groups allow. Usage::

    from pointdata.splits import make_split, load_split, check_split
    res = make_split("my-dataset", "main", test_fraction=0.25, val_fraction=0.1, seed=0)
    print(res.summary())
    train, val, test = load_split("my-dataset", "main")       # pandas DataFrames
    assert not check_split("my-dataset", "main", images=True)  # no leak found

Deterministic: group order comes from sha256 of the group names, never Python ``hash()`` or set
order. Re-running on a dataset with new sessions keeps existing samples on their side.
"""

from __future__ import annotations

from typing import Any

from .api import make_split
from .build import SplitResult, build_split
from .check import check_split, dhash
from .config import SIDES, GroupInfo, SplitConfig, SplitError
from .demo import DemoSplit, demo_split
from .store import SplitFrames, list_splits, load_split, read_split, write_split


def torch_datasets(dataset: Any, name: str, **kwargs: Any) -> Any:
    """torch Datasets over the train / val / test samples of split ``name`` (torch is imported here, lazily).

    See :func:`pointdata.splits.torchdata.torch_datasets` for the arguments and the item layout.
    """
    from .torchdata import torch_datasets as _td

    return _td(dataset, name, **kwargs)


__all__ = [
    "SIDES",
    "DemoSplit",
    "GroupInfo",
    "SplitConfig",
    "SplitError",
    "SplitFrames",
    "SplitResult",
    "build_split",
    "check_split",
    "demo_split",
    "dhash",
    "list_splits",
    "load_split",
    "make_split",
    "read_split",
    "torch_datasets",
    "write_split",
]
