"""Batches drawn on tensors (thesislib.data.batches): what they hold, per-seed streams,
resuming, and the numpy sampler kept beside them."""

import numpy as np
import pytest
import torch

from thesislib.data.batches import TensorBatches, seed_generator
from thesislib.data.dataset import OfflineDataset
from thesislib.data.sequences import windows


def _indexed(episodes=(5, 9, 3, 12), reward=True) -> OfflineDataset:
    """Episodes of the given lengths; observation column 0 is the row number and action
    column 0 is 1000 + the row number, so every field says which row it came from."""
    rows = sum(episodes)
    obs = np.stack([np.arange(rows), -np.arange(rows)], 1).astype(np.float32)
    act = (1000 + np.arange(rows, dtype=np.float32))[:, None]
    starts = np.cumsum([0, *episodes[:-1]])
    disc = np.ones(rows, np.float32)
    disc[np.cumsum(episodes) - 1] = 0.0  # each episode's last transition is terminal
    return OfflineDataset(observation=obs, action=act, physics=np.zeros((rows, 1)), discount=disc,
                          episode_start=starts, reward=np.arange(rows, dtype=np.float32) * 0.5 if reward else None,
                          name="indexed")


def test_a_flat_batch_is_the_datasets_transitions_with_a_future_in_the_same_episode():
    data = _indexed()
    b = TensorBatches(data, (0, 1, 2), future_gamma=0.7).sample(400)
    assert b["obs"].shape == (3, 400, 2) and b["action"].shape == (3, 400, 1) and b["discount"].shape == (3, 400)
    r = b["next_obs"][..., 0].long()
    assert set(r.unique().tolist()) <= set(data.transitions.tolist())
    assert set(r.unique().tolist()) == set(data.transitions.tolist()), "every transition is drawn"
    torch.testing.assert_close(b["obs"][..., 0], (r - 1).float())
    torch.testing.assert_close(b["action"][..., 0], 1000 + r.float())
    torch.testing.assert_close(b["reward"], 0.5 * r.float())
    torch.testing.assert_close(b["discount"], torch.as_tensor(data.discount)[r])
    f = b["future_obs"][..., 0].long()
    last = torch.as_tensor(data._episode_end[data._row_episode] - 1)[r]
    assert bool(((f >= r) & (f <= last)).all()), "the future observation lies ahead, in the same episode"
    assert b["future_obs"].dtype == torch.float32 and "reward" not in TensorBatches(
        _indexed(reward=False), (0,)).sample(4)


def test_future_offsets_are_geometric():
    """Long episodes: the offset k = future - r + 1 has the geometric mean 1 / (1 - gamma)."""
    data = _indexed(episodes=(4000,), reward=False)
    b = TensorBatches(data, (0,), future_gamma=0.9).sample(20_000)
    r = b["next_obs"][0, :, 0]
    k = (b["future_obs"][0, :, 0] - r + 1)[r < 3000]  # far from the end: no truncation
    assert k.min() >= 1
    assert abs(float(k.mean()) - 10.0) < 0.3


@pytest.mark.parametrize("length", [2, 5])
def test_windows_are_the_numpy_windows_of_the_same_rows(length):
    data = _indexed()
    rng = np.random.default_rng(0)
    view = rng.standard_normal(data.observation.shape).astype(np.float32)
    back = rng.standard_normal(data.observation.shape).astype(np.float32)
    tb = TensorBatches(data, (3, 4), window=length, observation=view, backward_observation=back)
    b = tb.sample(64)
    r = b["action"][..., 0].long() - 1000  # the transition row
    for s in range(2):
        ref = windows(data, r[s].numpy(), length, observation=view, backward_observation=back)
        for key in ("seq_obs", "seq_action", "seq_prev_action", "seq_mask", "seq_obs_backward"):
            np.testing.assert_array_equal(b[key][s].numpy(), ref[key], err_msg=key)
        np.testing.assert_array_equal(b["obs"][s].numpy(), ref["seq_obs"][:, -2])
        np.testing.assert_array_equal(b["next_obs"][s].numpy(), view[r[s].numpy()])
        np.testing.assert_array_equal(b["reward"][s].numpy(), data.reward[r[s].numpy()])
    assert b["seq_mask"][..., -2:].all(), "t and t + 1 are always in the data"
    assert length == 2 or not b["seq_mask"].all(), "windows reaching before an episode's start are padded"


def test_seed_k_of_a_stack_draws_what_a_run_of_seed_k_alone_draws():
    data = _indexed()
    stacked = TensorBatches(data, (0, 7, 3), future_gamma=0.8)
    alone = TensorBatches(data, (7,), future_gamma=0.8)
    for _ in range(3):
        b, a = stacked.sample(16), alone.sample(16)
        for key in b:
            torch.testing.assert_close(b[key][1], a[key][0], rtol=0, atol=0)
    other = TensorBatches(data, (8,), future_gamma=0.8).sample(16)
    assert not torch.equal(other["next_obs"], TensorBatches(data, (7,), future_gamma=0.8).sample(16)["next_obs"])


def test_the_generator_states_resume_the_same_draws_and_reject_a_numpy_checkpoint():
    data = _indexed()
    a = TensorBatches(data, (0, 1), window=3)
    a.sample(8)
    saved = [s.clone() for s in a.state()]
    want = a.sample(8)
    b = TensorBatches(data, (0, 1), window=3)
    b.load_state(saved)
    got = b.sample(8)
    for key in want:
        torch.testing.assert_close(got[key], want[key], rtol=0, atol=0)
    with pytest.raises(ValueError, match="sampler='numpy'"):
        b.load_state([np.random.default_rng(0).bit_generator.state] * 2)
    with pytest.raises(ValueError, match="at least 2 steps"):
        TensorBatches(data, (0,), window=1)
    with pytest.raises(ValueError, match="rows"):
        TensorBatches(data, (0,), window=2, observation=np.zeros((3, 2)))
    assert seed_generator(5).initial_seed() == seed_generator(5).initial_seed() != seed_generator(6).initial_seed()


def test_train_samples_on_tensors_by_default_and_keeps_the_numpy_stream_on_request():
    from thesislib.agents import make
    from thesislib.presets import FBConfig
    from thesislib.training import train

    cfg = FBConfig(d=4, forward_hidden=(8,), backward_hidden=(8,), preprocessor_hidden=(8,), preprocessor_out=8,
                   actor_hidden=(8,), batch_size=8)
    data = _indexed(episodes=(30, 30))

    def run(sampler):
        torch.manual_seed(0)
        agent = make("fb", 2, 1, cfg, seeds=(0,))
        seen = []
        orig = agent.update_tensors

        def spy(batch, step):
            seen.append(type(batch["obs"]))
            return orig(batch, step)

        agent.update_tensors = spy
        train(agent, data, steps=3, batch_size=8, sampler=sampler)
        return seen, agent.state_dict()["modules"]

    seen_t, w_t = run("torch")
    seen_n, w_n = run("numpy")
    assert seen_t == [torch.Tensor] * 3 and seen_n == [np.ndarray] * 3
    first = next(iter(w_t.values()))
    assert any(not torch.equal(v, next(iter(w_n.values()))[k]) for k, v in first.items()), \
        "the two streams train on different batches"
    with pytest.raises(ValueError, match="sampler must be one of"):
        train(make("fb", 2, 1, cfg, seeds=(0,)), data, steps=1, batch_size=8, sampler="jax")
