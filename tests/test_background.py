"""Behaviour of the Chapter 2 demos' building blocks."""

import numpy as np
import pytest
import torch

from thesislib.background import mdp as M
from thesislib.background import offline as O
from thesislib.background import planning as P
from thesislib.background import successor as SU
from thesislib.background.memory import MemoryConfig, run_memory
from thesislib.background.overestimation import OverestimationConfig, run_overestimation


@pytest.fixture(scope="module")
def grid():
    return M.gridworld(gamma=0.9)


def test_value_iteration_satisfies_bellman_optimality(grid):
    V, Q, res = M.value_iteration(grid)
    assert M.bellman_optimality_residual(grid, Q) < 1e-8
    # the Bellman optimality operator is a gamma-contraction in the sup norm, so each sweep
    # shrinks the change by at least gamma; 1e-12 absorbs float rounding (values <= 1)
    assert len(res) > 10 and np.all(res[1:] <= grid.gamma * res[:-1] + 1e-12), "a gamma-contraction"
    V_pi, _ = M.evaluate_policy(grid, M.greedy(Q))
    np.testing.assert_allclose(V_pi, V, atol=1e-8)
    # no policy beats the optimal one
    rng = np.random.default_rng(0)
    for _ in range(5):
        pi = rng.dirichlet(np.ones(4), size=grid.n_states)
        assert np.all(M.evaluate_policy(grid, pi)[0] <= V + 1e-9)


def test_gridworld_rejects_bad_layouts():
    with pytest.raises(ValueError, match="same length"):
        M.gridworld("S..\n..G.")
    with pytest.raises(ValueError, match="'S' and one 'G'"):
        M.gridworld("...\n..G")


def test_q_learning_beats_reinforce_in_samples(grid):
    mdp = M.gridworld()
    V, _, _ = M.value_iteration(mdp)
    j_star = mdp.rho0 @ V
    q_final = [M.q_learning(mdp, steps=20_000, rng=np.random.default_rng(s))[1][-1][1] for s in (0, 1)]
    pg_final = [M.reinforce(mdp, steps=20_000, rng=np.random.default_rng(s))[1][-1][1] for s in (0, 1)]
    # thresholds: "near-optimal" is 90% of J* (the notebook's criterion); at the same 20k
    # steps REINFORCE has not reached half of it on these seeds (the thesis's "order of
    # magnitude less data" predicts a wide gap, so the bar is far from both)
    assert min(q_final) > 0.9 * j_star
    assert max(pg_final) < 0.5 * j_star


def test_sr_gives_q_for_any_reward_including_terminal_states(grid):
    rng = np.random.default_rng(1)
    pi = rng.dirichlet(np.ones(4), size=grid.n_states)
    M_sr = SU.successor_representation(grid, pi)
    for R in (grid.R, rng.normal(size=grid.n_states)):
        Q_true = M.evaluate_policy(grid.with_reward(R), pi)[1]
        np.testing.assert_allclose(SU.q_from_sr(M_sr, R), Q_true, atol=1e-10)
    # rows are discounted occupancies: mass at most 1/(1-gamma)
    assert M_sr.sum(-1).max() <= 1 / (1 - grid.gamma) + 1e-9


def test_successor_features_learned_by_td_match_the_sr(grid):
    pi = np.full((grid.n_states, 4), 0.25)
    data = SU.collect_uniform(grid, 20_000, np.random.default_rng(0))
    psi = SU.td_successor_features(grid, data, np.eye(grid.n_states), pi)
    M_sr = SU.successor_representation(grid, pi)
    # TD from 20k samples of 144 state-action pairs (~140 each): a sampling error of a few
    # per cent of the largest occupancy; 10% is the bar for "learned", not "exact"
    assert np.abs(psi - M_sr).max() < 0.1 * np.abs(M_sr).max()
    # task inference by least squares recovers a reward in the span of the features
    R = np.random.default_rng(2).random(grid.n_states)
    w = SU.infer_reward_weights(np.eye(grid.n_states)[data.s2], R[data.s2])
    np.testing.assert_allclose(w[np.unique(data.s2)], R[np.unique(data.s2)], atol=1e-8)


def test_fb_loss_decreases_and_solves_goals_zero_shot():
    torch.set_num_threads(1)
    res = SU.run_discrete_fb(SU.DiscreteFBConfig(steps=1500, transitions=10_000))
    losses = [l for _, l in res["losses"]]
    assert np.mean(losses[-5:]) < losses[0] - 5, "FB loss falls"
    # normalised return: 0 = uniform random policy, 1 = optimal; "far above random" is a
    # quarter of the way to optimal, as in the notebook's verdict
    assert res["mean_normalised"] > 0.25, "zero-shot returns far above the random policy"
    # a correlation above 0.5 says F.z ranks actions like the true Q (0 = unrelated)
    assert all(t["q_correlation"] > 0.5 for t in res["tasks"])


