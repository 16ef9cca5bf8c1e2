import gymnasium as gym
import numpy as np
import pytest

from thesislib.data import DatasetError
from thesislib.data import d4rl


def test_normalised_score_constants():
    assert d4rl.normalised_score("walker2d", 1.629) == pytest.approx(0)
    assert d4rl.normalised_score("walker2d", 4592.3) == pytest.approx(100)
    assert d4rl.normalised_score("halfcheetah", [-280.18, 12135.0]).tolist() == pytest.approx([0, 100])
    with pytest.raises(ValueError, match="unknown D4RL environment"):
        d4rl.normalised_score("hopper", 1.0)
    with pytest.raises(ValueError, match="kind"):
        d4rl.dataset_id("walker2d", "expert-replay")


def test_minari_round_trip(tmp_path, monkeypatch):
    """Write a small Minari dataset of real Walker2d-v5 episodes with Minari's own writer
    (episode buffers; DataCollector itself needs jax), then read it back."""
    minari = pytest.importorskip("minari")
    from minari.data_collector.episode_buffer import EpisodeBuffer

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    env = gym.make("Walker2d-v5")
    env.action_space.seed(0)
    buffers, steps = [], 0
    for ep in range(3):
        obs, _ = env.reset(seed=ep)
        O, A, R, TE, TR = [obs], [], [], [], []
        for t in range(200):
            a = env.action_space.sample()
            obs, r, term, trunc, _ = env.step(a)
            O.append(obs), A.append(a), R.append(r), TE.append(term), TR.append(trunc or t == 199)
            if term:
                break
        steps += len(R)
        buffers.append(EpisodeBuffer(id=ep, seed=ep, observations=np.array(O), actions=np.array(A),
                                     rewards=R, terminations=TE, truncations=TR, infos={}))
    minari.create_dataset_from_buffers("mujoco/walker2d/medium-v0", buffers, env=env, algorithm_name="test")
    data = d4rl.load_minari("walker2d", "medium")
    assert data.num_episodes == 3 and data.obs_dim == 17 and data.action_dim == 6
    assert len(data) == steps
    np.testing.assert_allclose(data.reward[data.transitions], np.concatenate([b.rewards for b in buffers]), rtol=1e-6)
    b = data.sample(64, np.random.default_rng(0))
    assert b.obs.shape == (64, 17) and np.all(np.isfinite(b.reward))
    np.testing.assert_allclose(data.action[data.transitions], np.concatenate([b.actions for b in buffers]), rtol=1e-6)
    with pytest.raises(DatasetError, match="not in the local store"):
        d4rl.load_minari("halfcheetah", "medium-expert")


@pytest.mark.parametrize("kind", d4rl.KINDS)
def test_generator_makes_each_kind(kind):
    """Tiny sizes: the code path of the SAC-based generator, not a medium-level policy."""
    data = d4rl.generate("halfcheetah", kind, medium_train_steps=300, expert_train_steps=400,
                         transitions=500, seed=0)
    assert data.obs_dim == 17 and data.action_dim == 6
    expected = 300 if kind == "medium-replay" else 500
    assert len(data) == expected
    assert np.all(np.isfinite(data.reward[data.transitions]))
    b = data.sample(32, np.random.default_rng(0))
    # consecutive rows of an episode are (s, s') pairs of the simulator
    assert b.obs.shape == b.next_obs.shape == (32, 17)
