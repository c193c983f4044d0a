import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from server.evaluation.coverage import (
    GAP_SLACK_M,
    SUGGESTION_GAP_M,
    BenchMap,
    reachable_placements,
    teach_next,
)
from server.learning.dataset import TaughtStyle
from server.robot import workbench as wb
from tests.learning.factories import example_arm

ALLOWED_M = SUGGESTION_GAP_M - GAP_SLACK_M
coordinates = arrays(float, st.tuples(st.integers(1, 40), st.just(2)), elements=st.floats(0.0, 0.3))


@given(
    xy=coordinates,
    taught=arrays(float, st.tuples(st.integers(0, 6), st.just(2)), elements=st.floats(0.0, 0.3)),
    count=st.integers(1, 6),
    seed=st.integers(0, 1000),
)
@settings(max_examples=60, deadline=None)
def test_suggestions_are_the_worst_placements_kept_apart(xy, taught, count, seed):
    errors = np.random.default_rng(seed).uniform(0, 30, len(xy))
    bench_map = BenchMap("left", xy, errors, np.zeros(len(xy)), taught)
    chosen = teach_next(bench_map, count)
    picked = np.array([[s["x"], s["y"]] for s in chosen]).reshape(-1, 2)
    assert len(chosen) <= count
    assert [s["error_mm"] for s in chosen] == sorted((s["error_mm"] for s in chosen), reverse=True)
    for i, p in enumerate(picked):
        others = np.concatenate([taught, picked[:i]])
        assert len(others) == 0 or np.linalg.norm(others - p, axis=1).min() >= ALLOWED_M
    # Nothing allowed was passed over: every placement left out is near a taught or chosen one,
    # or no worse than the last one chosen.
    for p, e in zip(xy, errors, strict=True):
        near = np.concatenate([taught, picked])
        if len(chosen) < count and (len(near) == 0 or np.linalg.norm(near - p, axis=1).min() >= ALLOWED_M):
            raise AssertionError(f"{p} was allowed but not suggested")
        if len(chosen) == count and e > chosen[-1]["error_mm"]:
            assert np.linalg.norm(near - p, axis=1).min() < ALLOWED_M


def test_reachable_placements_are_on_the_arms_side_and_graspable_in_the_taught_style():
    for arm in ("left", "right"):
        data = example_arm(arm)
        style = TaughtStyle.of(data, np.arange(len(data.targets)))
        placements = reachable_placements(style)
        assert len(placements) > 30
        assert all(wb.arm_for_side(y) == arm for y in placements[:, 1])
        taught = style.marks[:, :2]
        # the taught placements themselves lie on the map's grid or within a cell of it
        assert np.linalg.norm(taught[:, None] - placements[None], axis=2).min(axis=1).max() <= 0.015
        # beyond the taught hull too: the map shows what was never taught
        assert (placements[:, 0] > taught[:, 0].max() + 0.01).any()