def test_chapter2_fb_loss_is_chapter3s_loss_in_its_straightforward_form():
    """Chapter 2's discrete FB calls agents/losses.py: equal to the loss written out."""
    torch.manual_seed(0)
    model, target = SU.DiscreteFB(9, 4, 5, 16), SU.DiscreteFB(9, 4, 5, 16)
    n, gamma, ortho = 12, 0.9, 1.0
    s, s2 = torch.randint(9, (n,)), torch.randint(9, (n,))  # state indices (one-hot inside)
    a, z = torch.randint(4, (n,)), torch.randn(n, 5)
    loss, info = SU.fb_loss(model, target, s, a, s2, z, gamma, ortho)
    rows = torch.arange(n)
    M = model.forward_F(s, z)[rows, a] @ model.backward_B(s2).T
    with torch.no_grad():
        M_bar = target.forward_F(s2, z)[rows, target.q(s2, z).argmax(-1)] @ target.backward_B(s2).T
    off = ~torch.eye(n, dtype=torch.bool)
    fb = 0.5 * ((M - gamma * M_bar)[off] ** 2).mean() - M.diagonal().mean()
    BBt = model.backward_B(s2) @ model.backward_B(s2).T
    orth = -2 * BBt.diagonal().mean() + (BBt[off] ** 2).mean()
    torch.testing.assert_close(loss, fb + ortho * orth, rtol=1e-5, atol=1e-5)
    assert info["fb_loss"] == pytest.approx(fb.item(), rel=1e-5, abs=1e-6)
    loss.backward()
    assert all(p.grad is not None for p in model.parameters()) and all(p.grad is None for p in target.parameters())


def test_stitching():
    demo_tr = O.dataset_transitions(O.STITCH_DATASET)
    Q = O.offline_q_learning_graph(demo_tr, O.STITCH_GOAL)
    path = O.greedy_path(Q, O.STITCH_START, O.STITCH_GOAL)
    shortest = O.shortest_path_length(O.STITCH_NODES, O.STITCH_START, O.STITCH_GOAL)
    assert path[0] == O.STITCH_START and path[-1] == O.STITCH_GOAL and len(path) - 1 == shortest
    assert not any(t[0] == O.STITCH_START and t[-1] == O.STITCH_GOAL for t in O.STITCH_DATASET), \
        "the dataset itself never goes from start to goal"
    p, steps = O.bc_success_probability(demo_tr, O.STITCH_START, O.STITCH_GOAL)
    assert steps > shortest + 2


def test_naive_offline_rl_overestimates_and_bc_does_not():
    torch.set_num_threads(1)
    naive = O.run_continuum(O.ContinuumConfig(method="naive", steps=1500))
    bc = O.run_continuum(O.ContinuumConfig(method="td3bc", lam=0.0, steps=1500))
    assert naive["overestimation"] > bc["overestimation"] + 0.1
    assert naive["pit_rate"] > bc["pit_rate"]
    with pytest.raises(ValueError, match="unknown offline method"):
        O.run_continuum(O.ContinuumConfig(method="iql"))


def test_mppi_and_cem_find_the_optimum_of_a_quadratic():
    target = torch.tensor([0.5, -1.0, 1.5, 0.0, -0.3])

    def score(U):
        return -((U - target) ** 2).sum(1)

    found = {}
    for planner in P.PLANNERS:
        gen = torch.Generator().manual_seed(0)
        mean = torch.zeros(5)
        for _ in range(10):  # replanning with warm starts, as in MPC
            mean = P.plan(score, mean, planner=planner, budget=256, gen=gen, std=0.3, temperature=1.0)
        found[planner] = float(((mean - target) ** 2).sum())
    assert found["mppi"] < 0.05 and found["cem"] < 0.05
    assert found["random_shooting"] > found["mppi"]
    with pytest.raises(ValueError, match="unknown planner"):
        P.plan(score, torch.zeros(5), planner="ilqr", budget=8, gen=torch.Generator())


def test_learned_pendulum_model_is_accurate():
    model, mse = P.fit_model(2000, np.random.default_rng(0), epochs=30)
    assert mse < 0.05


def test_memory_is_needed_for_the_cue_recall_pomdp():
    torch.set_num_threads(1)
    gru = run_memory(MemoryConfig(memory=True, updates=150, delay=6))
    mlp = run_memory(MemoryConfig(memory=False, updates=150, delay=6))
    # success is measured on 1024 episodes (standard error <= 0.016): chance is 0.5 and no
    # memoryless policy can beat it in expectation, so 0.5 +- 0.1 is > 6 standard errors
    # wide; "solves" is at most 1 wrong choice in 10
    assert gru["final_success"] > 0.9
    assert 0.4 < mlp["final_success"] < 0.6


def test_single_critic_overestimates_more_than_clipped_double_q():
    torch.set_num_threads(1)
    kw = dict(steps=3000, seed=0)
    single = run_overestimation(OverestimationConfig(twin=False, **kw))
    twin = run_overestimation(OverestimationConfig(twin=True, **kw))
    assert single["mean_bias_second_half"] > twin["mean_bias_second_half"]
    assert single["mean_bias_second_half"] > 0.3


def test_seed_mean_ci_is_the_bootstrap_over_seeds():
    from thesislib.background import experiments as X
    from thesislib.stats import interval_estimate

    values = [0.2, 0.4, 0.9, 0.5]
    m, lo, hi = X.seed_mean_ci(values)
    assert m == pytest.approx(0.5) and lo <= m <= hi
    assert (m, lo, hi) == tuple(interval_estimate(np.array(values)[:, None], np.mean, reps=2000, rng=0))
    assert X.seed_mean_ci(values, seed=0) == X.seed_mean_ci(values, seed=0)
