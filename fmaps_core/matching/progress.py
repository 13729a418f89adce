"""The ``progress`` hook of :func:`fmaps_core.match`: which stage a match is entering, and how far it is.

The callable is called as ``progress(stage, fraction)`` at the stage boundaries, only in the calling process (never
in a worker forked by :func:`fmaps_core.parallel.fork_map`), so it may touch the caller's state. Whatever it raises
ends the match and reaches the caller: that is how a user interface cancels a match.
"""

from __future__ import annotations

from ..errors import OptionError

__all__ = ["STAGES", "StageProgress"]

# The stages in the order they are entered (a route skips those it has no use for); match() reports "quality" last.
STAGES = ("proxy", "sides", "candidates", "selection", "refinement", "parts", "lift", "quality")


class StageProgress:
    """Reports stages to a ``progress(stage, fraction)`` callable, with fractions mapped into [low, high] of it.

    A route that runs a whole pipeline inside its own share of the match (a proxy, a part) reports through
    :meth:`within`; the fractions it sees then stay non-decreasing and within [0, 1] for the caller.
    """

    def __init__(self, progress=None, low: float = 0.0, high: float = 1.0):
        if progress is not None and not callable(progress):
            raise OptionError(f"progress={progress!r} is not allowed: progress must be a callable "
                              "progress(stage, fraction) or None.")
        self._progress, self._low, self._high = progress, float(low), float(high)

    def __call__(self, stage: str, fraction: float) -> None:
        """Enter ``stage`` at ``fraction`` (in [0, 1]) of this share of the match; raises what the callable raises."""
        if self._progress is not None:
            f = min(1.0, max(0.0, float(fraction)))
            self._progress(stage, self._low + (self._high - self._low) * f)

    def within(self, low: float, high: float) -> StageProgress:
        """The reporter of the share [low, high] (fractions of this one's) of the match."""
        span = self._high - self._low
        return StageProgress(self._progress, self._low + span * low, self._low + span * high)
