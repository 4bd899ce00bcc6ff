"""``pointdata report EVAL... --out DIR``: evaluations side by side, one table per task (the paper's
Tables 3 and 4; issue 16/17 tasks add theirs through :meth:`Task.table_row` / :func:`task_table`).

Writes DIR/report.md (each row with the command that made it) and DIR/table-<task>.png.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..tasks import Task, get_task
from . import EVAL_FORMAT, EvaluateError


def read_eval(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    js, mj = p / "eval.json", p / "metrics.json"
    if not js.is_file() or not mj.is_file():
        raise EvaluateError("not an evaluation folder (needs eval.json and metrics.json; made by pointdata evaluate)", path=p)
    try:
        doc = json.loads(js.read_text(encoding="utf-8"))
        doc["metrics"] = json.loads(mj.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise EvaluateError(f"not valid JSON: {err}", path=p) from err
    if doc.get("format") != EVAL_FORMAT:
        raise EvaluateError("not a pointdata evaluation", path=js)
    doc["path"] = str(p)
    return doc


def task_table(task: Task, docs: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of one task's table. Recognition is pivoted like the paper's Table 4 (w/o | w/)."""
    if task.name == "recognition":
        models: dict[str, dict[str, Any]] = {}
        for d in docs:
            r = task.table_row(d)
            m = models.setdefault(r["model"], {"w/o": "-", "w/": "-", "cmd": []})
            m[r["segmentation"]] = f"{r['accuracy']} (n={r['n']}, {r['missing']} missing)"
            m["cmd"].append(f"{r['segmentation']}: `{d.get('command') or d['path']}`")
        header = ["model", "accuracy w/o segmentation", "accuracy w/ segmentation", "commands"]
        return header, [[k, v["w/o"], v["w/"], "<br>".join(v["cmd"])] for k, v in models.items()]
    rows = [task.table_row(d) for d in docs]
    keys = list(dict.fromkeys(k for r in rows for k in r))
    return [*keys, "command"], [[str(r.get(k, "-")) for k in keys] + [f"`{d.get('command') or d['path']}`"]
                                for r, d in zip(rows, docs)]


@dataclass
class Report:
    out: Path
    tables: dict[str, tuple[list[str], list[list[str]]]] = field(default_factory=dict)

    def summary(self) -> str:
        return f"wrote {self.out}/report.md ({', '.join(f'{k}: {len(v[1])} rows' for k, v in self.tables.items())})"


def make_report(evals: list[str | Path], out: str | Path, *, title: str = "pointdata report") -> Report:
    from .figures import table_figure

    if not evals:
        raise EvaluateError("give at least one evaluation folder")
    docs = [read_eval(e) for e in evals]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    by_task: dict[str, list[dict[str, Any]]] = {}
    for d in docs:
        by_task.setdefault(d["task"], []).append(d)
    rep = Report(out)
    lines = [f"# {title}", ""]
    for name, group in by_task.items():
        task = get_task(name)
        header, rows = task_table(task, group)
        rep.tables[name] = (header, rows)
        lines += [f"## {task.table or name}", "", "| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        sides = sorted({f"{d['dataset']} split {d['split']} side {d['side']}" for d in group})
        lines += ["", "Evaluated on: " + "; ".join(f"`{s}`" for s in sides), ""]
        png = table_figure(task.table or name, header[:-1], [r[:-1] for r in rows], out / f"table-{name}.png")
        lines += [f"![{name}]({png.name})", ""]
    (out / "report.md").write_text("\n".join(lines), encoding="utf-8")
    return rep
