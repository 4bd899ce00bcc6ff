"""H labels: pointing / not pointing, in the ``pointing`` column (nullable bool) of samples.parquet.

Import from the files annotation tools write:

- ``csv``: one row per image; a key column (``original_name``, ``file``, ``filename``,
  ``file_name``, ``image``, ``path``, ``name`` or ``sample_id``) and a label column
  (``pointing``, ``label``, ``class`` or ``choice``) holding 1/0, true/false, yes/no,
  pointing/not_pointing (case and ``-``/space/``_`` ignored); optionally ``tags``
  (``gloves;sitting``), edge-case tags added to the samples whose label is imported.
- ``folders``: ``FOLDER/pointing/*.jpg`` and ``FOLDER/not_pointing/*.jpg`` (any folder name the
  label parser reads: ``1``/``0``, ``non-pointing``, ...), sub-folders included.
- ``labelstudio``: a Label Studio JSON export (a list of tasks with ``annotations[].result[]`` of
  ``type: "choices"``), or its JSON-MIN variant (flat records with a ``choice`` key).

Entries are matched to samples by the rule masks import uses too (:mod:`pointdata.curation.matching`):
``sample_id``; the original file name (``original_name``, with its folders, else its file name),
else the stored image's name; then by file stem (``IMG_1.png`` matches a sample stored from
``IMG_1.jpg``); Label Studio's upload prefix (``/data/upload/3/1a2b3c4d-IMG_1.jpg``) is stripped.
Nothing is skipped silently: every entry
that matches no sample, several samples, or a sample another entry labels differently is
listed in the :class:`ImportReport`, saved as ``DATASET/reports/labels-import-<UTC time>.json``;
the rest is imported.
"""

from __future__ import annotations

import csv
import json
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from ..dataset.lock import locks_dataset
from ..dataset.reader import read_samples
from ..dataset.schema import DatasetInfo
from ..errors import PointdataError, StrictImportError
from ..query import select
from .matching import SampleMatcher, label_studio_image, label_studio_names
from .reports import ImportReport as _ImportReport, Issue
from .tags import TagError, save_samples, as_list, parse_tags

FORMATS = ("csv", "folders", "labelstudio")
KEY_COLUMNS = ("original_name", "file", "filename", "file_name", "image", "path", "name", "sample_id")
LABEL_COLUMNS = ("pointing", "label", "class", "choice")
IMAGE_EXTS = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"}

_TRUE = {"1", "true", "t", "yes", "y", "pointing", "point", "pos", "positive"}
_FALSE = {"0", "false", "f", "no", "n", "not_pointing", "notpointing", "non_pointing", "nonpointing", "no_pointing",
          "neg", "negative"}


class LabelImportError(PointdataError):
    """A label file cannot be read at all (the file and item are named)."""


def parse_pointing(value: object) -> bool | None:
    """``"Pointing"``, ``"not pointing"``, ``1``, ``"false"``, ... -> True / False; None if not a label."""
    if isinstance(value, bool):
        return value
    s = re.sub(r"[\s\-]+", "_", str(value).strip().lower())
    if s in _TRUE:
        return True
    if s in _FALSE:
        return False
    return None


@dataclass(frozen=True)
class LabelEntry:
    """One label read from a file. ``where`` names its place (``labels.csv:12``, a path, ``task 7``)."""

    key: str
    value: str
    where: str
    by_id: bool = False  # the key is a sample_id (CSV column ``sample_id``)
    tags: str = ""  # CSV column ``tags``: edge-case tags to add, comma / semicolon separated
    alt_keys: tuple[str, ...] = ()  # tried when ``key`` names no single sample (Label Studio: the name as uploaded)

    @property
    def pointing(self) -> bool | None:
        return parse_pointing(self.value)


# ---------------------------------------------------------------------------------------------- readers


def read_csv(path: str | Path) -> list[LabelEntry]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise LabelImportError(f"not UTF-8 text: {err}", path=path) from err
    try:
        dialect = csv.Sniffer().sniff(text[:4096], delimiters=",;\t")
    except csv.Error:
        dialect = csv.excel
    rows = csv.DictReader(text.splitlines(), dialect=dialect)
    cols = {c.strip().lower(): c for c in (rows.fieldnames or []) if c}
    key = next((cols[c] for c in KEY_COLUMNS if c in cols), None)
    lab = next((cols[c] for c in LABEL_COLUMNS if c in cols), None)
    if key is None or lab is None:
        missing = "a key column (" + ", ".join(KEY_COLUMNS) + ")" if key is None else "a label column (" + ", ".join(LABEL_COLUMNS) + ")"
        raise LabelImportError(f"needs {missing}; has {list(rows.fieldnames or [])}", path=path)
    by_id = key.strip().lower() == "sample_id"
    tag_col = cols.get("tags")
    out = []
    for i, row in enumerate(rows, start=2):
        k = (row.get(key) or "").strip()
        tags = (row.get(tag_col) or "").strip() if tag_col else ""
        out.append(LabelEntry(k, (row.get(lab) or "").strip(), f"{path.name}:{i}", by_id, tags))
    return out


