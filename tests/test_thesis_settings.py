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


# ------------------------------------------------------------------------------ HILP on walker
def test_sf_vector_loss_fits_psi_to_phi_plus_the_lower_target_head():
    """ψ_k ≈ φ(s') + γ ψ'_j with j the target head of smaller ψ'^T z; mean over n and d, sum over k."""
    g = torch.Generator().manual_seed(0)
    S, n, d = 1, 5, 3
    next_P, z = torch.randn(S, 2, n, d, generator=g), torch.randn(S, n, d, generator=g)
    phi_next, gamma = torch.randn(S, n, d, generator=g), torch.full((S, n), 0.9)
    q = (next_P * z.unsqueeze(1)).sum(-1)
    lower = torch.where((q[:, 0] < q[:, 1]).unsqueeze(-1), next_P[:, 0], next_P[:, 1])
    target = phi_next + 0.9 * lower
    assert losses.sf_vector_loss(target.unsqueeze(1).expand(S, 2, n, d).clone(), next_P, z, phi_next,
                                 gamma).item() == pytest.approx(0.0, abs=1e-12)
    P = torch.zeros(S, 2, n, d, requires_grad=True)
    loss = losses.sf_vector_loss(P, next_P, z, phi_next, gamma)
    assert loss.item() == pytest.approx(2 * (target ** 2).mean().item(), rel=1e-6)
    loss.backward()
    assert torch.allclose(P.grad[:, 0], -2 * target / (n * d))  # no gradient into the target heads


def test_hilp_takes_the_reference_settings_on_walker_and_cheetah():
    from thesislib.agents import for_domain

    cfg = get_preset("full").fb
    for domain in ("walker", "cheetah"):
        c = for_domain(cfg, domain)
        assert (c.hilp_discount, c.hilp_sf_loss) == (0.96, "vector")
    for domain in ("quadruped", "point_mass_maze", "jaco"):
        c = for_domain(cfg, domain)
        assert (c.hilp_discount, c.hilp_sf_loss) == (0.98, "scalar")
    tiny = dataclasses.replace(FB_TINY, hilp_hidden=(16, 16))
    b = dict(batch(), future_obs=torch.randn(1, N, OBS))
    out = {}
    for loss in ("scalar", "vector"):
        agent = make("hilp", OBS, ACT, dataclasses.replace(tiny, hilp_sf_loss=loss))
        out[loss] = agent.update(b, 0)["sf_loss"]
    assert out["scalar"] != pytest.approx(out["vector"])  # the same start, another loss
    with pytest.raises(Exception, match="hilp_sf_loss must be 'scalar' or 'vector'"):
        make("hilp", OBS, ACT, dataclasses.replace(tiny, hilp_sf_loss="matrix"))


# ------------------------------------------------------------------------------ SF on the maze
@pytest.mark.parametrize("name", ["sf_lap", "hilp"])
def test_sf_goal_z_is_recomputed_from_the_state_at_every_step(name):
    """The reference's goal reaching: z = √d normalise(φ(g) − φ(s)), one per observation."""
    from thesislib.evaluation import EnvBatch, GoalDirection, TaskLabels, rollout_returns

    cfg = dataclasses.replace(FB_TINY, hilp_hidden=(16, 16))
    agent = make(name, 4, 2, cfg, seeds=(0, 1))
    goal = np.array([0.15, 0.15, 0.0, 0.0], np.float32)
    z_of = TaskLabels(goal=goal).infer(agent)
    assert isinstance(z_of, GoalDirection)
    obs = torch.randn(2, 3, 4)
    z = z_of(obs)
    phi_g, phi_s = agent.features(agent.goal_tensor(goal)), agent.features(obs)
    want = (phi_g - phi_s) / (phi_g - phi_s).norm(dim=-1, keepdim=True) * np.sqrt(agent.d)
    assert z.shape == (2, 3, agent.d) and torch.allclose(z, want, atol=1e-5)
    assert not torch.allclose(z[:, 0], z[:, 1])  # another state, another z
    fixed = make(name, 4, 2, dataclasses.replace(cfg, sf_goal_z="goal"), seeds=(0, 1))
    assert TaskLabels(goal=goal).infer(fixed).shape == (2, agent.d)
    envs = EnvBatch("point_mass_maze_reach_top_right", 2 * 2)
    try:
        assert rollout_returns(agent, z_of, envs, 2, max_steps=5).shape == (2, 2)
    finally:
        envs.close()
    with pytest.raises(Exception, match="sf_goal_z must be 'relative' or 'goal'"):
        make(name, 4, 2, dataclasses.replace(cfg, sf_goal_z="absolute"))


# ------------------------------------------------------------------------------ evaluation
@pytest.mark.parametrize("name", ["fb", "sf_lap"])
def test_every_task_at_once_gives_the_per_task_rollouts(name):
    """One actor call per environment step for all tasks: the same returns as one
    rollout per task (the actor batched over more rows), a quarter of the calls."""
    from thesislib import evaluation as E

    cfg = dataclasses.replace(FB_TINY, hilp_hidden=(16, 16))
    agent = make(name, 4, 2, cfg, seeds=(0, 1))
    tasks = ("point_mass_maze_reach_top_left", "point_mass_maze_reach_top_right",
             "point_mass_maze_reach_bottom_left", "point_mass_maze_reach_bottom_right")
    from thesislib.training import task_labels

    labels = {t: task_labels(None, t, 0) for t in tasks}  # maze goals: no data needed
    calls = []
    act = agent.act
    agent.act = lambda o, z, eval=True: calls.append(o.shape) or act(o, z, eval=eval)
    ev = E.Evaluator(labels, agent.S, 2, max_steps=40)
    try:
        together = ev(agent)
        assert len(calls) == 40 and calls[0] == (2, 4 * 2, 4)
        apart = {t: E.rollout_returns(agent, labels[t].infer(agent), ev._batches[t], 2, 40) for t in tasks}
    finally:
        ev.close()
    for t in tasks:
        assert together[t].shape == (2, 2)
        np.testing.assert_allclose(together[t], apart[t], rtol=1e-4, atol=1e-6)
    assert len(calls) == 40 + 4 * 40
