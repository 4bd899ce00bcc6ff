"""The dataset contract: schema + pointdata.json, writer, reader, validate."""

from .reader import Dataset, read_samples, sets
from .schema import COLUMNS, SCHEMA, SCHEMA_VERSION, DatasetInfo, SessionRecord, image_path, sample_id
from .validate import Problem, validate

__all__ = [
    "COLUMNS",
    "SCHEMA",
    "SCHEMA_VERSION",
    "Dataset",
    "DatasetInfo",
    "Problem",
    "SessionRecord",
    "image_path",
    "read_samples",
    "sample_id",
    "sets",
    "validate",
]