def read_folders(path: str | Path) -> tuple[list[LabelEntry], list[dict]]:
    """Entries from ``path/<class>/**/<image>``; also the class folders that are not a label (reported)."""
    root = Path(path)
    if not root.is_dir():
        raise LabelImportError("not a folder (--format folders expects FOLDER/pointing/, FOLDER/not_pointing/)", path=root)
    out, bad = [], []
    for cls in sorted(p for p in root.iterdir() if p.is_dir()):
        files = sorted(f for f in cls.rglob("*") if f.is_file() and f.suffix.lower() in IMAGE_EXTS)
        if parse_pointing(cls.name) is None:
            bad.append({"where": str(cls), "key": cls.name, "detail": f"folder name is not a class ({len(files)} images not imported)"})
            continue
        out += [LabelEntry(f.relative_to(cls).as_posix(), cls.name, f.relative_to(root).as_posix()) for f in files]
    if not out and not bad:
        raise LabelImportError("no class folders with images (expected pointing/ and not_pointing/)", path=root)
    return out, bad


def read_labelstudio(path: str | Path, *, from_name: str | None = None) -> list[LabelEntry]:
    """Label Studio JSON (tasks with annotations) or JSON-MIN export -> entries.

    Per task, the choices of every non-cancelled annotation are entries (several annotators
    that disagree show up as a conflict); predictions are ignored. Tasks with no choice are
    entries with an empty value. ``from_name``: the ``<Choices name=...>`` control to read when the
    project has several (default: every ``choices`` result; in JSON-MIN the key named so, else
    the first of ``pointing``, ``label``, ``class``, ``choice``).
    """
    path = Path(path)
    try:
        tasks = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise LabelImportError(f"not a Label Studio JSON export: {err}", path=path) from err
    if isinstance(tasks, dict):
        tasks = [tasks]
    if not isinstance(tasks, list):
        raise LabelImportError("not a Label Studio JSON export (expected a list of tasks)", path=path)
    out = []
    for n, task in enumerate(tasks):
        if not isinstance(task, dict):
            raise LabelImportError("task is not an object", path=path, item=f"task #{n}")
        where = f"{path.name} task {task.get('id', '#' + str(n))}"
        key = label_studio_image(task) or str(task.get("file_upload") or "")  # reported as written
        alt = label_studio_names(task)
        if "annotations" in task:
            values = []
            for ann in task.get("annotations") or []:
                if ann.get("was_cancelled"):
                    continue
                for res in ann.get("result") or []:
                    if res.get("type") == "choices" and (from_name is None or res.get("from_name") == from_name):
                        values += [str(c) for c in (res.get("value") or {}).get("choices") or []]
            out += [LabelEntry(key, v, where, alt_keys=alt) for v in values] or [LabelEntry(key, "", where, alt_keys=alt)]
        else:  # JSON-MIN: {"image": ..., "<from_name>": "Pointing" or {"choices": [...]}, ...}
            keys = (from_name,) if from_name else LABEL_COLUMNS
            v = next((task[c] for c in keys if c in task), "")
            if isinstance(v, dict):
                v = v.get("choices", "")
            for item in v if isinstance(v, list) else [v]:
                out.append(LabelEntry(key, str(item), where, alt_keys=alt))
    return out


# ---------------------------------------------------------------------------------------------- import


LABEL_PROBLEMS = {"unmatched": "no-match", "ambiguous": "ambiguous-match", "conflicting": "conflict",
                  "invalid": "invalid"}  # report list -> Issue kind


