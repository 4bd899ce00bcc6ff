"""What an import or curation command did, saved as ``DATASET/reports/<kind>-<UTC time>.json``.

One writer (:func:`save_report`) for every command that reports (masks import, labels import,
add-images), and one :class:`ImportReport` for the imports: counts, warnings and every item not
imported with its :class:`Issue` (the file, the item in it, a kind and the reason).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..dataset.writer import now_iso

REPORTS_DIR = "reports"


def save_report(dataset: str | Path, kind: str, payload: dict) -> Path:
    """Write ``DATASET/reports/<kind>-<UTC timestamp>.json`` (never overwriting) and return its path."""
    d = Path(dataset) / REPORTS_DIR
    d.mkdir(exist_ok=True)
    stamp = now_iso().replace(":", "").replace("-", "")
    path = d / f"{kind}-{stamp}.json"
    n = 1
    while path.exists():
        path = d / f"{kind}-{stamp}-{n}.json"
        n += 1
    path.write_text(json.dumps(payload, indent=2, default=str) + "\n", encoding="utf-8")
    return path


@dataclass
class Issue:
    """One piece of bad input, with the file and the item (image, annotation, line) it concerns.

    ``key``: the name the input gave the item (an image name, a sample_id), when it is not in ``item``.
    """

    kind: str  # masks: no-match, ambiguous-match, unreadable, outside-image, bad-rle, duplicate, size-mismatch, bad-values, not-annotated, bad-annotation, no-area; labels: no-match, ambiguous-match, conflict, invalid
    file: str
    item: str
    message: str
    key: str = ""

    def __str__(self) -> str:
        return f"{self.file} [{self.item}]: {self.kind}: {self.message}"


def kinds_text(counter: dict[str, int]) -> str:
    """``{"box": 3, "points": 1}`` -> ``"3 box, 1 points"`` (most first)."""
    return ", ".join(f"{n} {k}" for k, n in sorted(counter.items(), key=lambda kv: (-kv[1], kv[0])))


@dataclass
class ImportReport:
    """What an import did: ``imported`` items, ``warnings`` about the whole input, and ``issues``:
    every item not imported and why. Subclassed by each import for its own counts."""

    dataset: str
    source: str
    format: str
    imported: int = 0
    warnings: list[str] = field(default_factory=list)
    issues: list[Issue] = field(default_factory=list)
    report_path: str | None = None
    created_at: str = field(default_factory=now_iso)

    def counts(self) -> dict[str, int]:
        """Issues by kind."""
        out: dict[str, int] = {}
        for i in self.issues:
            out[i.kind] = out.get(i.kind, 0) + 1
        return dict(sorted(out.items()))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["issues_by_kind"] = self.counts()
        return d

    def save(self, kind: str) -> Path:
        """Save :meth:`to_dict` with :func:`save_report`; sets ``report_path``."""
        path = save_report(self.dataset, kind, self.to_dict())
        self.report_path = str(path)
        return path
