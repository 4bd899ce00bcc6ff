"""``pointdata demo``: synthesise a session, ingest it, validate it, score it against the truth."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

from .dataset import Dataset, Problem, validate
from .errors import PointdataError
from .ingest import IngestReport, ingest
from .synth import SynthConfig, synthesize
from .synth.compare import LabelError, compare_to_truth

MARKER = ".pointdata-demo"
DEMO_CONFIG = SynthConfig(
    seconds=20.0, latency_s=0.045, clock_offset_s=0.25, jitter_s=0.002, dropouts=2, dropout_s=0.3, seed=7,
    participant="P01", environment="synth-lab", session="demo-P01", scenes=True,
)
# three shorter sessions of other participants, so the demo dataset can be split by participant
OTHER_PARTICIPANTS = tuple(
    replace(DEMO_CONFIG, seconds=4.0, seed=8 + i, participant=p, session=f"demo-{p}", dropouts=1,
            latency_s=0.02 + 0.02 * i)
    for i, p in enumerate(("P02", "P03", "P04"))
)


@dataclass
class DemoResult:
    out: Path
    session_dir: Path
    dataset: Path
    ingest: IngestReport
    problems: list[Problem]
    error: LabelError  # of the main session
    errors: dict[str, LabelError] = field(default_factory=dict)  # every session
    truth_imports: list[str] = field(default_factory=list)  # masks import / labels import summaries
    split_summary: str = ""
    split_problems: list = field(default_factory=list)
    rrd_message: str = ""

    def summary(self) -> str:
        e = self.error
        lines = [
            f"session  {self.session_dir}  (synthetic, {DEMO_CONFIG.seconds:.0f} s, latency {DEMO_CONFIG.latency_s * 1000:.0f} ms,"
            f" clock offset {DEMO_CONFIG.clock_offset_s * 1000:.0f} ms, jitter {DEMO_CONFIG.jitter_s * 1000:.0f} ms,"
            f" {DEMO_CONFIG.dropouts} finger dropouts)",
            f"dataset  {self.dataset}",
            self.ingest.summary(),
            f"validate {'OK' if not self.problems else f'{len(self.problems)} problems'}",
            *[f"  {p}" for p in self.problems],
            "label error against the synthetic truth:",
            f"  label_ok agrees with the truth on {e.agree}/{e.frames} frames ({e.truth_labelled} labellable)",
            f"  position  mean {e.pos_mean_mm:.4f} mm   max {e.pos_max_mm:.4f} mm",
            f"  direction mean {e.dir_mean_deg:.4f} deg  max {e.dir_max_deg:.4f} deg"
            f"  (yaw max {e.yaw_max_deg:.4f}, pitch max {e.pitch_max_deg:.4f})",
        ]
        for name, er in self.errors.items():
            if name != DEMO_CONFIG.session:
                lines.append(f"  {name}: agrees {er.agree}/{er.frames}, position max {er.pos_max_mm:.4f} mm,"
                             f" direction max {er.dir_max_deg:.4f} deg")
        if self.truth_imports:
            lines.append("S and H truth imported through the user's importers (masks import --format coco, labels import --format csv):")
            lines += [f"  {t}" for t in self.truth_imports]
        if self.split_summary:
            lines.append(self.split_summary)
        if self.rrd_message:
            lines.append(self.rrd_message)
        return "\n".join(lines)

    @property
    def ok(self) -> bool:
        return not self.problems and not self.split_problems


def run_demo(out: str | Path = "pointdata-demo", *, progress: bool = True) -> DemoResult:
    out = Path(out)
    if out.exists():
        if not (out / MARKER).exists():
            if out.is_dir() and not any(out.iterdir()):
                out.rmdir()
            else:
                raise PointdataError("exists and was not made by `pointdata demo`; give another --out", path=out)
        else:
            shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / MARKER).write_text("made by `pointdata demo`; safe to delete\n")
    session_dir = out / "session"
    synthesize(session_dir, DEMO_CONFIG)
    dirs = {DEMO_CONFIG.session: session_dir}
    for cfg in OTHER_PARTICIPANTS:
        dirs[cfg.session] = synthesize(out / f"session-{cfg.participant}", cfg).directory
    dataset = out / "dataset"
    report = ingest(list(dirs.values()), dataset, progress=progress)
    problems = validate(dataset)
    ds = Dataset.open(dataset)
    errors = {name: compare_to_truth(ds.samples, d, session=name) for name, d in dirs.items()}
    res = DemoResult(out, session_dir, dataset, report, problems, errors[DEMO_CONFIG.session], errors)

    from .curation.labels import import_labels
    from .curation.masks import import_masks

    nm = nl = 0
    for name, d in dirs.items():  # what synth wrote as an annotation tool would: COCO masks, a labels CSV
        nm += import_masks(dataset, Path(d) / "truth" / "masks.json", fmt="coco", labels=["arm"], save_report=False, empty_ok=True).imported
        nl += import_labels(dataset, Path(d) / "truth" / "labels.csv", "csv", save_report=False).imported
    res.truth_imports = [f"{nm} masks from {len(dirs)} truth/masks.json, {nl} pointing labels (and edge-case tags) "
                         f"from {len(dirs)} truth/labels.csv"]

    from .splits.demo import demo_split

    sp = demo_split(dataset)
    res.split_summary, res.split_problems = sp.summary(), list(sp.problems)

    from .inspect import save_rrd

    rrd = save_rrd(dataset, out / "demo.rrd", session=DEMO_CONFIG.session, world_up="y")
    res.rrd_message = rrd.message()
    return res
