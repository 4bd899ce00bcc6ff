"""pointdata: build finger-pointing datasets (PointingNet's S, H and P sets) from MoCap + webcam recordings.

The library is usable without the CLI::

    import pointdata as pdt
    pdt.synthesize("sess01")                       # a synthetic session with known truth
    report = pdt.ingest(["sess01"], "my-dataset")  # MCAP -> labelled samples
    ds = pdt.Dataset.open("my-dataset")
    ds.samples.query("label_ok")                  # pandas DataFrame
"""

from ._version import __version__
from .dataset import Dataset, validate
from .ingest import IngestReport, ingest
from .session import Session, load_session
from .sources import probe
from .synth import SynthConfig, synthesize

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
