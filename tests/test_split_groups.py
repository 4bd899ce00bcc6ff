"""Split groups are the connected components of sessions linked by participant (and environment)."""

from __future__ import annotations

import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from pointdata.splits.build import _components


def _reference(rows: list[tuple[str, str, str]], by: tuple[str, ...]) -> set[frozenset[str]]:
    """Sessions grouped by repeated merging (slow, obviously right)."""
    groups = [{s} for s in sorted({s for _, _, s in rows})]
    keys = {s: set() for _, _, s in rows}
    for p, e, s in rows:
        if "participant" in by:
            keys[s].add(("p", p))
        if "environment" in by:
            keys[s].add(("e", e))
    merged = True
    while merged:
        merged = False
        for i in range(len(groups)):
            for j in range(i + 1, len(groups)):
                ki = set().union(*(keys[s] for s in groups[i]))
                kj = set().union(*(keys[s] for s in groups[j]))
                if ki & kj:
                    groups[i] |= groups.pop(j)
                    merged = True
                    break
            if merged:
                break
    return {frozenset(g) for g in groups}


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from("ABCDE"), st.sampled_from("xyz"), st.sampled_from("0123456789")),
                min_size=1, max_size=25),
       st.sampled_from([("participant",), ("participant", "environment")]))
def test_groups_are_the_connected_components(rows, by):
    sel = pd.DataFrame(rows, columns=["participant", "environment", "session"])
    grp = _components(sel, by)
    got = {frozenset(g.sessions) for g in grp.infos}
    assert got == _reference(rows, by)
    # every sample is coded with the group holding its session, and the counts add up
    for i, s in enumerate(sel["session"]):
        assert s in grp.infos[grp.code[i]].sessions
    assert sum(g.samples for g in grp.infos) == len(sel)
