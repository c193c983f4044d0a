import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from server.learning.segmentation import SegmentedDemo, fit_segmenter, held_out_scores, monotone_path, teacher_segments
from tests.learning.factories import example_arm


def rule_labelled(count: int) -> list[SegmentedDemo]:
    data = example_arm("left")
    pairs = list(zip(data.demos, data.rates_hz, strict=True))[:count]
    return [SegmentedDemo(samples, rate, teacher_segments("left", samples, rate)) for samples, rate in pairs]


def test_proposals_for_held_out_demos_find_the_users_boundaries():
    scores = held_out_scores(rule_labelled(8))
    assert scores["demos"] == 8
    assert scores["boundary_error_s"] < 0.2 and scores["window_accuracy"] > 0.85


def test_a_proposal_keeps_the_taught_order_and_stays_inside_the_demo():
    demos = rule_labelled(6)
    segmenter = fit_segmenter(demos[:3])
    assert segmenter.order == ["reach", "grasp"]
    for demo in demos[3:]:
        proposal = segmenter.propose(demo.samples, demo.rate_hz)
        assert [s["name"] for s in proposal] == ["reach", "grasp"]
        duration = (len(demo.samples) - 1) / demo.rate_hz
        assert 0 <= proposal[0]["start_s"] < proposal[0]["end_s"] <= proposal[1]["start_s"] < proposal[1]["end_s"]
        assert proposal[1]["end_s"] <= duration


def valid(path) -> bool:
    steps = np.diff(path)
    moves = (steps == 0) | (steps == 1) | ((steps == 2) & (np.asarray(path[1:]) % 2 == 1))
    return path[0] in (0, 1) and path[-1] in (3, 4) and bool(np.all(moves))


@given(scores=arrays(float, st.tuples(st.integers(2, 6), st.just(5)), elements=st.floats(-5, 5)))
@settings(max_examples=60, deadline=None)
def test_the_split_search_finds_the_best_path_that_keeps_the_order(scores):
    path = monotone_path(scores)
    assert valid(path)
    rows = np.arange(len(scores))
    best = max(
        scores[rows, list(p)].sum() for p in itertools.product(range(5), repeat=len(scores)) if valid(np.array(p))
    )
    assert scores[rows, path].sum() == pytest.approx(best)


def test_a_demo_too_short_for_its_segments_gets_no_proposal():
    with pytest.raises(ValueError, match="too few"):
        monotone_path(np.zeros((1, 5)))
