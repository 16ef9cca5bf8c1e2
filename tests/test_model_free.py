"""SAC, PPO and the Oracle (stable-baselines3) on a toy one-zone building with the
Chapter 5 interface: the daily update schedule of the zero-shot setting, and that
pre-training (the Oracle) learns to keep the zone comfortable."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from thesislib.agents import model_free as MF  # noqa: E402
from thesislib.envs.buildings.reward import temperature_term  # noqa: E402
from thesislib.presets import PPOConfig, SACConfig  # noqa: E402

DAY = 144


class ToyZone:
    """T' = 0.7 T + 0.3 setpoint, setpoint in [14, 30] C; cold outside pulls T down."""

    obs_dim, action_dim = 2, 1

    def __init__(self, days=1):
        self.steps = days * DAY

    def reset(self):
        self.t, self.T = 0, 15.0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.T, np.sin(2 * np.pi * self.t / DAY)], np.float32)

    def step(self, action):
        sp = 14 + (float(np.clip(action[0], -1, 1)) + 1) * 8
        self.T = 0.7 * self.T + 0.3 * sp - 0.5
        self.t += 1
        energy = max(sp - 14, 0) / 10
        r = -0.001 * energy * 500 + float(temperature_term(np.array([self.T])))
        info = {"zone_temperatures": np.array([self.T]), "energy_kwh": energy, "emissions_g": energy * 500}
        return self._obs(), r, False, self.t >= self.steps, info

    def close(self):
        pass


def test_gym_env_stacks_history_and_logs_unscaled_rewards():
    log = []
    env = MF.gym_env(ToyZone(), history=2, reward_scale=2.0, log=log)
    obs, _ = env.reset()
    assert obs.shape == (6,) and np.allclose(obs[:2], obs[2:4]), "the first observation fills the history"
    obs2, r, *_ = env.step(np.array([1.0]))
    assert np.allclose(obs2[2:4], obs[:2]) and r == pytest.approx(2 * log[0]["reward"])


def test_ppo_updates_once_a_day_and_sac_does_epochs_over_its_buffer():
    ppo_cfg = PPOConfig(epochs=3, layers=2, width=16)
    log, latency = MF.run_online("ppo", ToyZone(days=3), steps=3 * DAY, steps_per_day=DAY, seed=0,
                                 ppo=ppo_cfg, sac=SACConfig())
    assert len(log) == 3 * DAY and latency > 0
    sac_cfg = SACConfig(epochs=2, batch_size=100, width=16)
    env = MF.gym_env(ToyZone(days=2), history=2)
    model = MF.make_sac(env, sac_cfg, seed=0, steps_per_day=DAY, buffer_size=2 * DAY)
    model.learn(total_timesteps=2 * DAY, callback=MF._daily_sac_updates(sac_cfg.epochs, sac_cfg.batch_size))
    # day 1: 2 epochs x ceil(144 / 100) = 4 steps; day 2: 2 x ceil(288 / 100) = 6
    assert model._n_updates == 4 + 6
    with pytest.raises(ValueError, match="unknown model-free agent"):
        MF.run_online("a2c", ToyZone(), steps=DAY, steps_per_day=DAY, seed=0, ppo=ppo_cfg, sac=sac_cfg)


def test_pretrained_oracle_keeps_the_zone_comfortable():
    cfg = SACConfig(batch_size=64, lr=3e-3, discount=0.9, width=64, reward_scale=1.0)
    log, latency, curve = MF.run_oracle(ToyZone(), steps=DAY, periods=12, seed=0, sac=cfg)
    T = np.array([i["zone_temperatures"][0] for i in log])
    assert len(log) == DAY and latency > 0
    # the pre-training curve: one whole-pass reward per pass, and the learner improves on its first pass
    assert len(curve) == 12 and np.mean(curve[-3:]) > curve[0], curve
    # from 15 C (and a pull of -0.5 C per step) the frozen policy holds the zone in [19, 24]
    assert np.mean((T[20:] >= 19) & (T[20:] <= 24)) > 0.9, T[::12]


def test_oracle_pretraining_resumes_after_a_kill_to_the_same_numbers(tmp_path, monkeypatch):
    """Killed after its first pass, the Oracle resumes from the checkpoint (networks,
    optimisers, replay buffer, counters, generators) and deploys exactly the policy of an
    uninterrupted pre-training."""
    from fixtures.killed import killed_after_first_checkpoint
    from thesislib.results import RunContext

    cfg = SACConfig(batch_size=32, lr=3e-3, discount=0.9, width=32, reward_scale=1.0)
    whole_ctx = RunContext(tmp_path / "whole", "oracle", "a")
    (tmp_path / "whole").mkdir()
    whole, _, whole_curve = MF.run_oracle(ToyZone(), steps=DAY, periods=2, seed=0, sac=cfg, ctx=whole_ctx)
    ctx = killed_after_first_checkpoint(tmp_path / "killed", lambda c: MF.run_oracle(
        ToyZone(), steps=DAY, periods=2, seed=0, sac=cfg, ctx=c), monkeypatch)
    assert ctx.resume()[1] == DAY and ctx.resume()[0]["periods"] == 1
    resumed, _, resumed_curve = MF.run_oracle(ToyZone(), steps=DAY, periods=2, seed=0, sac=cfg, ctx=ctx)
    assert [i["reward"] for i in resumed] == [i["reward"] for i in whole]
    assert resumed_curve == whole_curve and len(whole_curve) == 2  # the killed pass's reward came back
    state, _ = ctx.resume()  # the last pass writes no checkpoint: the run ends after it
    fresh = MF.make_sac(MF.gym_env(ToyZone(), history=cfg.history), cfg, seed=0, steps_per_day=DAY,
                        buffer_size=2 * DAY, daily=False)
    assert MF.load_sac_state(fresh, state) == 1 and fresh.num_timesteps == DAY and fresh.replay_buffer.pos == DAY
    state["last_obs"] = state["last_obs"] + 1.0
    with pytest.raises(RuntimeError, match="does not start where the checkpoint says"):
        MF.load_sac_state(fresh, state)
