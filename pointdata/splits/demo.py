"""A split of the demo dataset, made and audited in one call (for ``pointdata demo``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..dataset.reader import read_samples
from ..dataset.validate import Problem
from .api import make_split
from .build import SplitResult
from .check import check_split
from .config import SplitConfig


@dataclass
class DemoSplit:
    """``result`` is None when the dataset cannot be split by participant (``skipped`` says why)."""

    dataset: Path
    name: str
    result: SplitResult | None
    problems: list[Problem] = field(default_factory=list)
    images_checked: bool = False
    skipped: str = ""

    def summary(self) -> str:
        if self.result is None:
            return f"split    skipped: {self.skipped}"
        lines = [self.result.summary(), f"  wrote {self.dataset}/splits/{self.name}.parquet and {self.name}.json"]
        what = "participants, sessions" + (", environments" if "environment" in self.result.config.by else "")
        what += ", near frames" + (", image hashes" if self.images_checked else "")
        if self.problems:
            lines.append(f"  check: {len(self.problems)} problems")
            lines += [f"    {p}" for p in self.problems]
        else:
            lines.append(f"  check: OK ({what}: nothing on two sides)")
        return "\n".join(lines)


def demo_split(dataset: str | Path, name: str = "demo", *, images: bool = True, seed: int = 0) -> DemoSplit:
    """Make split ``name`` of ``dataset`` by participant (test 1/4 of the participants, validation 1/4 when
    there are 4 or more; one test participant when there are 2 or 3) and audit it, image hashes included.

    A dataset with a single participant cannot be split without leaking: the result says so and
    writes nothing.
    """
    root = Path(dataset)
    participants = sorted(read_samples(root)["participant"].astype(str).unique().tolist())
    n = len(participants)
    if n < 2:
        return DemoSplit(root, name, None, skipped=(
            f"the dataset has {n} participant ({', '.join(participants)}); a participant-disjoint split needs at "
            "least 2 (3 with validation)"))
    cfg = SplitConfig(test_fraction=0.25 if n >= 4 else 1.0 / n, val_fraction=0.25 if n >= 4 else 0.0, seed=seed)
    res = make_split(root, name, cfg, rebuild=True, check=False)
    problems = check_split(root, name, images=images)
    res.problems = problems
    return DemoSplit(root, name, res, problems, images)
