"""Demonstrations: validated creation, all-or-nothing import of files, plotting-sized samples."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from sqlalchemy.orm import Session

from server.formats import parse_demo, validate_rate, validate_samples
from storage.models import Demo


def new_demo(arm: str, rate_hz: float, samples, where: str, **fields) -> Demo:
    """A validated demo row (not yet added); FormatError names the problem."""
    rate = validate_rate(rate_hz, where)
    array = validate_samples(arm, samples, where, rate)  # type: ignore[arg-type]
    demo = Demo(arm=arm, rate_hz=rate, **fields)
    demo.array = array
    return demo


def import_demo_files(session: Session, files: Iterable[tuple[str, bytes]]) -> list[Demo]:
    """Demo files (name, bytes) → stored demos; the first bad file refuses them all."""
    rows = []
    for name, data in files:
        parsed = parse_demo(name, data)
        demo = Demo(
            arm=parsed.arm,
            rate_hz=parsed.rate_hz,
            task=parsed.task,
            source="upload",
            notes=parsed.notes,
            meta={"file": name, **parsed.meta},
        )
        demo.array = parsed.samples
        rows.append(demo)
    session.add_all(rows)
    session.commit()
    return rows


def downsampled(samples: np.ndarray, max_points: int | None) -> np.ndarray:
    """At most ``max_points`` rows of ``samples`` ``(T,5)``, evenly spaced, first and last kept."""
    if max_points is None or len(samples) <= max_points:
        return samples
    return samples[np.unique(np.linspace(0, len(samples) - 1, max_points).round().astype(int))]
