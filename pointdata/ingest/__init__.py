"""Sessions -> dataset: every image frame becomes one sample, labelled at its exposure time.

Streaming: poses (small) are read first; frames are then streamed once, decoded, resized and
re-encoded by a bounded thread pool (OpenCV releases the GIL); the labels of a session are then
computed in one vectorised pass over all its frame stamps.
Memory stays flat in the number of frames, apart from one small row per frame.

Sessions with ``[sync]`` values "auto" are first estimated (:mod:`pointdata.sync.estimate`: two
more streaming passes). ``jobs > 1`` ingests sessions in parallel worker processes, each writing
its images into the same staging folder; the rows come back to this process, which commits once.

Modules: :mod:`.pipeline` (:func:`ingest`, the whole run in order), :mod:`.session` (one session in named
steps), :mod:`.frames` (frames -> stored JPEGs), :mod:`.parallel` (worker processes), :mod:`.identity`
(recordings told apart by content; annotations carried over on re-ingest), :mod:`.report` (the reports).
"""

from __future__ import annotations

from ..sources.mcap import salvage_mcap
from .frames import ErrorPolicy
from .identity import carried_over, source_fingerprint
from .pipeline import SYNC_DIR, ingest
from .report import IngestReport, SessionReport

__all__ = ["ingest", "IngestReport", "SessionReport", "ErrorPolicy", "SYNC_DIR", "source_fingerprint",
           "carried_over", "salvage_mcap"]
