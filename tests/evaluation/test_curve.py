"""The data-efficiency curve: how each strategy chooses where to teach, what a point trains on, and
what the summary concludes from the points."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from server.evaluation.coverage import measure_bench_map
from server.evaluation.curve import (
    VARIANCE_LENGTH_M,
    CurveSetup,
    least_certain,
    run_chain,
    spread_order,
    summarise_curve,
    taught_subset,
    train_taught,
)
from server.jobs.kinds import validate_params
from tests.learning.factories import example_arm

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains

placements = arrays(float, st.tuples(st.integers(2, 15), st.just(2)), elements=st.floats(0.0, 0.3), unique=True)


@given(placements)
def test_a_spread_order_starts_with_the_farthest_pair_and_then_the_farthest_from_all_before(xy):
    order = spread_order(xy)
    assert sorted(order) == list(range(len(xy)))
    distance = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    assert distance[order[0], order[1]] == distance.max()
    for i in range(2, len(order)):
        nearest = distance[:, order[:i]].min(axis=1)
        assert nearest[order[i]] == max(nearest[k] for k in order[i:])


@settings(deadline=None)
@given(placements, st.integers(1, 5))
def test_the_variance_choice_is_an_untaught_placement_no_nearer_the_taught_than_any_other(xy, taught_count):
    taught = list(range(min(taught_count, len(xy) - 1)))
    pick = least_certain(xy, taught)
    assert pick not in taught
    # One taught placement: the GP's variance only falls with distance, so the farthest is chosen.
    # Far enough away the kernel is ~0 and every such placement is equally (un)certain: any of them.
    if len(taught) == 1:
        distance = np.linalg.norm(xy - xy[taught[0]], axis=1)
        correlation = np.exp(-(distance[pick] ** 2) / (2 * VARIANCE_LENGTH_M**2))
        assert np.isclose(distance[pick], distance.max()) or correlation < 1e-6


def test_a_taught_subset_keeps_those_targets_with_their_views_and_demos_only():
    pool = example_arm("left")
    chosen = [5, 0, 9]
    subset = taught_subset(pool, chosen)
    assert np.array_equal(subset.targets, pool.targets[chosen])
    for k, original in enumerate(chosen):
        assert np.array_equal(
            subset.observations[subset.observation_target == k], pool.observations[pool.observation_target == original]
        )
    grasped = pool.demo_target()
    assert len(subset.demos) == sum(int(g in chosen) for g in grasped) > 0
    assert sorted(subset.demo_target().tolist()) == sorted(chosen.index(g) for g in grasped if g in chosen)


def _setup(off_grid: int = 2) -> CurveSetup:
    params = validate_params("curve", {"methods": ["mdc"], "rows": 300, "epochs": 1})
    job, config = params.training_settings("mdc", 0, 0)
    pools = {arm: example_arm(arm) for arm in ("left", "right")}
    return CurveSetup(pools, job, config, off_grid=off_grid)


def test_teach_next_teaches_where_the_model_it_trained_maps_worst():
    setup = _setup()
    points = run_chain(setup, "teach_next", 0, (2, 3))
    assert [p["count"] for p in points] == [2, 3]
    for arm in ("left", "right"):
        first, second = points[0]["arms"][arm]["taught"], points[1]["arms"][arm]["taught"]
        assert second[:2] == first == spread_order(setup.placements(arm))[:2]
        # The third: the worst placement on the map of the model trained on the first two.
        taught = train_taught(setup, {a: points[0]["arms"][a]["taught"] for a in ("left", "right")})
        xy = setup.placements(arm)
        untaught = [k for k in range(len(xy)) if k not in first]
        found = measure_bench_map(
            taught.alone[arm], taught.datas[arm], np.arange(2), np.random.default_rng(0), placements=xy[untaught]
        )
        far = [i for i, k in enumerate(untaught) if np.linalg.norm(xy[first] - xy[k], axis=1).min() >= 0.03 - 1e-9]
        assert second[2] == untaught[max(far, key=lambda i: found.error_mm[i])]
        # Scored on the same placements whatever was taught: one error per placement, each trial once.
        assert len(points[0]["arms"][arm]["served_mm"]) == len(points[1]["arms"][arm]["alone_mm"])
        assert len(points[0]["arms"][arm]["loop"]) == len(points[1]["arms"][arm]["loop"])


def test_random_orders_differ_by_draw_and_the_whole_pool_is_the_same_model_for_every_strategy():
    setup = _setup(off_grid=0)
    whole = len(example_arm("left").targets)
    draws = [run_chain(setup, "random", d, (2, 100)) for d in (0, 1)]
    grid = run_chain(setup, "grid", 0, (100,))
    assert [p["count"] for p in draws[0]] == [2, whole]  # a count past the pool: the whole pool
    assert draws[0][0]["arms"]["left"]["taught"] != draws[1][0]["arms"]["left"]["taught"]
    ends = [d[-1]["arms"]["left"] for d in draws] + [grid[-1]["arms"]["left"]]
    assert all(sorted(e["taught"]) == list(range(whole)) for e in ends)
    assert ends[0]["served_mm"] == ends[1]["served_mm"] == ends[2]["served_mm"]


def _point(strategy: str, draw: int, count: int, served: float, loop: list[bool]) -> dict:
    placements = np.linspace(-0.5, 0.5, 20)
    errors = (served + placements).tolist()
    return {
        "strategy": strategy,
        "draw": draw,
        "count": count,
        "arms": {"left": {"taught": [], "alone_mm": errors, "served_mm": errors, "loop": loop}},
    }


def test_the_summary_says_when_each_strategy_reaches_the_targets_and_whether_teach_next_beats_random():
    good, poor = [True] * 20, [True] * 10 + [False] * 10
    points = [
        _point("teach_next", 0, 2, 9.0, poor),
        _point("teach_next", 0, 4, 2.0, good),
        _point("teach_next", 0, 12, 2.0, good),
        *(_point("random", d, 2, 9.0 + d, poor) for d in range(3)),
        *(_point("random", d, 4, 8.0 + d, poor) for d in range(3)),
        *(_point("random", d, 12, 2.0, good) for d in range(3)),
    ]
    summary = summarise_curve(points)["left"]
    four = summary["table"]["random"][4]
    assert four["draws"] == 3 and four["served_mm"]["per_draw"] == pytest.approx([8.0, 9.0, 10.0])
    assert four["loop"]["successes"] == 30 and four["loop"]["trials"] == 60
    versus = summary["teach_next_vs_random"][4]
    assert versus["served_mm"]["median_difference_mm"] == pytest.approx(-7.0) and versus["served_mm"]["p"] < 0.001
    assert versus["served_mm"]["better_than_draws"] == 3
    assert versus["loop"]["rate_difference"] == 0.5 and versus["loop"]["p"] < 0.01
    reached = summary["reached"]["per_strategy"]
    assert reached["teach_next"] == {"target": [4], "largest": [4]}
    assert reached["random"] == {"target": [12, 12, 12], "largest": [12, 12, 12]}