@dataclass
class LabelImportReport(_ImportReport):
    """What :func:`import_labels` did. ``issues`` holds every entry not imported (an Issue: kind, file,
    item = where in the file, key, message); the lists below show them as ``{"where", "key", "detail"}``.

    ``imported``: samples whose label was set (``changed`` of them had no or another label before);
    ``unmatched``: entries naming no sample; ``ambiguous``: entries naming several samples;
    ``conflicting``: samples labelled both ways (none of those entries imported);
    ``duplicates``: samples labelled more than once the same way (imported once: not an issue);
    ``invalid``: entries whose value is not a label or whose key is empty.
    """

    entries: int = 0
    changed: int = 0
    pointing: int = 0
    not_pointing: int = 0
    tagged: int = 0  # samples that got new tags from a CSV ``tags`` column
    duplicates: list[dict] = field(default_factory=list)
    dry_run: bool = False

    @property
    def file(self) -> str:
        return self.source

    def add(self, problem: str, where: str, key: str, detail: str) -> None:
        """Record an entry not imported; ``problem``: one of LABEL_PROBLEMS."""
        self.issues.append(Issue(LABEL_PROBLEMS[problem], self.source, where, detail, key=str(key)))

    def _listed(self, problem: str) -> list[dict]:
        kind = LABEL_PROBLEMS[problem]
        return [{"where": i.item, "key": i.key, "detail": i.message} for i in self.issues if i.kind == kind]

    unmatched = property(lambda self: self._listed("unmatched"))
    ambiguous = property(lambda self: self._listed("ambiguous"))
    conflicting = property(lambda self: self._listed("conflicting"))
    invalid = property(lambda self: self._listed("invalid"))

    @property
    def problems(self) -> int:
        return len(self.issues)

    def to_dict(self) -> dict:
        d = super().to_dict()
        d["file"] = self.source
        for name in LABEL_PROBLEMS:
            d[name] = self._listed(name)
        return d

    def summary(self, *, listed: int = 5) -> str:
        lines = [
            f"{self.file} ({self.format}): {self.entries} entries, {self.imported} samples labelled "
            f"({self.pointing} pointing, {self.not_pointing} not pointing; {self.changed} new or changed)"
            + (f", {self.tagged} got new tags" if self.tagged else "")
            + (" [dry run: nothing written]" if self.dry_run else "")
        ]
        for name in ("unmatched", "ambiguous", "conflicting", "duplicates", "invalid"):
            items = getattr(self, name)
            if items:
                lines.append(f"  {name}: {len(items)}")
                for it in items[:listed]:
                    lines.append(f"    {it['where']}: {it['key']!r}: {it['detail']}")
                if len(items) > listed:
                    lines.append(f"    ... ({len(items) - listed} more in the report)")
        if self.report_path:
            lines.append(f"  report: {self.report_path}")
        return "\n".join(lines)


ImportReport = LabelImportReport  # the name this module always exported


def detect_format(file: str | Path) -> str:
    """The label format of ``file`` by its content: a folder is ``folders``, a file starting with
    ``[`` or ``{`` (JSON) is ``labelstudio``, anything else ``csv``."""
    path = Path(file)
    if path.is_dir():
        return "folders"
    try:
        with open(path, "rb") as f:
            head = f.read(4096).lstrip(b"\xef\xbb\xbf \t\r\n")
    except OSError:
        return "csv"  # read_entries reports the missing file
    return "labelstudio" if head[:1] in (b"[", b"{") else "csv"


def read_entries(file: str | Path, fmt: str | None, *, from_name: str | None = None) -> tuple[list[LabelEntry], list[dict]]:
    """Entries of a label file in format ``fmt`` (FORMATS; None: :func:`detect_format`), and problems found while reading."""
    path = Path(file)
    if fmt is None:
        fmt = detect_format(path)
    if fmt == "csv" and path.is_file() and detect_format(path) == "labelstudio":
        raise LabelImportError("is JSON, not CSV: give --format labelstudio (or leave --format out)", path=path)
    if fmt not in FORMATS:
        raise LabelImportError(f"unknown format {fmt!r}: use one of {', '.join(FORMATS)}", path=path)
    if not path.exists():
        raise LabelImportError("no such file or folder", path=path)
    if fmt == "folders":
        return read_folders(path)
    if path.is_dir():
        raise LabelImportError(f"is a folder; --format {fmt} expects a file", path=path)
    return (read_csv(path) if fmt == "csv" else read_labelstudio(path, from_name=from_name)), []


class _StrictLabelError(LabelImportError, StrictImportError):
    """labels import --strict found entries it would not import: nothing written (exit 3)."""


