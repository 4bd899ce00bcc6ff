"""Time alignment: pose interpolation at exposure times, and the estimate of the camera's time shift.

Convention (docs/CONVENTIONS.md "Time alignment"): a frame stamped ``t_stamp`` (camera clock) was
exposed at ``t = t_stamp - latency_s - clock_offset_s`` in the MoCap clock; docs/sync.md.

Modules:

- :mod:`~pointdata.sync.interpolation`: poses at any time (linear + SLERP), with the reason a time has none;
- :mod:`~pointdata.sync.estimate`: :func:`estimate_shift` (latency + offset, and drift, from the data),
  :func:`resolve_sync`; the methods' passes in :mod:`~pointdata.sync.methods`;
- :mod:`~pointdata.sync.gates`: the search settings and the gates that refuse an estimate;
- :mod:`~pointdata.sync.hand_track`: the MoCap hand projected into the image;
- :mod:`~pointdata.sync.images`: image measurements near the hand (change, flow, centroid of change);
- :mod:`~pointdata.sync.centroid`: the hand method's fit; :mod:`~pointdata.sync.arm`: the arm method's;
  :mod:`~pointdata.sync.correlation`: score curves and the correlation methods;
- :mod:`~pointdata.sync.evidence`: the per-frame evidence written next to a dataset.
"""

from .estimate import METHOD, SyncEstimate, estimate_shift, resolve_sync
from .evidence import Evidence, write_evidence
from .gates import default_search
from .interpolation import (
    ISSUE_GAP,
    ISSUE_OUTSIDE,
    ISSUE_UNTRACKED,
    ISSUE_ZERO_QUATERNION,
    Interpolated,
    interpolate,
)

__all__ = [
    "ISSUE_GAP", "ISSUE_OUTSIDE", "ISSUE_UNTRACKED", "ISSUE_ZERO_QUATERNION", "METHOD", "Evidence", "Interpolated",
    "SyncEstimate", "default_search", "estimate_shift", "interpolate", "resolve_sync", "write_evidence",
]
