"""Reading a dataset: a facade over samples.parquet + pointdata.json."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from ..errors import DatasetError
from .schema import SAMPLES_FILE, DatasetInfo


def read_samples(dataset: str | Path) -> pd.DataFrame:
    path = Path(dataset) / SAMPLES_FILE
    if not path.is_file():
        raise DatasetError("dataset has no samples.parquet", path=Path(dataset))
    try:
        return pd.read_parquet(path)
    except Exception as err:  # pyarrow raises several types for damaged files
        raise DatasetError(f"cannot read parquet ({type(err).__name__}: {err})", path=path) from err


def sets(samples: pd.DataFrame) -> pd.DataFrame:
    """Membership of each sample in S (has a mask), H (has a pointing label), P (label_ok). docs/CONVENTIONS.md."""
    return pd.DataFrame({
        "S": samples["mask"].notna(),
        "H": samples["pointing"].notna(),
        "P": samples["label_ok"].astype(bool),
    }, index=samples.index)


@dataclass
class Dataset:
    """A pointdata dataset folder. ``samples`` is a plain pandas DataFrame."""

    root: Path
    info: DatasetInfo
    samples: pd.DataFrame

    @classmethod
    def open(cls, path: str | Path) -> Dataset:
        root = Path(path)
        info = DatasetInfo.load(root)
        return cls(root, info, read_samples(root))

    def sets(self) -> pd.DataFrame:
        return sets(self.samples)

    def subset(self, name: str) -> pd.DataFrame:
        """Samples of set ``"S"``, ``"H"`` or ``"P"``."""
        if name not in ("S", "H", "P"):
            raise DatasetError(f"unknown set {name!r}: use S, H or P")
        return self.samples[self.sets()[name]]

    def image(self, sample: str | pd.Series) -> np.ndarray:
        """The stored image (BGR uint8) of a sample, by id or row."""
        row = self.samples.set_index("sample_id").loc[sample] if isinstance(sample, str) else sample
        img = cv2.imread(str(self.root / row["image"]), cv2.IMREAD_COLOR)
        if img is None:
            raise DatasetError("image missing or unreadable", path=self.root / row["image"])
        return img