@locks_dataset("labels import", unless="dry_run")
def import_labels(dataset: str | Path, file: str | Path, fmt: str | None = None, *, dry_run: bool = False,
                  save_report: bool = True, from_name: str | None = None, strict: bool = False) -> LabelImportReport:
    """Set ``pointing`` from a label file; report every entry not imported (module docstring).

    ``strict``: if any entry would not be imported (unmatched, ambiguous, conflicting, invalid),
    raise (StrictImportError, listing the first) and write nothing.

    ``from_name``: Label Studio only, the Choices control to read (:func:`read_labelstudio`).
    """
    root = Path(dataset)
    DatasetInfo.load(root)
    df = read_samples(root)
    fmt = fmt or detect_format(file)
    entries, read_problems = read_entries(file, fmt, from_name=from_name)
    rep = LabelImportReport(str(root), str(file), fmt, entries=len(entries), dry_run=dry_run)
    for p in read_problems:
        rep.add("invalid", p["where"], p["key"], p["detail"])
    matcher = SampleMatcher(df)
    per_sample: dict[object, list[tuple[LabelEntry, bool]]] = defaultdict(list)
    sid = df["sample_id"]
    for e in entries:
        if not e.key:
            rep.add("invalid", e.where, e.key, "no file name / sample_id")
            continue
        value = e.pointing
        if value is None:
            rep.add("invalid", e.where, e.key, f"label {e.value!r} is not pointing / not pointing" if e.value else "no label")
            continue
        try:
            if e.tags:
                parse_tags(e.tags.replace(";", ","))
        except TagError as err:
            rep.add("invalid", e.where, e.key, err.detail)
            continue
        hits = list(matcher.match(e.key, by_id=e.by_id, alt_names=e.alt_keys).hits)
        if not hits:
            rep.add("unmatched", e.where, e.key, "matches no sample (by original_name, sample_id or image name)")
        elif len(hits) > 1:
            ids = ", ".join(sid[h] for h in hits[:5])
            rep.add("ambiguous", e.where, e.key, f"matches {len(hits)} samples ({ids}); use sample_id")
        else:
            per_sample[hits[0]].append((e, value))
    new, add_tags = {}, {}
    for ix, got in per_sample.items():
        values = {v for _, v in got}
        if len(values) > 1:
            where = "; ".join(f"{e.where}={e.value}" for e, _ in got)
            rep.add("conflicting", got[0][0].where, sid[ix], f"labelled both ways ({where}); not imported")
            continue
        if len(got) > 1:
            rep.duplicates.append({"where": got[0][0].where, "key": sid[ix],
                                   "detail": f"{len(got)} entries ({', '.join(e.where for e, _ in got)}); imported once"})
        new[ix] = values.pop()
        if any(e.tags for e, _ in got):
            add_tags[ix] = parse_tags(",".join(e.tags.replace(";", ",") for e, _ in got))
    old = df["pointing"].to_dict()
    rep.changed = sum(int(pd.isna(old[ix]) or bool(old[ix]) != v) for ix, v in new.items())
    rep.imported = len(new)
    rep.pointing = sum(new.values())
    rep.not_pointing = rep.imported - rep.pointing
    for ix, tags in add_tags.items():
        rep.tagged += int(not set(tags) <= set(as_list(df.at[ix, "tags"])))
    if strict and rep.problems:
        first = next(it for name in LABEL_PROBLEMS for it in getattr(rep, name))
        raise _StrictLabelError(f"{rep.problems} entries not importable (strict; nothing written): first: "
                                f"{first['where']}: {first['key']!r}: {first['detail']}", path=file)
    if new and not dry_run:
        col = df["pointing"].astype(object)
        col.loc[list(new)] = list(new.values())
        df["pointing"] = col
        if add_tags:
            df["tags"] = pd.Series([sorted(set(as_list(t)) | set(add_tags[ix])) if ix in add_tags else t
                                    for ix, t in zip(df.index, df["tags"])], index=df.index, dtype=object)
        save_samples(root, df)
    if save_report and not dry_run:
        rep.save("labels-import")
    return rep


# ---------------------------------------------------------------------------------------------- set / unset


@dataclass(frozen=True)
class LabelEdit:
    selected: int
    changed: int
    pointing: bool | None

    def summary(self) -> str:
        what = "unset" if self.pointing is None else ("pointing" if self.pointing else "not pointing")
        return f"{what}: {self.changed} of {self.selected} selected samples changed"


@locks_dataset("labels set", unless="dry_run")
def set_labels(dataset: str | Path, where: str | None, pointing: bool | None, *, dry_run: bool = False) -> LabelEdit:
    """Set ``pointing`` (None: unset, the sample leaves H) on the samples matching ``where``."""
    root = Path(dataset)
    DatasetInfo.load(root)
    df = read_samples(root)
    picked = select(df, where, require=True).index
    old = df.loc[picked, "pointing"]
    if pointing is None:
        changed = int(old.notna().sum())
    else:
        changed = int(sum(pd.isna(v) or bool(v) != pointing for v in old))
    if changed and not dry_run:
        col = df["pointing"].astype(object)
        col.loc[picked] = pointing
        df["pointing"] = col
        save_samples(root, df)
    return LabelEdit(len(picked), changed, pointing)
