import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.learning.checkpoint import load_generator, save_generator
from server.learning.dataset import training_set
from server.learning.methods import METHODS, FitContext
from server.learning.methods.lookup import build as build_mdc
from server.learning.methods.mixture import GMRConfig
from server.learning.methods.mixture import build as build_gmr
from server.learning.methods.planner import NSPConfig, plan, tracking_gains
from server.learning.template import average_template
from server.learning.training import TrainConfig
from server.learning.transform import transform_to_endpoints
from server.robot.kinematics import arm_limits
from tests.learning.factories import example_arm, generator_meta

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains

FAST = TrainConfig(max_epochs=1, batch_size=256)


def example_rows(rows_per_observation: int = 4):
    data = example_arm("left")
    template = average_template(data.demos, data.rates_hz)
    built = training_set(
        data, template.mean, "bench", "augmented", np.array([], int), rows_per_observation, np.random.default_rng(0)
    )
    return template, built


def test_every_method_is_registered_with_its_source():
    assert {"gru", "gru-m2m", "lstm", "mdc", "mlff", "gmr", "nsp", "promp", "dmp", "diffusion", "act"} <= set(METHODS)
    assert all(m.summary and m.source for m in METHODS.values())


@pytest.mark.parametrize("kind", sorted(set(METHODS) - {"gru-m2m", "lstm"}))  # the recurrent ones share a code path
def test_each_method_fits_generates_and_rebuilds_from_its_file_alone(kind, tmp_path):
    template, built = example_rows()
    generator, history = METHODS[kind].fit(built.inputs, built.trajectories, FitContext(template, FAST))
    assert generator.kind == kind and len(history) >= 1 and np.isfinite(history[-1].validation_loss)
    probe = built.inputs[:7]
    out = generator.generate(probe)
    assert out.shape == (7, *built.trajectories.shape[1:]) and np.isfinite(out).all()
    save_generator(tmp_path / "m.pt", generator, generator_meta(kind=kind))
    loaded, meta = load_generator(tmp_path / "m.pt")
    assert meta == generator_meta(kind=kind) and loaded.kind == kind
    np.testing.assert_array_equal(loaded.generate(probe), out)


