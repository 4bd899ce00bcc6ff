"""What a split is asked to be: :class:`SplitConfig`, the file layout, the balance bins."""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field
from typing import Any

from ..errors import PointdataError


class SplitError(PointdataError):
    """A split cannot be built, read or updated as asked."""


SPLITS_DIR = "splits"
SPLIT_FORMAT = "pointdata-split"
SPLIT_VERSION = 1
SIDES = ("train", "val", "test")
GROUP_KEYS = ("participant", "environment", "session")  # the canonical order of --by
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
DEFAULT_TEST_FRACTION = 0.25  # the paper: 9 participants train, 3 test

# Balance bins (left-closed). Distance and yaw bins are over set P (label_ok) samples.
DISTANCE_BINS_M = (0.0, 1.0, 2.0, 3.0, 4.0, math.inf)
YAW_BINS_DEG = (-180.0, -125.0, -75.0, -25.0, 25.0, 75.0, 125.0, 180.0001)


def parse_by(value: str | tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """``"participant,environment"`` -> ``("participant", "environment")`` in canonical order."""
    items = [v.strip() for v in (value.split(",") if isinstance(value, str) else value) if v.strip()]
    aliases = {"participants": "participant", "env": "environment", "environments": "environment", "sessions": "session"}
    items = [aliases.get(v, v) for v in items]
    bad = [v for v in items if v not in GROUP_KEYS]
    if bad or not items:
        raise SplitError(f"--by {value!r}: use 'participant' or 'participant,environment'")
    if "participant" not in items:
        # a split that lets one person's frames onto two sides leaks by construction: never offered
        raise SplitError(f"--by {value!r}: participants are always kept disjoint; use 'participant' or "
                         "'participant,environment'")
    return tuple(k for k in GROUP_KEYS if k in items and k != "session")


@dataclass(frozen=True)
class SplitConfig:
    """The arguments of a split. Everything that decides the assignment is here (and in the JSON).

    - ``by``: the keys that must be disjoint between sides; ``session`` is always implied.
    - ``test_participants`` (explicit) or ``test_fraction`` (of the groups, chosen with ``seed``;
      default 0.25 unless ``folds`` is given without either).
    - ``val_fraction``: of the groups, disjoint in the same way (not with ``folds``).
    - ``folds``: k-fold over the non-test groups (``fold`` column); ``leave_one_out``: one fold per group.
    - ``test_tags``: samples with any of these tags are test-only; their groups go to test.
    - ``where``: the shared query syntax (pointdata.query.select); only matching samples are split.
    - ``drop_crossing``: with ``by`` participant and environment, when no clean cut exists, leave
      out the samples of a participant recorded in an environment of the other side.
    - ``balance``: balance S/H/P, the pointing label and distance/yaw bins (else sizes only).
    """

    by: tuple[str, ...] = ("participant",)
    test_participants: tuple[str, ...] = ()
    test_fraction: float | None = None
    val_fraction: float = 0.0
    folds: int | None = None
    leave_one_out: bool = False
    test_tags: tuple[str, ...] = ()
    where: str | None = None
    seed: int = 0
    drop_crossing: bool = False
    balance: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "by", parse_by(self.by))
        for name in ("test_participants", "test_tags"):
            v = getattr(self, name)
            if isinstance(v, str):
                v = v.split(",")
            object.__setattr__(self, name, tuple(sorted({s.strip() for s in v if s.strip()})))
        if self.where is not None and not self.where.strip():
            object.__setattr__(self, "where", None)
        if self.test_fraction is not None and not 0.0 <= self.test_fraction < 1.0:
            raise SplitError(f"--test-fraction must be in [0, 1), got {self.test_fraction}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise SplitError(f"--val-fraction must be in [0, 1), got {self.val_fraction}")
        if self.test_participants and self.test_fraction is not None:
            raise SplitError("give --test-participants or --test-fraction, not both")
        if self.folds is not None and self.folds < 2:
            raise SplitError(f"--folds must be at least 2, got {self.folds}")
        if self.leave_one_out and self.folds is not None:
            raise SplitError("give --folds K or leave-one-out, not both")
        if self.cross_validation and self.val_fraction:
            raise SplitError("--val-fraction does not combine with --folds: the folds are the validation sets")
        if self.drop_crossing and not {"participant", "environment"} <= set(self.by):
            raise SplitError("--drop-crossing only applies to --by participant,environment")

    @property
    def cross_validation(self) -> bool:
        return self.folds is not None or self.leave_one_out

    @property
    def effective_test_fraction(self) -> float:
        """The test fraction used when no participants are named: 0.25, or 0 for plain cross-validation."""
        if self.test_fraction is not None:
            return self.test_fraction
        return 0.0 if self.cross_validation or self.test_participants else DEFAULT_TEST_FRACTION

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("by", "test_participants", "test_tags"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SplitConfig:
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise SplitError(f"unknown split argument {unknown[0]!r}")
        d = dict(d)
        for k in ("by", "test_participants", "test_tags"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


def check_name(name: str) -> str:
    if not NAME_RE.match(name or ""):
        raise SplitError(f"bad split name {name!r}: use letters, digits, '.', '_' and '-'")
    return name


@dataclass
class GroupInfo:
    """One unit of assignment: samples that must stay on one side together."""

    name: str
    participants: tuple[str, ...]
    environments: tuple[str, ...]
    sessions: tuple[str, ...]
    samples: int
    side: str = ""
    fold: int | None = None
    new: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = {"name": self.name, "side": self.side, "participants": list(self.participants),
             "environments": list(self.environments), "sessions": list(self.sessions), "samples": self.samples}
        if self.fold is not None:
            d["fold"] = self.fold
        return d
