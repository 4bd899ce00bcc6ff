"""What users add to samples survives the tool that (re)writes them: one rule for ingest and add-images."""

from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np
import pandas as pd

# Columns set by curation tools (S and H labels), never by ingest or add-images.
ANNOTATION_COLUMNS = ("mask", "mask_instances", "pointing")


def carry_annotations(new: pd.DataFrame, carried: pd.DataFrame, columns: Iterable[str],
                      tool_tags: Mapping[str, set[str]]) -> pd.DataFrame:
    """``new`` rows rewritten by a tool, with what users added to the same samples kept.

    ``carried``: the previous rows of those samples, indexed by sample_id (only rows that are the
    same item). ``columns``: the columns to copy over (annotations, and columns other tools added).
    ``tool_tags``: per session, the tags the tool itself set last time (session.toml tags, or the
    tags given to add-images): those follow the tool's new input; every other previous tag stays.
    """
    if carried.empty:
        return new
    new = new.copy()
    for c in columns:
        if c in carried:
            v = new["sample_id"].map(carried[c])
            new[c] = v.astype("Int32") if c == "mask_instances" else v.astype(object).where(v.notna(), None)
    before = new["sample_id"].map(carried["tags"]) if "tags" in carried else pd.Series(None, index=new.index)
    new["tags"] = [
        list(dict.fromkeys([*tags, *(t for t in (b if isinstance(b, (list, np.ndarray)) else ())
                                     if t not in tool_tags.get(session, set()))]))
        for tags, b, session in zip(new["tags"], before, new["session"])
    ]
    return new
