"""The Chapter 3-4 baselines: SF-LAP, HILP, VC-SF (:mod:`thesislib.agents.sf`) and CQL,
offline TD3, GC-IQL (:mod:`thesislib.agents.offline`). Tiny networks on CPU."""

from __future__ import annotations

import dataclasses
import io
import math

import numpy as np
import pytest
import torch

from thesislib.agents import AgentConfigError, UnknownAgentError, losses, make
from thesislib.agents.offline import GCIQL
from thesislib.agents.sf import SF
from thesislib.data.dataset import OfflineDataset
from thesislib.presets import FBConfig, OfflineBaselineConfig

FB_TINY = FBConfig(d=4, forward_hidden=(16,), backward_hidden=(16,), preprocessor_hidden=(16,), preprocessor_out=16,
                   actor_hidden=(16,), hilp_hidden=(16, 16), batch_size=32)
OFF_TINY = OfflineBaselineConfig(critic_hidden=(16, 16), actor_hidden=(16, 16), batch_size=32)
TD3_FUJIMOTO = dataclasses.replace(OFF_TINY, td3_actor_delay=2, td3_target_actor=True)
CQL_LAGRANGE = dataclasses.replace(OFF_TINY, cql_lagrange=True)
SF_REFERENCE = dataclasses.replace(FB_TINY, sf_z_whiten=True, penalty_samples="reference")

NAMES = ("sf_lap", "vcsf", "hilp", "cql", "td3", "gciql")
OBS, ACT = 3, 2


def config_for(name: str):
    return FB_TINY if name in ("sf_lap", "vcsf", "hilp") else OFF_TINY


def random_batch(n: int, seed: int = 0, stacked: int | None = None) -> dict[str, np.ndarray]:
    """A reward-labelled batch with future observations (``stacked`` seeds first if given)."""
    rng = np.random.default_rng(seed)
    lead = (stacked, n) if stacked else (n,)
    obs = rng.normal(size=(*lead, OBS)).astype(np.float32)
    return dict(obs=obs, action=rng.uniform(-1, 1, (*lead, ACT)).astype(np.float32),
                next_obs=(obs + 0.1 * rng.normal(size=obs.shape)).astype(np.float32),
                future_obs=(obs + 0.3 * rng.normal(size=obs.shape)).astype(np.float32),
                discount=np.ones(lead, np.float32), reward=rng.normal(size=lead).astype(np.float32))


def per_seed_state(agent, k: int) -> dict[str, torch.Tensor]:
    """Seed k's slice of every network parameter/buffer and checkpointed tensor."""
    out = {}
    for name in agent._modules:
        for key, t in getattr(agent, name).state_dict().items():
            m = t.shape[0] // agent.S  # 1 per seed, 2 for twin heads (stacks 2k, 2k + 1)
            out[f"{name}.{key}"] = t[k * m:(k + 1) * m]
    for name in agent._tensors:
        t = getattr(agent, name)
        m = t.shape[0] // agent.S
        out[name] = t[k * m:(k + 1) * m].detach()
    return out


def task_for(agent, batch):
    return agent.infer_task(batch["obs"], batch["reward"]) if not isinstance(agent, GCIQL) \
        else agent.infer_task_from_goal(batch["obs"][..., 0, :] if batch["obs"].ndim == 3 else batch["obs"][0])


