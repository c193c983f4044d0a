"""Closed-loop comparisons that stop once the data separate two policies, or at the budget."""

import pytest

from server.evaluation.sequential import SequentialPlan, compare_until_separated
from server.jobs.kinds import validate_params
from server.learning.pipeline import policy_from_meta, train_arm_generator, train_selector
from tests.learning.factories import example_arm

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains


@pytest.fixture(scope="module")
def served():
    """Both arms' MDC as the teachbench preset serves it (refined), and the hand selector."""
    params = validate_params("study", {"rows": 300, "epochs": 1})
    job, config = params.training_settings("mdc", 0, 0)
    datas = [example_arm(arm) for arm in ("left", "right")]
    policies = {d.arm: policy_from_meta(*train_arm_generator(d, job, config)) for d in datas}
    return policies, train_selector(datas)[0], datas[0].camera


def test_a_policy_that_grasps_is_separated_from_one_that_cannot_before_the_budget(served):
    policies, selector, camera = served
    plan = SequentialPlan(batch=6, budget=48)
    looks = []
    result = compare_until_separated(selector, policies, {}, camera, plan, seed=3, on_look=looks.append)
    assert result["separated"] and result["better"] == "first"
    assert len(result["trials"]) < plan.budget and len(result["trials"]) % plan.batch == 0
    assert looks == result["looks"] and [look["trials"] for look in looks] == [6 * (i + 1) for i in range(len(looks))]
    # It stopped at the first look whose p reached α / looks, and not before.
    assert looks[-1]["p"] <= plan.alpha / 8 < min([1.0, *(look["p"] for look in looks[:-1])])
    assert result["second"]["successes"] == 0 and looks[-1]["only_second"] == 0


def test_a_policy_against_itself_is_never_separated_and_runs_the_budget_on_the_same_trials(served):
    policies, selector, camera = served
    plan = SequentialPlan(batch=4, budget=8)
    result = compare_until_separated(selector, policies, policies, camera, plan, seed=5)
    assert not result["separated"] and result["better"] is None
    assert len(result["trials"]) == 8 and all(t["first"] == t["second"] for t in result["trials"])
    assert [look["p"] for look in result["looks"]] == [1.0, 1.0]
    again = compare_until_separated(selector, policies, {}, camera, SequentialPlan(batch=4, budget=8), seed=5)
    assert [t["cube_xy"] for t in again["trials"]] == [t["cube_xy"] for t in result["trials"]]


def test_a_plan_needs_a_batch_within_its_budget():
    with pytest.raises(ValueError, match="1 ≤ batch ≤ budget"):
        SequentialPlan(batch=20, budget=10)
