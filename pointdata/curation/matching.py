"""Image names, as annotation tools write them, to samples: one rule for masks and labels import.

:class:`SampleMatcher` ``.match(name)`` gives a :class:`Match`: the samples the name names (one:
matched; several: ambiguous, none chosen; none: no match) and, when it is not one, why.

The name is first normalised: ``\\`` becomes ``/``, a leading ``./`` is dropped; a Label Studio
local-files URL (``/data/local-files/?d=dir/x.jpg``) is its ``d`` path; a URL (``scheme://...``,
or a path under ``/data/``) loses its query. Then levels are tried in order, and the first level
that names any sample decides:

1. ``sample_id`` (a key known to be a sample_id, as a CSV ``sample_id`` column, is tried here only);
2. the whole name: ``original_name`` as recorded (add-images records the path relative to the
   folder, ``P03/IMG_1.jpg``), ``<session>/<original_name>``, the name ``masks export`` writes
   (:func:`export_names`), the stored image path with or without ``images/``;
3. the file name: against the ``original_name`` file names, then against the stored images' file
   names (``000012.jpg``);
4. the stem, extension ignored (a mask ``img_1.png`` drawn on ``img_1.jpg``; ``IMG_2.PNG``): the
   export name without its extension, the ``sample_id`` (``<sample_id>.png``), then the same
   file-name levels as 3 by stem.

Several samples at the deciding level are narrowed to those whose ``original_path`` ends with the
name's folders (``phone-b/IMG_1.jpg``), then, for a CVAT project subset, to those under a folder
or session named as the subset; still several is ambiguous. A name under Label Studio's
``/data/upload/`` with its 8-hex upload prefix (``1a2b3c4d-IMG_1.jpg``) is tried without the
prefix, then as uploaded. Alternative names (given by the reader: Label Studio's name as uploaded,
CVAT's ``images/<subset>/<name>``) are tried in order when the name gives no single sample.
"""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import PurePosixPath
from urllib.parse import unquote, urlparse

import pandas as pd

UPLOAD_PREFIX = re.compile(r"^[0-9a-f]{8}-")  # Label Studio prefixes uploaded files with 8 hex digits and "-"
IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass(frozen=True)
class Match:
    """The samples (DataFrame index labels) a name names, and why it is not exactly one."""

    hits: tuple = ()
    reason: str | None = None

    @property
    def index(self):
        """The matched sample's index label, or None (no match, or ambiguous)."""
        return self.hits[0] if len(self.hits) == 1 else None

    @property
    def ambiguous(self) -> bool:
        return len(self.hits) > 1


def export_names(samples: pd.DataFrame) -> pd.Series:
    """The image name written for each sample by ``masks export`` and matched back by import.

    ``original_name`` when it is unique among ``samples``; ``<session>/<original_name>`` when two
    sessions hold the same name; the stored image path without ``images/`` for ingested (MoCap)
    samples, which have no original file.
    """
    orig = samples["original_name"] if "original_name" in samples else pd.Series(None, index=samples.index, dtype=object)
    stored = samples["image"].astype(str).str.replace(r"^images/", "", regex=True)
    names = orig.where(orig.notna(), stored).astype(str)
    dup = names.duplicated(keep=False) & orig.notna()
    return names.where(~dup, samples["session"].astype(str) + "/" + names)


def normalise(name: str) -> str:
    """A name as written by a tool -> a POSIX path (see the module docstring)."""
    name = str(name).replace("\\", "/")
    if "://" in name or name.startswith("/data/"):
        parsed = urlparse(name)
        # local-files/?d=folder/img.jpg: the "d" parameter only (a signed URL's ?GoogleAccessId=... is no name);
        # unquote, not unquote_plus: a "+" in a file name stays
        local = [unquote(q[2:]) for q in parsed.query.split("&") if q.startswith("d=")]
        name = local[0] if local else unquote(parsed.path or name)
    while name.startswith("./"):
        name = name[2:]
    return name


def label_studio_image(task: dict) -> str | None:
    """The image URL of a Label Studio task as written (see :func:`label_studio_names`), or None."""
    data = task.get("data") if isinstance(task.get("data"), dict) else task
    texts = {k: v for k, v in data.items() if isinstance(v, str)}
    url = next((texts[k] for k in ("image", "img", "url", "file", "path") if k in texts), None)
    if url is None:
        url = next((v for v in texts.values() if PurePosixPath(v.split("?")[0]).suffix.lower() in IMAGE_EXTS), None)
    if url is None and data is not task:
        url = next(iter(texts.values()), None)
    return url


def label_studio_names(task: dict) -> tuple[str, ...]:
    """The names to match a Label Studio task's image by, best first: the original file name (URL
    basename with the upload prefix removed), then the name as uploaded (prefix kept).

    The image is ``data.image`` (or ``img``, ``url``, ``file``, ``path``; else the first value that
    names an image file; else the first text value); a JSON-MIN record is its own ``data``. When
    that is not a file path (``"/image2"``: no extension) the name is taken from ``file_upload``
    (``e97d4735-000000000025.jpg``, its 8-hex prefix removed).
    """
    url = label_studio_image(task)
    upload = task.get("file_upload") if isinstance(task.get("file_upload"), str) else None
    name = None
    if url is not None:
        path = normalise(url)
        name = PurePosixPath(path).name
        if "/data/upload/" in url and UPLOAD_PREFIX.match(name):
            return (name[9:], name)
    if (name is None or not PurePosixPath(name).suffix) and upload:
        up = PurePosixPath(upload).name
        return tuple(dict.fromkeys((up[9:] if UPLOAD_PREFIX.match(up) else up, up)))
    return (name,) if name else ()


