"""Samples that arrived at their real times, onto their nominal rate.

A robot's sampler asks for 50 Hz and gets what its link gives: 41–44 Hz with gaps on a busy one.
Stored as if every sample were one period apart, a 2.72 s motion would become 2.26 s and training
would see it ~17 % too fast. Samples carry the time each was taken; those that arrived unevenly
are resampled (linearly, per joint) onto the nominal clock over their real duration.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from server.core.records import FormatError

EVEN_TOLERANCE = 0.05  # of a period: closer to the nominal clock than this is taken as on it
GAP_PERIODS = 1.5  # an interval longer than this many periods has samples missing


@dataclass(frozen=True)
class Timing:
    clock: str  # "even": the samples were on the nominal clock; "resampled": they were not
    arrived: int  # samples as they arrived
    gaps: int  # intervals with samples missing
    missing: int  # samples missing in those intervals
    measured_hz: float  # the rate they arrived at
    duration_s: float  # from the first sample's time to the last's

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def note(self) -> str:
        return (
            f"{self.missing} samples missed in {self.gaps} gaps; arrived at {self.measured_hz:.2f} Hz, "
            f"resampled over its real {self.duration_s:.2f} s"
        )


def check_times(times, count: int, where: str, after: float | None = None) -> np.ndarray:
    """``times`` ``(count,)`` s as floats, finite, non-negative, strictly increasing and later than
    ``after`` (the previous chunk's last); FormatError naming the problem."""
    array = np.asarray(times, float)
    if array.shape != (count,):
        raise FormatError(f"{where}: {array.size} times for {count} samples: one time a sample")
    if not np.isfinite(array).all() or (array < 0).any():
        raise FormatError(f"{where}: times must be finite seconds from the recording's start, ≥ 0")
    if (np.diff(array) <= 0).any() or (after is not None and array[0] <= after):
        raise FormatError(f"{where}: times must increase from sample to sample")
    return array


def on_nominal_clock(samples: np.ndarray, times: np.ndarray, rate_hz: float) -> tuple[np.ndarray, Timing]:
    """Samples ``(T,D)`` taken at ``times`` ``(T,)`` s → samples ``(T',D)`` at ``rate_hz`` over the
    same real duration (the last within a period of the real end), and what their timing was."""
    period = 1.0 / rate_hz
    intervals = np.diff(times)
    duration = float(times[-1] - times[0])
    late = intervals > GAP_PERIODS * period
    timing = Timing(
        clock="even",
        arrived=len(samples),
        gaps=int(late.sum()),
        missing=int(np.maximum(np.round(intervals[late] / period) - 1, 0).sum()),
        measured_hz=(len(samples) - 1) / duration if duration > 0 else rate_hz,
        duration_s=duration,
    )
    if len(intervals) == 0 or np.abs(intervals - period).max() <= EVEN_TOLERANCE * period:
        return samples, timing
    grid = times[0] + np.arange(int(np.floor(duration * rate_hz + 1e-9)) + 1) * period
    resampled = np.stack([np.interp(grid, times, samples[:, j]) for j in range(samples.shape[1])], axis=1)
    return resampled, Timing(**{**timing.as_dict(), "clock": "resampled"})