# ------------------------------------------------------------------ the pure functions
def test_baseline_losses_by_hand():
    r, gam = torch.tensor([1.0, -1.0]), torch.tensor([0.5, 0.0])
    assert torch.allclose(losses.clipped_double_q_target(r, gam, torch.tensor([2.0, 5.0]), torch.tensor([4.0, 1.0])),
                          torch.tensor([2.0, -1.0]))
    # weights from the advantage's sign: 0.7 * 1^2 and 0.3 * 2^2, mean = (0.7 + 1.2) / 2
    e = losses.expectile_loss_by_advantage(torch.tensor([1.0, -1.0]), torch.tensor([-1.0, 2.0]), 0.7)
    assert e.item() == pytest.approx(0.95)
    rew, mask = losses.goal_reward(torch.tensor([[0.0, 1.0], [1.0, 1.0]]), torch.tensor([[0.0, 1.0], [0.0, 1.0]]))
    assert rew.tolist() == [0.0, -1.0] and mask.tolist() == [0.0, 1.0]
    v = losses.hilbert_value(torch.tensor([[0.0, 0.0], [1.0, 1.0]]), torch.tensor([[3.0, 4.0], [1.0, 1.0]]))
    assert v.tolist() == pytest.approx([-5.0, -1e-3])
    x, mu, ls = torch.tensor([[0.3, -1.0]]), torch.tensor([[0.0, 0.5]]), torch.tensor([[0.0, math.log(2.0)]])
    ref = torch.distributions.Normal(mu, ls.exp()).log_prob(x).sum(-1)
    assert torch.allclose(losses.gaussian_log_prob(x, mu, ls), ref)
    u = torch.tensor([[0.4, -2.0]])
    direct = torch.distributions.Normal(mu, ls.exp()).log_prob(u).sum(-1) - torch.log(1 - torch.tanh(u) ** 2).sum(-1)
    assert torch.allclose(losses.tanh_gaussian_log_prob(u, mu, ls), direct, atol=1e-5)
    # SAC: mean(α log π - Q) = mean(0.5 * [-1, 1] - [2, 0]) = (-2.5 + 0.5) / 2
    assert losses.sac_actor_loss(torch.tensor([2.0, 0.0]), torch.tensor([-1.0, 1.0]), torch.tensor(0.5)).item() \
        == pytest.approx(-1.0)
    # temperature: -mean(log α (log π + H)) with log α = 0.1, log π = [-1, 3], H = -2 -> -0.1 * (-3 + 1) / 2
    t = losses.temperature_loss(torch.tensor(0.1), torch.tensor([-1.0, 3.0]), -2.0)
    assert t.item() == pytest.approx(0.1)
    # AWR: weights min(exp(A), 100) = [1, 100] for A = [0, 10]
    a = losses.awr_actor_loss(torch.tensor([0.0, 10.0]), torch.tensor([-2.0, -1.0]), 1.0, 100.0)
    assert a.item() == pytest.approx(-(1 * -2 + 100 * -1) / 2)


# ------------------------------------------------------------------ updates
MAIN_LOSSES = {"sf_lap": ("sf_loss", "lap_loss+orth_loss"), "vcsf": ("sf_loss", "lap_loss+orth_loss"),
               "hilp": ("hilp_value_loss",), "cql": ("critic_loss",), "td3": ("critic_loss",),
               "gciql": ("value_loss", "actor_loss")}


@pytest.mark.parametrize("name", NAMES)
def test_update_reduces_loss_on_a_fixed_batch(name):
    torch.manual_seed(0)
    agent = make(name, OBS, ACT, config_for(name), seeds=(0,), device="cpu")
    batch = random_batch(64)
    history = [agent.update(batch, step) for step in range(120)]
    assert all(math.isfinite(v) for h in history for v in h.values())
    for key in MAIN_LOSSES[name]:
        value = lambda h: sum(h[k] for k in key.split("+"))  # noqa: E731
        first = np.mean([value(h) for h in history[:10]])
        last = np.mean([value(h) for h in history[-10:]])
        assert last < first, (name, key, first, last)
    assert agent.tensors_on_device()


@pytest.mark.parametrize("name,config", [*((n, None) for n in NAMES), ("td3", TD3_FUJIMOTO), ("cql", CQL_LAGRANGE),
                                         ("vcsf", SF_REFERENCE), ("hilp", SF_REFERENCE)])