def test_mdc_replays_the_taught_demo_for_a_taught_grasp():
    template, built = example_rows()
    mdc = build_mdc(built.inputs.astype(float), built.trajectories.astype(float), FitContext(template, FAST))
    for k in (0, len(mdc.means) // 2, len(mdc.means) - 1):
        query = np.concatenate([mdc.means[k], mdc.demos[k, 0]])[None]
        np.testing.assert_allclose(mdc.generate(query)[0], mdc.demos[k], atol=1e-9)


def test_gmr_through_noisy_copies_of_a_mean_reproduces_the_mean():
    template, built = example_rows(1)
    rng = np.random.default_rng(0)
    mean = template.mean
    y = mean[None] + rng.normal(0, 0.01, (300, *mean.shape))
    x = rng.uniform(-1, 1, (300, 7))  # inputs that say nothing about the trajectory
    gmr = build_gmr(x, y, FitContext(template, FAST), GMRConfig(components=8, max_rows=300))
    reproduced = gmr.generate(rng.uniform(-1, 1, (20, 7)))
    error = np.abs(reproduced - mean[None])
    assert error.mean() < 0.02 and error.max() < 0.1  # rad, for a mean that swings by:
    assert np.abs(mean - mean.mean(axis=0)).max() > 0.3


@given(seed=st.integers(0, 10_000))
@settings(max_examples=25, deadline=None)
def test_the_next_state_planner_reaches_the_goal_from_any_start_within_limits(seed):
    rng = np.random.default_rng(seed)
    lower, upper = arm_limits("left")
    start, goal = rng.uniform(lower, upper, (2, 1, 5))
    template = np.linspace(0, 1, 25)[:, None] * np.ones(5)
    spread = rng.uniform(0.001, 0.5, (25, 5))
    desired = transform_to_endpoints(template, start, goal)
    config = NSPConfig()
    path = plan(desired, goal, tracking_gains(spread, config), 2.0, config)
    np.testing.assert_allclose(path[0, 0], start[0], atol=1e-12)
    assert np.abs(path[0, -1] - goal[0]).max() < 0.01 * max(1.0, np.abs(goal - start).max())
    assert np.all(tracking_gains(spread, config) <= config.alpha / 4)  # critically damped or slower


def test_primitives_pass_through_the_start_and_the_regressed_final_posture():
    template, built = example_rows()
    for kind in ("promp", "dmp"):
        generator, _ = METHODS[kind].fit(built.inputs, built.trajectories, FitContext(template, FAST))
        probe = built.inputs[:5].astype(float)
        out = generator.generate(probe)
        goals = generator.goals.predict(probe[:, :-5])
        np.testing.assert_allclose(out[:, 0], probe[:, -5:], atol=0.01)
        np.testing.assert_allclose(out[:, -1], goals, atol=0.02)


def test_the_dmp_gives_every_row_the_rollout_the_library_integrates_for_its_start_and_goal():
    """The DMP's generate (three rollouts, combined) against the library's own rollout of each row's
    start and predicted goal, on starts across the arm's range."""
    from movement_primitives.dmp import DMP

    from server.learning.template import resample

    template, built = example_rows()
    generator, _ = METHODS["dmp"].fit(built.inputs, built.trajectories, FitContext(template, FAST))
    lower, upper = arm_limits("left")
    probe = built.inputs[:6].astype(float)
    probe[:, -5:] = np.random.default_rng(3).uniform(lower, upper, (6, 5))
    goals = generator.goals.predict(probe[:, :-5])
    config, duration = generator.config, generator.duration_s
    dmp = DMP(
        5, execution_time=duration, dt=duration / config.integration_steps, n_weights_per_dim=config.weights_per_joint
    )
    dmp.imitate(np.linspace(0.0, duration, len(generator.template)), generator.template)
    integrated = []
    for start, goal in zip(probe[:, -5:], goals, strict=True):
        dmp.configure(start_y=start, goal_y=goal)
        integrated.append(resample(dmp.open_loop()[1], len(generator.template)))
    np.testing.assert_allclose(generator.generate(probe), np.array(integrated), rtol=0, atol=1e-9)


@pytest.mark.parametrize("kind", ["diffusion", "act"])
def test_a_modern_policy_learns_and_gives_a_row_the_same_trajectory_in_any_batch(kind):
    template, built = example_rows(16)
    config = TrainConfig(max_epochs=8, batch_size=64, patience=8)
    generator, history = METHODS[kind].fit(built.inputs, built.trajectories, FitContext(template, config))
    # What it generates for held-out rows, against the spread of the trajectories themselves (1 in
    # normalised units): far below it once trained, and below its first epoch's.
    assert (
        history[-1].validation_loss < 0.5 * history[0].validation_loss and min(h.validation_loss for h in history) < 0.3
    )
    probe = built.inputs[:9]
    together = generator.generate(probe)
    alone = np.concatenate([generator.generate(row[None]) for row in probe])
    np.testing.assert_allclose(alone, together, atol=1e-6)  # sampling noise does not depend on the batch


@pytest.mark.parametrize(
    ("kind", "settings", "read"),
    [("act", {"width": 32, "heads": 2}, "width"), ("gmr", {"components": 4}, "components")],
)
def test_a_method_s_own_settings_reach_its_model_and_its_file(kind, settings, read, tmp_path):
    template, built = example_rows()
    generator, _ = METHODS[kind].fit(built.inputs, built.trajectories, FitContext(template, FAST, settings=settings))
    assert getattr(generator.config, read) == settings[read]
    default, _ = METHODS[kind].fit(built.inputs, built.trajectories, FitContext(template, FAST))
    assert getattr(default.config, read) == getattr(METHODS[kind].settings(), read) != settings[read]
    path = tmp_path / f"{kind}.pt"
    save_generator(path, generator, generator_meta(kind))
    assert getattr(load_generator(path)[0].config, read) == settings[read]


def test_every_method_with_settings_says_each_one_with_its_default_and_its_range():
    from pydantic import TypeAdapter

    having = {name for name, method in METHODS.items() if method.settings}
    assert {"act", "diffusion", "gmr", "nsp", "mlff", "promp", "dmp"} <= having
    for name in having:
        schema = TypeAdapter(METHODS[name].settings).json_schema()
        for field, spec in schema["properties"].items():
            assert spec.get("description") and "default" in spec, (name, field)
            if spec.get("type") in ("integer", "number"):
                low = spec.get("minimum", spec.get("exclusiveMinimum"))
                assert low is not None and "maximum" in spec, (name, field)
