import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from server.learning import train
from server.learning.checkpoint import load_generator, save_generator
from server.learning.generators import (
    FEW_ROWS,
    RECURRENT_KINDS,
    FewRowsGRU,
    GeneratorConfig,
    build_network,
    default_config,
)
from server.learning.train import TrainConfig, train_generator
from tests.learning.factories import generator_meta, tiny_regression


@pytest.mark.parametrize("kind", RECURRENT_KINDS)
def test_a_tiny_generator_overfits_a_tiny_set(kind):
    inputs, trajectories = tiny_regression()
    config = TrainConfig(learning_rate=1e-2, batch_size=16, max_epochs=150, patience=150, validation_fraction=0.1)
    generator, history = train_generator(default_config(kind, 9, 6), inputs, trajectories, config)
    assert history[-1].train_loss < 0.05 * history[0].train_loss
    error = np.abs(generator.generate(inputs) - trajectories)
    assert np.median(error) < 0.05


def test_training_is_deterministic_and_reports_every_epoch():
    inputs, trajectories = tiny_regression()
    seen = []
    config = TrainConfig(max_epochs=3, patience=10, batch_size=16)
    first, history = train_generator(default_config("gru", 9, 6), inputs, trajectories, config, seen.append)
    second, _ = train_generator(default_config("gru", 9, 6), inputs, trajectories, config)
    assert [r.epoch for r in seen] == [1, 2, 3] == [r.epoch for r in history]
    assert all(r.elapsed_s >= 0 and np.isfinite(r.validation_loss) for r in seen)
    np.testing.assert_array_equal(first.generate(inputs), second.generate(inputs))


def test_early_stopping_keeps_the_best_epoch(monkeypatch):
    """A validation-loss sequence we script: best at epoch 3, patience 2 → stop after epoch 5, with
    epoch 3's weights (compared exactly with the state the network had when epoch 3 was scored)."""
    scripted = iter([3.0, 2.0, 1.0, 1.5, 1.2, 0.5, 0.1])
    states = []

    def scored(network, *args):
        states.append({k: v.clone() for k, v in network.state_dict().items()})
        return next(scripted)

    monkeypatch.setattr(train, "_validation_loss", scored)
    inputs, trajectories = tiny_regression()
    config = TrainConfig(learning_rate=1e-2, max_epochs=30, patience=2, batch_size=8)
    generator, history = train_generator(default_config("gru", 9, 6), inputs, trajectories, config)
    assert [h.validation_loss for h in history] == [3.0, 2.0, 1.0, 1.5, 1.2]
    returned = generator.network.state_dict()
    assert any(not torch.equal(states[2][k], states[4][k]) for k in returned)  # training did move the weights
    for name, value in returned.items():
        assert torch.equal(value, states[2][name]), name


def test_a_cancel_raised_from_the_progress_callback_stops_training():
    inputs, trajectories = tiny_regression()

    def cancel(report):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train_generator(default_config("gru", 9, 6), inputs, trajectories, TrainConfig(max_epochs=5), cancel)


@pytest.mark.parametrize("kind", RECURRENT_KINDS)
def test_checkpoint_round_trip_gives_identical_outputs(tmp_path, kind):
    inputs, trajectories = tiny_regression()
    generator, _ = train_generator(default_config(kind, 9, 6), inputs, trajectories, TrainConfig(max_epochs=2))
    save_generator(tmp_path / "m.pt", generator, generator_meta(kind=kind))
    payload = torch.load(tmp_path / "m.pt", weights_only=True)
    state = payload["state"]
    assert payload["kind"] == state["config"]["kind"] == kind
    assert state["shapes"] and state["normalisation"]["output_std"]
    loaded, meta = load_generator(tmp_path / "m.pt")
    assert meta == generator_meta(kind=kind)
    np.testing.assert_array_equal(loaded.generate(inputs), generator.generate(inputs))


def test_a_file_that_is_not_a_checkpoint_is_refused(tmp_path):
    torch.save({"format": "something-else"}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not a teachbench generator"):
        load_generator(tmp_path / "x.pt")


def test_many_to_many_rolls_out_from_its_own_predictions():
    inputs, trajectories = tiny_regression()
    generator, _ = train_generator(default_config("gru-m2m", 9, 6), inputs, trajectories, TrainConfig(max_epochs=2))
    x = torch.from_numpy(generator.normaliser.inputs(inputs))
    first = torch.from_numpy(generator.normaliser.first_step(inputs[:, -5:]))
    with torch.no_grad():
        free = generator.network(x, first)
        forced = generator.network(x, first, free)  # fed its own outputs, teacher forcing is the same rollout
    torch.testing.assert_close(free, forced, rtol=1e-4, atol=1e-5)


@settings(max_examples=25, deadline=None)
@given(
    layers=st.integers(1, 3),
    hidden=st.integers(1, 12),
    features=st.integers(1, 10),
    steps=st.integers(1, 8),
    rows=st.integers(1, 5),
    seed=st.integers(0, 2**16),
)
def test_the_few_rows_gru_is_the_networks_forward_pass(layers, hidden, features, steps, rows, seed):
    torch.manual_seed(seed)
    config = GeneratorConfig(input_size=features, steps=steps, hidden=hidden, layers=layers)
    network = build_network(config).eval()
    inputs = torch.randn(rows, features) * 2
    with torch.inference_mode():
        expected = network(inputs, torch.zeros(rows, 5)).numpy()
    np.testing.assert_allclose(FewRowsGRU.of(network)(inputs.numpy()), expected, atol=1e-5)


def test_a_predicts_few_rows_get_the_trajectories_a_large_batch_gets():
    generator = train_generator(default_config("gru", 9, 6), *tiny_regression(), TrainConfig(max_epochs=3))[0]
    inputs = np.random.default_rng(0).normal(size=(FEW_ROWS + 1, 9)).astype(np.float32)  # one past: torch's
    served, numpy_pass = [], generator.few_rows
    assert numpy_pass is not None
    generator.few_rows = lambda rows: served.append(len(rows)) or numpy_pass(rows)  # type: ignore[assignment]
    np.testing.assert_allclose(generator.generate(inputs[:1]), generator.generate(inputs)[:1], atol=1e-5)
    np.testing.assert_allclose(generator.generate(inputs[:FEW_ROWS]), generator.generate(inputs)[:FEW_ROWS], atol=1e-5)
    assert served == [1, FEW_ROWS]  # the numpy pass made the few rows, torch the 17
