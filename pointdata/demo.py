"""``pointdata demo``: synthesise a session, ingest it, validate it, score it against the truth."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

from .dataset import Dataset, Problem, validate
from .errors import PointdataError
from .ingest import IngestReport, ingest
from .synth import SynthConfig, synthesize
from .synth.compare import LabelError, compare_to_truth

MARKER = ".pointdata-demo"
DEMO_CONFIG = SynthConfig(
    seconds=20.0, latency_s=0.045, clock_offset_s=0.25, jitter_s=0.002, dropouts=2, dropout_s=0.3, seed=7,
    participant="P01", environment="synth-lab", session="demo-P01",
)


@dataclass
class DemoResult:
    out: Path
    session_dir: Path
    dataset: Path
    ingest: IngestReport
    problems: list[Problem]
    error: LabelError
    extras: dict = field(default_factory=dict)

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
        for k, v in self.extras.items():
            lines.append(f"{k}: {v}")
        return "\n".join(lines)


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
    dataset = out / "dataset"
    report = ingest([session_dir], dataset, progress=progress)
    problems = validate(dataset)
    ds = Dataset.open(dataset)
    err = compare_to_truth(ds.samples, session_dir)
    return DemoResult(out, session_dir, dataset, report, problems, err)