def _stem(name: str) -> str:
    """The name without its file extension (folders kept): ``a.v2/img_1.png`` -> ``a.v2/img_1``."""
    p = PurePosixPath(name)
    return str(p.with_suffix("")) if p.suffix else name


def _under(session: str, original: object, image: str, folder: str) -> bool:
    """Whether ``<session>/<original_name>`` (else the stored image path) has ``folder`` as a folder."""
    parts = [str(session), *PurePosixPath(str(original if isinstance(original, str) else image)).parts[:-1]]
    return folder.casefold() in (p.casefold() for p in parts)


class SampleMatcher:
    """Name -> samples, by the rule of the module docstring. Built once per import."""

    def __init__(self, samples: pd.DataFrame):
        index = samples.index.tolist()
        orig = (samples["original_name"] if "original_name" in samples
                else pd.Series(None, index=samples.index, dtype=object)).tolist()
        orig = [str(v).replace("\\", "/") if isinstance(v, str) and v else None for v in orig]
        sessions = samples["session"].astype(str).tolist()
        images = samples["image"].astype(str).tolist()
        exports = export_names(samples).tolist()
        self.ids: dict[str, list] = defaultdict(list)
        self.whole: dict[str, list] = defaultdict(list)
        names_orig: dict[str, list] = defaultdict(list)
        names_stored: dict[str, list] = defaultdict(list)
        stems_export: dict[str, list] = defaultdict(list)
        stems_orig: dict[str, list] = defaultdict(list)
        stems_stored: dict[str, list] = defaultdict(list)
        self.where: dict = {}
        paths = (samples["original_path"].tolist() if "original_path" in samples else [None] * len(index))
        self.paths = {ix: p.replace("\\", "/") for ix, p in zip(index, paths) if isinstance(p, str) and p}
        for ix, sid, o, s, img, en in zip(index, samples["sample_id"].astype(str), orig, sessions, images, exports):
            self.ids[sid].append(ix)
            keys = {en, img, img.removeprefix("images/")}
            if o is not None:
                keys |= {o, f"{s}/{o}"}
            for k in keys:
                self.whole[k].append(ix)
            stems_export[_stem(en)].append(ix)
            if sid != _stem(en):
                stems_export[sid].append(ix)  # "<sample_id>.png"
            if o is not None:
                base = PurePosixPath(o).name
                names_orig[base].append(ix)
                stems_orig[_stem(base)].append(ix)
            base = PurePosixPath(img).name
            names_stored[base].append(ix)
            stems_stored[_stem(base)].append(ix)
            self.where[ix] = (s, o, img)
        self.by_name = (names_orig, names_stored)
        self.by_stem = (stems_export, stems_orig, stems_stored)

    def match(self, name: str, *, by_id: bool = False, subset: str | None = None,
              alt_names: tuple[str, ...] = ()) -> Match:
        first = self._match_one(name, by_id=by_id, subset=subset)
        if first.index is not None:
            return first
        for alt in alt_names:
            m = self._match_one(alt, by_id=by_id, subset=subset)
            if m.index is not None:
                return m
        return first

    def _match_one(self, name: str, *, by_id: bool, subset: str | None) -> Match:
        raw = str(name)
        if raw in self.ids:
            return Match(tuple(dict.fromkeys(self.ids[raw])))
        if by_id:
            return Match((), "matches no sample_id")
        path = normalise(raw)
        base = PurePosixPath(path).name
        bases = [base]
        if "/data/upload/" in raw and UPLOAD_PREFIX.match(base):
            bases = [base[9:], base]
        levels = [
            ("name", [self.whole.get(path, []), self.whole.get(path.lstrip("/"), [])]),
            ("file name", [d.get(b, []) for d in self.by_name for b in bases]),
            ("file stem", [self.by_stem[0].get(_stem(path), [])]
             + [d.get(_stem(b), []) for d in self.by_stem for b in bases]),
        ]
        for what, groups in levels:
            for hits in groups:
                hits = list(dict.fromkeys(hits))
                if hits:
                    return self._decide(hits, path, what, subset)
        return Match((), "matches no sample (by sample_id, original file name or stored image name)")

    def _decide(self, hits: list, path: str, what: str, subset: str | None) -> Match:
        if len(hits) > 1 and "/" in path:  # several share the file name: the name's folders tell them apart
            narrowed = [h for h in hits if self.paths.get(h, "").endswith("/" + path) or self.paths.get(h) == path]
            hits = narrowed or hits
        if subset is not None:
            under = [h for h in hits if _under(*self.where[h], subset)]
            if not under:
                s, o, img = self.where[hits[0]]
                shown = f"{s}/{o}" if o is not None else img
                one = f"the only sample of that {what}, {shown}, is" if len(hits) == 1 else \
                    f"none of the {len(hits)} samples of that {what} is"
                return Match((), f"is in subset {subset!r} but {one} not under a folder or session named {subset!r}")
            hits = under
        if len(hits) > 1:
            hint = "; give the full name <session>/<file>" if what == "name" else ""
            return Match(tuple(hits), f"{len(hits)} samples have this {what}{hint}")
        return Match(tuple(hits))
