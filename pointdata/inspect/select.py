"""Which frames of a session to log: every N-th, at most R per second, at most M in all."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PointdataError

RATE_TOLERANCE = 0.05  # a frame up to 5 % early (stamp jitter) still counts as the next one


def _step_ns(rate_hz: float) -> int:
    return int(round(1e9 / rate_hz * (1.0 - RATE_TOLERANCE)))


@dataclass(frozen=True)
class FrameSelection:
    """``every``: keep every N-th frame. ``rate_hz``: keep a frame only when about 1/rate s (camera
    stamps, 5 % tolerance for clock jitter) passed since the last kept one. ``max_frames``: stop after
    M frames. Applied in that order, to frames in recording order."""

    every: int = 1
    rate_hz: float | None = None
    max_frames: int | None = None

    def __post_init__(self) -> None:
        if self.every < 1:
            raise PointdataError(f"--every must be >= 1, got {self.every}")
        if self.rate_hz is not None and not self.rate_hz > 0:
            raise PointdataError(f"--rate must be > 0 frames per second, got {self.rate_hz}")
        if self.max_frames is not None and self.max_frames < 1:
            raise PointdataError(f"--max-frames must be >= 1, got {self.max_frames}")

    def indices(self, t_ns: np.ndarray) -> np.ndarray:
        """Positions (into ``t_ns``, recording order) of the frames to log."""
        t = np.asarray(t_ns, dtype=np.int64)
        pos = np.arange(0, len(t), self.every)
        if self.rate_hz is not None:
            keep, last, step = [], None, _step_ns(self.rate_hz)
            for i in pos:
                if last is None or t[i] - last >= step:
                    keep.append(i)
                    last = t[i]
            pos = np.array(keep, dtype=np.int64)
        return pos[: self.max_frames] if self.max_frames else pos

    def streaming(self):
        """A stateful filter ``keep(position, t_ns) -> bool | None`` for streamed frames (None: stop)."""
        state = {"last": None, "kept": 0}
        step = _step_ns(self.rate_hz) if self.rate_hz else 0

        def keep(position: int, t_ns: int) -> bool | None:
            if self.max_frames is not None and state["kept"] >= self.max_frames:
                return None
            if position % self.every:
                return False
            if step and state["last"] is not None and t_ns - state["last"] < step:
                return False
            state["last"] = t_ns
            state["kept"] += 1
            return True

        return keep

    def describe(self) -> str:
        parts = [f"every {self.every}"] if self.every > 1 else []
        if self.rate_hz:
            parts.append(f"<= {self.rate_hz:g} frames/s")
        if self.max_frames:
            parts.append(f"<= {self.max_frames} frames")
        return ", ".join(parts) or "all frames"
