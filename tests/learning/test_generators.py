import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from server.learning.checkpoint import TORCH_GENERATOR_FORMAT, load_generator, save_generator
from server.learning.generators import FEW_ROWS, RECURRENT_KINDS, FewRowsGRU, GeneratorConfig, default_config
from server.learning.networks import training as train
from server.learning.networks.recurrent import build_network
from server.learning.networks.training import train_generator
from server.learning.training import TrainConfig
from tests.learning.factories import generator_meta, tiny_regression


@pytest.mark.trains  # 150 epochs: seconds each, so not in make test-fast (the other tests here take two or three)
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
    save_generator(tmp_path / "m.npz", generator, generator_meta(kind=kind))
    with np.load(tmp_path / "m.npz", allow_pickle=False) as stored:  # arrays and JSON: nothing in it runs
        header = json.loads(str(stored["header"]))
    state = header["state"]
    assert header["kind"] == state["config"]["kind"] == kind
    assert state["shapes"] and state["normalisation"]["output_std"]
    loaded, meta = load_generator(tmp_path / "m.npz")
    assert meta == generator_meta(kind=kind)
    np.testing.assert_array_equal(loaded.generate(inputs), generator.generate(inputs))
    for name, weights in generator.network.state_dict().items():
        assert torch.equal(loaded.network.state_dict()[name], weights), name


def test_a_generator_file_of_the_torch_format_still_loads(tmp_path):
    """Files written before the format left torch (``torch.save`` of tensors) load as they were."""
    inputs, trajectories = tiny_regression()
    generator, _ = train_generator(default_config("gru", 9, 6), inputs, trajectories, TrainConfig(max_epochs=2))
    state = generator.state() | {"state_dict": {k: torch.from_numpy(v) for k, v in generator.weights.items()}}
    payload = {"format": TORCH_GENERATOR_FORMAT, "kind": "gru", "state": state, "meta": generator_meta().model_dump()}
    torch.save(payload, tmp_path / "old.pt")
    loaded, meta = load_generator(tmp_path / "old.pt")
    assert meta == generator_meta()
    np.testing.assert_array_equal(loaded.generate(inputs), generator.generate(inputs))


@pytest.mark.parametrize(
    "content",
    [b"", b"not a zip", None],  # None: a torch file of another format
)
def test_a_file_that_is_not_a_checkpoint_is_refused(tmp_path, content):
    if content is None:
        torch.save({"format": "something-else"}, tmp_path / "x.pt")
    else:
        (tmp_path / "x.pt").write_bytes(content)
    with pytest.raises(ValueError, match="not a teachbench generator"):
        load_generator(tmp_path / "x.pt")


def test_a_generator_file_whose_header_is_not_ours_is_refused(tmp_path):
    np.savez(tmp_path / "x.npz", header=np.array(json.dumps({"format": "something-else"})))
    with pytest.raises(ValueError, match="not a teachbench generator"):
        load_generator(tmp_path / "x.npz")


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
    weights = {k: v.numpy() for k, v in network.state_dict().items()}
    np.testing.assert_allclose(FewRowsGRU.of(weights, config)(inputs.numpy()), expected, atol=1e-5)


def test_a_predicts_few_rows_get_the_trajectories_a_large_batch_gets():
    generator = train_generator(default_config("gru", 9, 6), *tiny_regression(), TrainConfig(max_epochs=3))[0]
    inputs = np.random.default_rng(0).normal(size=(FEW_ROWS + 1, 9)).astype(np.float32)  # one past: torch's
    served, numpy_pass = [], generator.few_rows
    assert numpy_pass is not None
    generator.few_rows = lambda rows: served.append(len(rows)) or numpy_pass(rows)  # type: ignore[assignment]
    np.testing.assert_allclose(generator.generate(inputs[:1]), generator.generate(inputs)[:1], atol=1e-5)
    np.testing.assert_allclose(generator.generate(inputs[:FEW_ROWS]), generator.generate(inputs)[:FEW_ROWS], atol=1e-5)
    assert served == [1, FEW_ROWS]  # the numpy pass made the few rows, torch the 17
