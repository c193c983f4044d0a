"""The study's statistics: intervals that hold what they summarise, paired tests that see only
what differs, Holm's adjustment and the letters of the significance groups."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.evaluation.statistics import (
    Comparison,
    compare_independent_rates,
    compare_paired_errors,
    holm,
    median_interval,
    paired_error_p,
    paired_success_p,
    significance_groups,
    success_rate,
)


@given(st.integers(0, 200), st.integers(1, 200))
def test_a_wilson_interval_holds_the_rate_inside_zero_and_one(successes, extra):
    trials = successes + extra - 1 if successes + extra > 1 else 1
    successes = min(successes, trials)
    rate = success_rate([True] * successes + [False] * (trials - successes))
    assert rate.trials == trials and 0.0 <= rate.low <= rate.rate <= rate.high <= 1.0
    if 0 < successes < trials:
        assert rate.low > 0.0 and rate.high < 1.0


def test_a_perfect_record_of_twelve_is_not_certainty():
    rate = success_rate([True] * 12)
    assert rate.high == pytest.approx(1.0) and rate.low == pytest.approx(
        0.758, abs=5e-4
    )  # Wilson's lower bound for 12/12
    assert str(rate) == "12/12 [76–100%]"
    assert success_rate([]).as_dict() == {"successes": 0, "trials": 0, "rate": None, "ci": [None, None]}


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0, 100, allow_nan=False), min_size=2, max_size=60))
def test_a_bootstrap_interval_holds_the_median_and_is_reproducible(values):
    found = median_interval(values)
    assert found.low <= found.value <= found.high and found.cases == len(values)
    assert median_interval(values) == found


def test_paired_tests_see_only_what_differs():
    same = np.array([True, False] * 20)
    assert paired_success_p(same, same) == 1.0
    # 10 discordant trials, all won by a: exact binomial, 2 × 0.5^10.
    a, b = same.copy(), same.copy()
    a[np.flatnonzero(~same)[:10]] = True
    assert paired_success_p(a, b) == pytest.approx(2 * 0.5**10)
    errors = np.linspace(1, 5, 30)
    assert paired_error_p(errors, errors) == 1.0
    assert paired_error_p(errors, errors + 1.0) < 1e-5


@given(st.lists(st.floats(0, 1, allow_nan=False), min_size=1, max_size=12))
def test_holm_never_lowers_a_p_value_and_keeps_the_order(pvalues):
    adjusted = holm(pvalues)
    assert all(a >= p and a <= 1.0 for a, p in zip(adjusted, pvalues, strict=True))
    order = np.argsort(pvalues, kind="stable")
    assert all(adjusted[i] <= adjusted[j] for i, j in zip(order, order[1:], strict=False))


def test_methods_the_data_cannot_separate_share_a_letter():
    rng = np.random.default_rng(0)
    base = rng.normal(3.0, 1.0, 80)
    errors = {
        "a": base,
        "b": base + rng.normal(0.05, 0.3, 80),
        "c": base + 3.0,
        "d": base + 3.0 + rng.normal(0, 0.3, 80),
    }
    comparisons = compare_paired_errors(errors)
    separated = {frozenset((c.a, c.b)): c.better for c in comparisons if c.better}
    assert separated == {frozenset(p): p[0] for p in [("a", "c"), ("a", "d"), ("b", "c"), ("b", "d")]}
    assert significance_groups(["a", "b", "c", "d"], comparisons) == {"a": "a", "b": "a", "c": "b", "d": "b"}


def test_a_method_between_two_separated_ones_gets_both_letters():
    separated = [Comparison("a", "c", 50, 0.001, 0.003, "a")]
    assert significance_groups(["a", "b", "c"], separated) == {"a": "a", "b": "ab", "c": "b"}


def test_rates_on_trials_of_their_own_are_compared_by_fisher():
    (comparison,) = compare_independent_rates({"a": (24, 24), "b": (12, 24)})
    assert comparison.better == "a" and comparison.p < 0.001 and comparison.pairs == 24
    (tie,) = compare_independent_rates({"a": (11, 12), "b": (12, 12)})
    assert tie.better is None and tie.p == 1.0
