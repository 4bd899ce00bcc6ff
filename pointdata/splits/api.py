"""``make_split``: build (or update) a split, write it and audit it — the one call that uses every part
(:mod:`.build` assigns, :mod:`.store` reads and writes, :mod:`.check` audits); nothing below imports it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..dataset.lock import writer_lock
from ..dataset.reader import read_samples
from .build import SplitResult, build_split
from .check import check_split
from .config import SplitConfig, SplitError, check_name
from .store import read_split, recover_split, split_config, split_paths, write_split


def make_split(dataset: str | Path, name: str, config: SplitConfig | None = None, *, rebuild: bool = False,
               write: bool = True, check: bool = True, **options: Any) -> SplitResult:
    """Build (or update) split ``name`` of ``dataset``, write it and check it. Options as SplitConfig fields.

    If the split exists and ``rebuild`` is false, its samples keep their side and fold; only groups
    new to it are assigned (the arguments must be the same as when it was made). ``rebuild=True``
    reshuffles from scratch. After writing, :func:`pointdata.splits.check_split` runs and its
    problems are in ``result.problems`` (always empty for a split pointdata wrote).
    """
    check_name(name)
    cfg = config if config is not None else SplitConfig(**options)
    if config is not None and options:
        cfg = SplitConfig.from_dict({**config.to_dict(), **options})
    if write:
        with writer_lock(Path(dataset), f"split make --name {name}"):
            recover_split(dataset, name)
            return _make_split(dataset, name, cfg, rebuild, write, check)
    return _make_split(dataset, name, cfg, rebuild, write, check)


def _make_split(dataset, name: str, cfg: SplitConfig, rebuild: bool, write: bool, check: bool) -> SplitResult:
    samples = read_samples(dataset)
    prior = None
    pq_path, js_path = split_paths(dataset, name)
    if js_path.exists() and not rebuild:
        prior, doc = read_split(dataset, name)
        old = split_config(doc)
        if old != cfg:
            new_d, old_d = cfg.to_dict(), old.to_dict()
            diff = [k for k in new_d if new_d[k] != old_d[k]]

            def arg(k: str, v) -> str:
                return f"--{k.replace('_', '-')} {','.join(v) if isinstance(v, list) else v}"

            raise SplitError(f"split {name!r} exists with other arguments ("
                             + "; ".join(f"{arg(k, old_d[k])} when made, {arg(k, new_d[k])} now" for k in diff)
                             + "); repeat its arguments to update it, pass --rebuild to replace it, or choose another "
                               "--name", path=js_path)
    result = build_split(samples, cfg, name=name, prior=prior)
    if write:
        result.paths = write_split(dataset, result)
        if check:
            result.problems = check_split(dataset, name)
    return result


__all__ = ["make_split"]
