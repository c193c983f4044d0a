"""Replay state: play / pause / seek / speed / loop over a trajectory sampled at its own rate."""

from __future__ import annotations

from dataclasses import dataclass

SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)


@dataclass
class Playback:
    samples: int  # length of the longest trajectory shown
    rate_hz: float
    time_s: float = 0.0
    playing: bool = False
    speed: float = 1.0
    loop: bool = True

    @property
    def duration_s(self) -> float:
        return max(0.0, (self.samples - 1) / self.rate_hz)

    @property
    def index(self) -> int:
        """The sample shown now."""
        return min(self.samples - 1, int(round(self.time_s * self.rate_hz)))

    def set_speed(self, speed: float) -> None:
        if not SPEEDS[0] <= speed <= SPEEDS[-1]:
            raise ValueError(f"speed must be within {SPEEDS[0]}..{SPEEDS[-1]}, got {speed}")
        self.speed = speed

    def seek(self, time_s: float) -> None:
        self.time_s = min(max(0.0, time_s), self.duration_s)

    def advance(self, dt_s: float) -> int:
        """Move on by ``dt_s`` of wall time (when playing); returns the sample to show."""
        if self.playing:
            t = self.time_s + dt_s * self.speed
            if t > self.duration_s:
                if self.loop and self.duration_s > 0:
                    t %= self.duration_s
                else:
                    t, self.playing = self.duration_s, False
            self.time_s = t
        return self.index
