"""Chapter 3-4 settings that follow the thesis (or, where it is silent or its text and code
disagree, the code that produced its numbers): quadruped's five evaluated tasks, the
conservative penalty's 12 action samples of Appendix G, and CQL's soft backup, initial
temperature and target rate (the reference's agents/cql)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from thesislib.agents import losses, make
from thesislib.agents.fb import action_samples
from thesislib.envs import registry
from thesislib.presets import PRESET_NAMES, FBConfig, OfflineBaselineConfig, get_preset
from thesislib.training import domain_tasks

FB_TINY = FBConfig(d=4, forward_hidden=(16,), backward_hidden=(16,), preprocessor_hidden=(16,), preprocessor_out=16,
                   actor_hidden=(16,), batch_size=32)
OFF_TINY = OfflineBaselineConfig(critic_hidden=(16, 16), actor_hidden=(16, 16), batch_size=32)
OBS, ACT, N = 3, 2, 32


def batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    return dict(obs=torch.randn(1, N, OBS, generator=g), action=torch.rand(1, N, ACT, generator=g) * 2 - 1,
                next_obs=torch.randn(1, N, OBS, generator=g), discount=torch.ones(1, N),
                reward=torch.rand(1, N, generator=g))


def test_quadruped_is_scored_on_the_thesis_five_tasks():
    assert domain_tasks("quadruped") == tuple(f"quadruped_{t}" for t in ("stand", "roll", "roll_fast", "jump",
                                                                           "escape"))
    assert {"walk", "run"} <= set(registry()["quadruped"])  # still tasks of the registry
    assert len(domain_tasks("walker")) == 4 and len(domain_tasks("point_mass_maze")) == 4
    # 17 tasks across the four ExORL domains of Chapter 3
    assert sum(len(domain_tasks(d)) for d in ("walker", "quadruped", "point_mass_maze", "jaco")) == 17


def test_penalty_uses_appendix_g_twelve_samples_by_default_and_where_each_is_scored(monkeypatch):
    assert FB_TINY.penalty_samples == "reference" and FB_TINY.ood_action_samples == 2
    for name in PRESET_NAMES:
        p = get_preset(name)
        assert (p.conservative.fb or p.fb).penalty_samples == "reference", name
    agent = make("vcfb", OBS, ACT, FB_TINY)
    b = batch()
    z = agent.sample_z(b["obs"])
    states, actions = action_samples(agent, b["obs"], b["next_obs"], z)
    assert actions.shape[1] == 10  # 6 uniform + 2 pi(s) + 2 pi(s'); the 2 data copies join in the penalty
    assert torch.equal(states[:, :8], b["obs"].unsqueeze(1).expand(1, 8, N, OBS))
    assert torch.equal(states[:, 8:], b["next_obs"].unsqueeze(1).expand(1, 2, N, OBS))  # scored at s'
    assert actions[:, :6].abs().max() <= 1
    seen = {}
    real = losses.conservative_penalty

    def spy(q_samples, q_data):
        seen["K"] = q_samples.shape[-2]
        return real(q_samples, q_data)

    monkeypatch.setattr(losses, "conservative_penalty", spy)
    agent.update(b)
    assert seen["K"] == 12  # the logsumexp runs over 12 samples per state
    thesis = make("vcfb", OBS, ACT, dataclasses.replace(FB_TINY, penalty_samples="thesis", ood_action_samples=3))
    thesis.update(b)
    assert seen["K"] == 9  # the equation's option: 3 + 3 + 3, all at s


def _cql_td(cfg, seed=0):
    agent = make("cql", OBS, ACT, cfg)
    return agent, agent.update(batch(seed))


def test_cql_starts_at_temperature_0_1_and_moves_its_target_at_0_005():
    assert OFF_TINY.cql_init_temperature == 0.1 and OFF_TINY.cql_polyak == 0.005 and not OFF_TINY.cql_lagrange
    agent = make("cql", OBS, ACT, OFF_TINY)
    assert agent.log_temperature.exp().tolist() == pytest.approx([0.1])
    before = [p.detach().clone() for p in agent.critic_target.parameters()]
    online_before = [p.detach().clone() for p in agent.critic.parameters()]
    agent.update(batch())
    for t0, o0, t1, o1 in zip(before, online_before, agent.critic_target.parameters(), agent.critic.parameters()):
        # target <- (1 - 0.005) target + 0.005 online (online after its step)
        torch.testing.assert_close(t1.detach(), t0 + 0.005 * (o1.detach() - t0), atol=1e-7, rtol=0)
    with pytest.raises(ValueError, match="cql_init_temperature must be positive"):
        make("cql", OBS, ACT, dataclasses.replace(OFF_TINY, cql_init_temperature=0.0))


def test_cql_backup_carries_the_entropy_term():
    plain = dataclasses.replace(OFF_TINY, cql_entropy_backup=False)
    soft = OFF_TINY
    cold = dataclasses.replace(OFF_TINY, cql_init_temperature=1e-9)
    hot = dataclasses.replace(OFF_TINY, cql_init_temperature=10.0)
    _, m_plain = _cql_td(plain)
    _, m_cold = _cql_td(cold)
    _, m_soft = _cql_td(soft)
    _, m_hot = _cql_td(hot)
    # at a vanishing temperature the soft backup is the plain one; it differs, and more so when hot
    assert m_cold["td_loss"] == pytest.approx(m_plain["td_loss"], rel=1e-5)
    assert m_soft["td_loss"] != pytest.approx(m_plain["td_loss"], rel=1e-4)
    assert abs(m_hot["td_loss"] - m_plain["td_loss"]) > abs(m_soft["td_loss"] - m_plain["td_loss"])
    # the same TD loss as the target written out: r + γ (min Q' - T log π) at the agent's draws
    agent = make("cql", OBS, ACT, hot)
    g = agent.generators[0].get_state()
    b = agent._batch(batch())
    eps = agent.randn(2 + 2 * OFF_TINY.cql_action_samples, N, ACT)
    agent.generators[0].set_state(g)
    with torch.no_grad():
        a2, logp = agent.policy(b["next_obs"], eps[:, 0])
        tq = agent.q(b["next_obs"], a2, target=True)
        target = b["reward"] + b["gamma"] * (tq.min(1).values - 10.0 * logp)
        q = agent.q(b["obs"], b["action"])
        td = ((q - target.unsqueeze(1)) ** 2).mean(-1).sum(1)
    assert agent.update(batch())["td_loss"] == pytest.approx(float(td.mean()), rel=1e-5)


def test_actor_gradients_are_clamped_like_f_and_b():
    cfg = dataclasses.replace(FB_TINY, grad_clip=1e-4, engine="eager")
    agent = make("fb", OBS, ACT, cfg)
    agent.update(batch())
    grads = torch.cat([p.grad.flatten() for p in agent.actor.parameters()])
    assert grads.abs().max() <= 1e-4 + 1e-12
    assert (grads.abs() >= 1e-4 - 1e-12).any()  # some were clamped (at 1e-4 most are)


def test_actor_step_reads_f_whole_after_its_update():
    """The actor's Q comes from F's current (s, z) embedding, not one kept from before F's step."""
    agent = make("fb", OBS, ACT, dataclasses.replace(FB_TINY, engine="eager"))
    b = batch()
    r = agent.draw(N)
    _, (context, _) = agent.fb_objective(agent.nets, b["obs"], b["action"], b["next_obs"], b["discount"], None, r,
                                         None)
    before = agent.actor_objective(agent.nets, context, r["noise"]).detach().clone()
    with torch.no_grad():
        for p in agent.F.sz.parameters():
            p.mul_(1.5)
    after = agent.actor_objective(agent.nets, context, r["noise"]).detach()
    assert not torch.allclose(before, after)


def test_laplacian_smoothness_averages_over_features_as_the_reference():
    phi, nxt = torch.zeros(1, 2, 4), torch.ones(1, 2, 4) * 2  # every squared difference 4
    assert losses.laplacian_loss(phi, nxt).item() == pytest.approx(4.0)  # mean over d (reference)
    assert losses.laplacian_loss(phi, nxt, "sum").item() == pytest.approx(16.0)  # the norm, d = 4
    assert FB_TINY.laplacian_reduction == "mean"
    with pytest.raises(ValueError, match="reduction must be"):
        losses.laplacian_loss(phi, nxt, "max")