def test_stacked_seeds_equal_separate_runs(name, config):
    config = config or config_for(name)
    stacked = make(name, OBS, ACT, config, seeds=(0, 1))
    alone = [make(name, OBS, ACT, config, seeds=(k,)) for k in (0, 1)]
    batch = random_batch(32, stacked=2)
    for step in range(3):
        m = stacked.update(batch, step)
        ms = [a.update({k: v[i] for k, v in batch.items()}, step) for i, a in enumerate(alone)]
        for key in m:
            assert m[key] == pytest.approx(np.mean([x[key] for x in ms]), rel=1e-4, abs=1e-5), key
    for k, a in enumerate(alone):
        mine, theirs = per_seed_state(stacked, k), per_seed_state(a, 0)
        assert mine.keys() == theirs.keys()
        for key in mine:
            torch.testing.assert_close(mine[key], theirs[key], rtol=1e-4, atol=1e-5, msg=key)
        obs = batch["obs"][k]
        one = {key: v[k] for key, v in batch.items()}
        torch.testing.assert_close(stacked.act(batch["obs"], task_for(stacked, batch))[k],
                                   a.act(obs, task_for(a, one))[0], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_state_dict_round_trip(name):
    config = config_for(name)
    agent = make(name, OBS, ACT, config, seeds=(3, 4))
    batch = random_batch(32, seed=1)
    for step in range(2):
        agent.update(batch, step)
    buffer = io.BytesIO()
    torch.save(agent.state_dict(), buffer)
    buffer.seek(0)
    copy = make(name, OBS, ACT, config, seeds=(3, 4))
    copy.load_state_dict(torch.load(buffer, weights_only=True))
    for step in range(2, 4):
        assert agent.update(batch, step) == copy.update(batch, step)
    for k in range(2):
        a, b = per_seed_state(agent, k), per_seed_state(copy, k)
        assert all(torch.equal(a[key], b[key]) for key in a)
    with pytest.raises(AgentConfigError, match="seeds"):
        make(name, OBS, ACT, config, seeds=(0, 1)).load_state_dict(agent.state_dict())


# ------------------------------------------------------------------ successor features
@pytest.mark.parametrize("name", ("sf_lap", "hilp"))
def test_sf_task_inference_recovers_a_linear_reward(name):
    agent = make(name, OBS, ACT, FB_TINY, seeds=(0, 1))
    batch = random_batch(64)
    for step in range(5):  # move the features (and HILP's running mean) away from initialisation
        agent.update(batch, step)
    obs = torch.as_tensor(np.random.default_rng(2).normal(size=(256, OBS)), dtype=torch.float32)
    w = torch.tensor([[1.0, -2.0, 0.5, 3.0], [0.0, 1.0, 1.0, -1.0]])
    with torch.no_grad():
        phi = agent.features(obs.expand(2, -1, -1))  # 2 x 256 x d
    reward = (phi * w.unsqueeze(1)).sum(-1)  # a different linear reward per seed
    z = agent.infer_task(obs, reward)
    torch.testing.assert_close(z, 2.0 * torch.nn.functional.normalize(w, dim=-1), atol=1e-3, rtol=1e-3)
    zg = agent.infer_task_from_goal(obs[0])
    torch.testing.assert_close(zg, 2.0 * torch.nn.functional.normalize(phi[:, 0], dim=-1))
    assert agent.act(obs[:5], z).shape == (2, 5, ACT)
    assert agent.q_value(obs[:5], torch.zeros(5, ACT), z).shape == (2, 5)


def test_future_gamma_tells_the_engine_which_agents_need_future_observations():
    assert make("hilp", OBS, ACT, FB_TINY).future_gamma == pytest.approx(0.99)
    assert make("sf_lap", OBS, ACT, FB_TINY).future_gamma is None
    assert make("gciql", OBS, ACT, OFF_TINY).future_gamma == pytest.approx(0.99)
    assert make("cql", OBS, ACT, OFF_TINY).future_gamma is None
    assert make("td3", OBS, ACT, OFF_TINY).future_gamma is None


def test_vcsf_tunes_alpha_against_the_budget():
    high = make("vcsf", OBS, ACT, dataclasses.replace(FB_TINY, conservative_budget=-100.0, alpha_lr=1e-2))
    low = make("vcsf", OBS, ACT, dataclasses.replace(FB_TINY, conservative_budget=100.0, alpha_lr=1e-2))
    batch = random_batch(32)
    for step in range(5):
        mh, ml = high.update(batch, step), low.update(batch, step)
    assert mh["alpha"] > 1.0 > ml["alpha"]
    assert mh["penalty"] > 0


# ------------------------------------------------------------------ CQL vs TD3, GC-IQL
def test_cql_lowers_q_at_actions_absent_from_the_data_relative_to_td3():
    """Every dataset action lies in [0, 1]; after training, Q(s, -1) is lower for CQL.
    (CQL's α is 1 here instead of the thesis's 0.01, so 150 steps show the effect.)"""
    config = OfflineBaselineConfig(critic_hidden=(32, 32), actor_hidden=(32, 32), lr=1e-3, cql_alpha=1.0)
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (256, 2)).astype(np.float32)
    action = rng.uniform(0, 1, (256, 1)).astype(np.float32)
    batch = dict(obs=obs, action=action, next_obs=np.clip(obs + 0.1 * action, -1, 1),
                 reward=1 - np.abs(action[:, 0] - 0.5), discount=np.ones(256, np.float32))
    gap = {}
    for name in ("cql", "td3"):
        agent = make(name, 2, 1, config, seeds=(0,))
        for step in range(150):
            agent.update(batch, step)
        q_ood = agent.q_value(obs, -np.ones((256, 1), np.float32)).mean().item()
        gap[name] = q_ood - agent.q_value(obs, action).mean().item()
    assert gap["cql"] < gap["td3"] - 1.0, gap


def point_dataset(episodes: int = 40, T: int = 50, seed: int = 0) -> OfflineDataset:
    """A 1-D point s' = clip(s + 0.2 a, -1, 1) under uniform random actions."""
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(episodes):
        s = np.zeros((T + 1, 1), np.float32)
        a = np.zeros((T + 1, 1), np.float32)
        s[0], a[1:] = rng.uniform(-1, 1), rng.uniform(-1, 1, (T, 1))
        for t in range(1, T + 1):
            s[t] = np.clip(s[t - 1] + 0.2 * a[t], -1, 1)
        eps.append(dict(observation=s, action=a, physics=np.zeros((T + 1, 1)), discount=np.ones(T + 1, np.float32)))
    return OfflineDataset.from_episodes(eps)


