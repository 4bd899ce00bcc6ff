"""pointdata: build finger-pointing datasets (PointingNet's S, H and P sets) from MoCap + webcam recordings.

The library is usable without the CLI::

    import pointdata as pdt
    pdt.synthesize("sess01")                       # a synthetic session with known truth
    report = pdt.ingest(["sess01"], "my-dataset")  # MCAP -> labelled samples
    ds = pdt.Dataset.open("my-dataset")
    ds.samples.query("label_ok")                  # pandas DataFrame
"""

__version__ = "0.1.0"

from .dataset import Dataset, validate  # noqa: E402
from .ingest import IngestReport, ingest  # noqa: E402
from .session import Session, load_session  # noqa: E402
from .sources import probe  # noqa: E402
from .synth import SynthConfig, synthesize  # noqa: E402

__all__ = [
    "Dataset",
    "IngestReport",
    "Session",
    "SynthConfig",
    "ingest",
    "load_session",
    "probe",
    "synthesize",
    "validate",
    "__version__",
]