def test_gciql_moves_towards_the_goal_on_a_point_task():
    data = point_dataset()
    config = OfflineBaselineConfig(critic_hidden=(32, 32), actor_hidden=(32, 32), lr=1e-3, discount=0.95)
    agent = make("gciql", 1, 1, config, seeds=(0,))
    rng = np.random.default_rng(1)
    for step in range(300):
        agent.update(data.sample(128, rng, future_gamma=agent.future_gamma), step)
    grid = np.linspace(-0.9, 0.9, 13, dtype=np.float32)
    right = total = 0
    for g in grid:
        starts = grid[np.abs(grid - g) > 0.3][:, None]
        a = agent.act(starts, agent.infer_task_from_goal(np.array([g])))[0, :, 0].numpy()
        right += int((np.sign(a) == np.sign(g - starts[:, 0])).sum())
        total += len(starts)
    assert right / total > 0.9
    # dense tasks: the goal is the labelled state with the highest reward
    obs = np.array([[0.1], [0.7], [-0.3]], np.float32)
    assert agent.infer_task(obs, np.array([0.0, 2.0, 1.0])).tolist() == [[pytest.approx(0.7)]]


def test_single_task_agents_return_their_task_id_and_ignore_the_task():
    agent = make("td3", OBS, ACT, OFF_TINY, seeds=(0, 1))
    agent.task_id = 3
    obs = random_batch(8)["obs"]
    assert agent.infer_task(obs, np.zeros(8)).tolist() == [[3.0], [3.0]]
    assert agent.infer_task_from_goal(obs[0]).shape == (2, 1)
    assert torch.equal(agent.act(obs, None), agent.act(obs, agent.infer_task(obs, np.zeros(8))))
    cql = make("cql", OBS, ACT, OFF_TINY)
    a = cql.act(obs, None, eval=False)
    assert a.shape == (1, 8, ACT) and a.abs().max() <= 1


# ------------------------------------------------------------------ errors
def test_unknown_options_and_missing_fields_raise_clear_errors():
    with pytest.raises(UnknownAgentError, match="hilp"):
        make("hlip", OBS, ACT, FB_TINY)
    with pytest.raises(AgentConfigError, match="features"):
        SF(OBS, ACT, FB_TINY, features="contrastive")
    with pytest.raises(AgentConfigError, match="measure-conservative"):
        SF(OBS, ACT, FB_TINY, conservative="measure")
    with pytest.raises(AgentConfigError, match="FBConfig"):
        make("sf_lap", OBS, ACT, OFF_TINY)
    with pytest.raises(AgentConfigError, match="gciql_goal_probs"):
        make("gciql", OBS, ACT, dataclasses.replace(OFF_TINY, gciql_goal_probs=(0.5, 0.5, 0.5)))
    with pytest.raises(AgentConfigError, match="td3_actor_delay"):
        make("td3", OBS, ACT, dataclasses.replace(OFF_TINY, td3_actor_delay=0))
    batch = random_batch(8)
    no_reward = {k: v for k, v in batch.items() if k != "reward"}
    no_future = {k: v for k, v in batch.items() if k != "future_obs"}
    for name in ("cql", "td3"):
        with pytest.raises(AgentConfigError, match="reward"):
            make(name, OBS, ACT, OFF_TINY).update(no_reward, 0)
    with pytest.raises(AgentConfigError, match="future_obs"):
        make("hilp", OBS, ACT, FB_TINY).update(no_future, 0)
    with pytest.raises(AgentConfigError, match="future_obs"):
        make("gciql", OBS, ACT, OFF_TINY).update(no_future, 0)
    with pytest.raises(AgentConfigError, match="last dimension"):
        make("sf_lap", OBS + 1, ACT, FB_TINY).update(batch, 0)
    with pytest.raises(AgentConfigError, match="goal"):
        make("gciql", OBS, ACT, OFF_TINY).act(batch["obs"], np.zeros(OBS + 1))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU")
@pytest.mark.parametrize("name", NAMES)
def test_baselines_run_on_cuda(name):
    agent = make(name, OBS, ACT, config_for(name), seeds=(0, 1), device="cuda")
    assert agent.tensors_on_device()
    batch = random_batch(32)
    agent.update(batch, 0)
    assert agent.act(batch["obs"], task_for(agent, batch)).device.type == "cuda"
