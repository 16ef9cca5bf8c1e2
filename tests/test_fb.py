"""FB and conservative FB (thesislib.agents.fb, .losses), the training engine and the
evaluation protocol (thesislib.training, thesislib.evaluation)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from thesislib.agents import AgentConfigError, UnknownAgentError, for_domain, losses, make
from thesislib.agents.losses import fb_task
from thesislib.data.dataset import OfflineDataset
from thesislib.evaluation import best_step, learning_curve, select, task_scores
from thesislib.presets import FBConfig, get_preset
from thesislib.results import NonFiniteError, RunStore
from fixtures.ring import N_STATES, fb_q_check, ring_dataset
from thesislib.training import train

TINY = FBConfig(d=8, forward_hidden=(64, 64), backward_hidden=(64, 64), preprocessor_hidden=(64,),
                preprocessor_out=64, actor_hidden=(64,), batch_size=128, lr=1e-3, discount=0.6,
                polyak=0.05)


def fixed_batch(S=1, n=32, obs_dim=5, act_dim=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return dict(obs=torch.randn(S, n, obs_dim, generator=g), action=torch.rand(S, n, act_dim, generator=g) * 2 - 1,
                next_obs=torch.randn(S, n, obs_dim, generator=g), discount=torch.ones(S, n))


@pytest.fixture(scope="module")
def ring():
    return ring_dataset()


@pytest.fixture(scope="module")
def trained_fb(ring):
    torch.set_num_threads(1)
    agent = make("fb", N_STATES, 1, TINY, seeds=(0,))
    train(agent, ring, steps=1000, batch_size=TINY.batch_size)
    return agent


# --------------------------------------------------------------------------------------
# the pure functions against values computed by hand
# --------------------------------------------------------------------------------------
def test_fb_measure_loss_by_hand():
    M = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    Mt = torch.tensor([[0.0, 1.0], [1.0, 0.0]])
    gamma = torch.tensor([0.5, 0.5])
    # off-diagonal: (2 - 0.5)^2 = 2.25 and (3 - 0.5)^2 = 6.25 -> 0.5 * mean = 2.125; diagonal mean 2.5
    assert losses.fb_measure_loss(M, Mt, gamma).item() == pytest.approx(2.125 - 2.5)


def test_orthonormality_loss_by_hand():
    B = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    # BB^T = [[1, 1], [1, 2]]: -2 * mean diag = -3; mean offdiag^2 = 1
    assert losses.orthonormality_loss(B).item() == pytest.approx(-3.0 + 1.0)


def test_conservative_penalty_alpha_and_actor_by_hand():
    q_samples = torch.tensor([[0.0, 1.0], [0.0, 1.0]])  # K=2 samples x n=2 items
    q_data = torch.tensor([0.0, 2.0])
    expected = (math.log(2.0) + (1 + math.log(2.0))) / 2 - 1.0
    assert losses.conservative_penalty(q_samples, q_data).item() == pytest.approx(expected)
    log_alpha = torch.tensor(math.log(2.0))
    assert losses.alpha_loss(log_alpha, torch.tensor(7.0), 5.0).item() == pytest.approx(-0.5 * 2 * 2)
    assert losses.alpha(torch.tensor(100.0)).item() == losses.ALPHA_MAX
    assert losses.actor_loss(torch.tensor([1.0, 3.0]), torch.tensor([2.0, 0.0])).item() == pytest.approx(-0.5)


def test_expectile_laplacian_and_task_inference_by_hand():
    diff = torch.tensor([1.0, -2.0])
    assert losses.expectile_loss(diff, 0.7).item() == pytest.approx((0.7 * 1 + 0.3 * 4) / 2)
    phi, phi2 = torch.tensor([[0.0, 0.0], [1.0, 1.0]]), torch.tensor([[1.0, 0.0], [1.0, 3.0]])
    # squared differences (1, 0) and (0, 4): the reference's mean over d, or the norm's sum
    assert losses.laplacian_loss(phi, phi2).item() == pytest.approx((0.5 + 2) / 2)
    assert losses.laplacian_loss(phi, phi2, "sum").item() == pytest.approx((1 + 4) / 2)
    B = torch.tensor([[2.0, 0.0], [0.0, 2.0]])
    z = fb_task(B, torch.tensor([1.0, 0.0]))  # E[rB] = (1, 0) -> sqrt(2) (1, 0)
    assert torch.allclose(z, torch.tensor([math.sqrt(2), 0.0]))
    feats = torch.randn(200, 3, generator=torch.Generator().manual_seed(0))
    w = torch.tensor([0.5, -1.0, 2.0])
    assert torch.allclose(losses.sf_task(feats, feats @ w), w, atol=1e-4)


# --------------------------------------------------------------------------------------
# FB on the ring MDP
# --------------------------------------------------------------------------------------
def test_fb_q_matches_dynamic_programming_of_its_own_policy(trained_fb, ring):
    """Q = F(s, a, z)^T E_rho[r B] for a goal reward vs the exact Q of pi_z (DP).

    Tolerance: correlation > 0.95 over a 6 x 9 state-action grid and mean absolute error
    below 20% of the Q range (d = 8 > 6 states, so the measure is representable; what
    is left is the finite training of 1,000 steps)."""
    check = fb_q_check(trained_fb, ring, goal=3, gamma=TINY.discount)
    assert check["corr"] > 0.95
    assert check["mae"] < 0.2 * check["range"]


def test_fb_task_inference_recovers_the_reward(trained_fb, ring):
    """With B orthonormal under rho, r(s) ~ B(s)^T E_rho[r B]: the reward is recovered."""
    nxt = ring.observation[ring.transitions]
    r = ((nxt.argmax(1) == 1) - 0.5 * (nxt.argmax(1) == 4)).astype(np.float32)
    with torch.no_grad():
        B = trained_fb.B(torch.as_tensor(nxt)[None])
        r_hat = (B[0] @ fb_task(B, torch.as_tensor(r)[None], normalise=False)[0]).numpy()
    assert np.corrcoef(r_hat, r)[0, 1] > 0.95


def test_goal_inference_is_B_of_the_goal(trained_fb):
    g = np.eye(N_STATES, dtype=np.float32)[2]
    with torch.no_grad():
        expected = trained_fb.B(torch.as_tensor(g)[None, None])[:, 0]
    assert torch.allclose(trained_fb.infer_task_from_goal(g), expected)
    assert trained_fb.infer_task_from_goal(g).norm().item() == pytest.approx(math.sqrt(TINY.d), rel=1e-5)


def test_value_conservatism_lowers_q_of_actions_absent_from_the_data():
    """Dataset actions lie in [0, 1] (no 'left' moves). VC-FB's penalty stays positive and,
    relative to the data actions, it values the absent a = -1 lower than FB does."""
    torch.set_num_threads(1)
    data = ring_dataset(low=0.0)
    gaps, penalties = {}, []
    for name in ("fb", "vcfb"):
        agent = make(name, N_STATES, 1, TINY, seeds=(0,))
        train(agent, data, steps=600, batch_size=TINY.batch_size,
              on_step=lambda step, m: penalties.append(m["penalty"]) if "penalty" in m else None)
        obs = np.repeat(np.eye(N_STATES, dtype=np.float32), 2, 0)
        acts = np.tile(np.array([[-1.0], [0.5]], np.float32), (N_STATES, 1))
        z = agent.infer_task(data.observation[data.transitions],
                             (data.observation[data.transitions].argmax(1) == 3).astype(np.float32))
        q = agent.q_value(obs, acts, z)[0].numpy().reshape(N_STATES, 2)
        gaps[name] = float((q[:, 0] - q[:, 1]).mean())  # Q(s, OOD) - Q(s, in-distribution)
    assert min(penalties) > 0
    assert gaps["vcfb"] < gaps["fb"]


@pytest.mark.parametrize("budget, direction", [(-1e3, +1), (1e3, -1)])
def test_alpha_rises_above_the_budget_and_falls_below(budget, direction):
    cfg = dataclasses.replace(get_preset("smoke").fb, conservative_budget=budget, alpha_lr=1e-2)
    agent = make("vcfb", 5, 2, cfg, seeds=(0,))
    alphas = [agent.update(fixed_batch(), k)["alpha"] for k in range(20)]
    assert (alphas[-1] - alphas[0]) * direction > 0


@pytest.mark.parametrize("name", ["fb", "vcfb", "mcfb", "dvcfb"])
def test_update_reduces_the_loss_on_a_fixed_batch(name):
    torch.manual_seed(0)
    agent = make(name, 5, 2, get_preset("smoke").fb, seeds=(0,))
    batch = fixed_batch()
    curve = []
    for k in range(150):
        m = agent.update(batch, k)
        curve.append(m["fb_loss"] + agent.cfg.orthonormality_coef * m["orth_loss"])
    assert np.mean(curve[-10:]) < np.mean(curve[:10])
    assert all(math.isfinite(v) for v in m.values())


@pytest.mark.parametrize("name", ["fb", "mcfb", "dvcfb"])
def test_stacked_seeds_equal_separate_runs(name):
    cfg = get_preset("smoke").fb
    stacked = make(name, 5, 2, cfg, seeds=(3, 7))
    single = {s: make(name, 5, 2, cfg, seeds=(s,)) for s in (3, 7)}
    for step in range(3):
        b = fixed_batch(S=2, seed=step)
        ms = stacked.update(b, step)
        for k, s in enumerate((3, 7)):
            single[s].update({key: v[k:k + 1] for key, v in b.items()}, step)
    for k, s in enumerate((3, 7)):
        for net in ("F", "B", "actor", "F_target"):
            for (n1, p1), p2 in zip(getattr(stacked, net).named_parameters(), getattr(single[s], net).parameters()):
                # seed-major layout: the twin heads' 2S stacks are (seed, head) pairs
                assert torch.allclose(p1.reshape(2, -1)[k], p2.reshape(1, -1)[0], atol=1e-5), f"{net}.{n1}"
    assert all(math.isfinite(v) for v in ms.values())


def test_state_dict_round_trips_exactly():
    cfg = get_preset("smoke").fb
    a = make("vcfb", 5, 2, cfg, seeds=(0, 1))
    for k in range(3):
        a.update(fixed_batch(S=2, seed=k), k)
    state = a.state_dict()
    buf = __import__("io").BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    b = make("vcfb", 5, 2, cfg, seeds=(0, 1))
    b.load_state_dict(torch.load(buf, weights_only=True))
    ma, mb = a.update(fixed_batch(S=2, seed=9), 9), b.update(fixed_batch(S=2, seed=9), 9)
    assert ma == mb
    for p, q in zip(a.F.parameters(), b.F.parameters()):
        assert torch.equal(p, q)


def test_every_tensor_lives_on_the_agents_device():
    agent = make("mcfb", 5, 2, get_preset("smoke").fb, seeds=(0, 1), device="cpu")
    agent.update(fixed_batch(S=2), 0)
    assert agent.tensors_on_device()
    assert agent.act(torch.randn(3, 5), agent.infer_task_from_goal(torch.randn(5))).device.type == "cpu"
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="CUDA"):
            make("fb", 5, 2, get_preset("smoke").fb, device="cuda")


def test_bad_names_and_dimensions_raise_clear_errors():
    cfg = get_preset("smoke").fb
    with pytest.raises(UnknownAgentError, match="did you mean vcfb|Did you mean vcfb"):
        make("vc-fb", 5, 2, cfg)
    with pytest.raises(AgentConfigError, match="OfflineBaselineConfig"):
        make("cql", 5, 2, cfg)
    agent = make("fb", 5, 2, cfg)
    with pytest.raises(AgentConfigError, match="last dimension 4"):
        agent.update(fixed_batch(obs_dim=4), 0)
    with pytest.raises(ValueError, match="obs_dim=5"):
        train(agent, ring_dataset(episodes=1, T=5), steps=1, batch_size=4)
    with pytest.raises(AgentConfigError, match="conservative"):
        from thesislib.agents.fb import FB

        FB(5, 2, cfg, conservative="optimistic")


def test_input_norm_places_layernorm_as_the_thesis_or_its_code_and_changes_nothing_else():
    """``input_norm``: the thesis's LayerNorm -> Tanh opens F's and the actor's preprocessors
    and B; the reference's opens only the actor's head. The weights are drawn alike."""
    cfg = get_preset("smoke").fb
    thesis = make("fb", 5, 2, cfg, seeds=(0,))
    ref = make("fb", 5, 2, dataclasses.replace(cfg, input_norm="reference"), seeds=(0,))
    inputs = lambda a: [a.F.sa, a.F.sz, a.B.net, a.actor.s, a.actor.sz]  # noqa: E731
    assert all(m.norm is not None for m in inputs(thesis)) and thesis.actor.head.norm is None
    assert all(m.norm is None for m in inputs(ref)) and ref.actor.head.norm is not None
    weights = lambda a: {n: p for n, p in a.nets.named_parameters() if ".norm." not in n}  # noqa: E731
    wt, wr = weights(thesis), weights(ref)
    assert wt.keys() == wr.keys()
    assert all(torch.equal(wt[n], wr[n]) for n in wt)
    b = fixed_batch()
    obs, z = b["obs"][0], thesis.infer_task_from_goal(torch.randn(5))
    assert not torch.allclose(thesis.act(obs, z), ref.act(obs, z))  # the placement is in the forward pass
    m = ref.update(b, 0)
    assert all(math.isfinite(v) for v in m.values())
    with pytest.raises(AgentConfigError, match="input_norm must be one of"):
        make("fb", 5, 2, dataclasses.replace(cfg, input_norm="everywhere"))


def test_maze_config_uses_its_own_d_and_discount():
    cfg = for_domain(get_preset("full").fb, "point_mass_maze")
    assert (cfg.d, cfg.discount) == (100, 0.99)
    assert for_domain(get_preset("full").fb, "walker").d == 50


# --------------------------------------------------------------------------------------
# the training engine
# --------------------------------------------------------------------------------------
def _engine_run(cfg, ctx):
    """A cached run: FB on the ring, evaluated by a deterministic probe of B."""
    torch.set_num_threads(1)
    agent = make("fb", N_STATES, 1, TINY, seeds=(0, 1))
    probe = lambda ag: {"probe": ag.infer_task_from_goal(np.eye(N_STATES, dtype=np.float32)[0]).numpy()}  # noqa: E731
    hist = train(agent, ring_dataset(episodes=3, T=50), steps=cfg["steps"], batch_size=32, eval_every=10,
                 evaluate=probe, ctx=ctx, log_every=5,
                 on_step=cfg.get("crash") and (lambda step, m: _maybe_crash(step, cfg["crash"])))
    return {"log": hist["log"], "evaluations": hist["evaluations"]}


_CRASHED: set[int] = set()


def _maybe_crash(step, at):
    """Simulate a kill at step ``at``, once (the resumed run passes it)."""
    if step == at and at not in _CRASHED:
        _CRASHED.add(at)
        raise KeyboardInterrupt("killed")


def test_killed_training_resumes_to_the_uninterrupted_numbers(tmp_path):
    store = RunStore(tmp_path)
    full = store.run(_engine_run, {"steps": 30}, name="fb-ring-a")
    with pytest.raises(KeyboardInterrupt):
        store.run(_engine_run, {"steps": 30, "crash": 25}, name="fb-ring-b")
    assert list(tmp_path.glob("fb-ring-b/*/checkpoint.pt"))  # the kill left a checkpoint (step 20)
    resumed = store.run(_engine_run, {"steps": 30, "crash": 25}, name="fb-ring-b")  # resumes from step 20
    assert resumed["log"] == full["log"]
    assert resumed["evaluations"] == full["evaluations"]


def test_evaluate_gets_the_step_where_it_takes_one():
    """Chapter 4 redraws its reward labels per evaluation, seeded by the step it is given."""
    seen = []
    two = lambda ag, step: seen.append(step) or {"x": np.zeros(1)}  # noqa: E731
    hist = train(make("fb", N_STATES, 1, TINY, seeds=(0,)), ring_dataset(episodes=2, T=20), steps=6, batch_size=8,
                 eval_every=3, evaluate=two)
    assert seen == [3, 6] == hist["eval_steps"]
    one = lambda ag: {"x": np.ones(1)}  # noqa: E731
    hist = train(make("fb", N_STATES, 1, TINY, seeds=(0,)), ring_dataset(episodes=2, T=20), steps=3, batch_size=8,
                 eval_every=3, evaluate=one)
    assert hist["evaluations"] == [{"x": [1.0]}]


def test_nan_loss_stops_training_naming_method_step_and_term():
    agent = make("fb", N_STATES, 1, TINY, seeds=(0,))
    data = ring_dataset(episodes=2, T=20)
    data.observation[5:] = np.nan
    # the FB family's metrics stay on the device between log steps: the check names the range
    with pytest.raises(NonFiniteError, match=r"fb: loss term '\w+' became nan in steps 1-5"):
        train(agent, data, steps=5, batch_size=16, method="fb")
    with pytest.raises(NonFiniteError, match=r"fb: loss term '\w+' became nan at step 1;"):
        train(make("fb", N_STATES, 1, TINY, seeds=(0,)), data, steps=5, batch_size=16, method="fb", log_every=1)


# --------------------------------------------------------------------------------------
# the evaluation protocol
# --------------------------------------------------------------------------------------
def test_protocol_iqm_best_step_and_selection():
    returns = np.array([1.0, 2.0, 3.0, 100.0])  # 25% trimmed: mean of 2 and 3
    assert task_scores(returns) == pytest.approx(2.5)
    scores = np.zeros((3, 2, 4))  # steps x seeds x tasks
    scores[1] = 5.0
    scores[2, 0] = 100.0  # one lucky seed at step 2: seed-mean 50 > 5
    assert learning_curve(scores).tolist() == [0.0, 5.0, 50.0]
    assert best_step(scores) == 2
    k, best = select(scores)
    assert k == 2 and best.shape == (2, 4)


def test_one_polyak_helper_for_every_agent_equals_the_fused_lerp_bit_for_bit():
    """FB, SF and the offline baselines share nets.soft_update; it is the fused
    ``_foreach_lerp_`` the agents used before, to the bit, and the closed form to rounding."""
    from thesislib.nets import soft_update

    torch.manual_seed(0)
    online, target = torch.nn.Linear(7, 5), torch.nn.Linear(7, 5)
    fused = [p.detach().clone() for p in target.parameters()]
    expected = [(1 - 0.005) * t + 0.005 * o for t, o in zip(fused, online.parameters())]
    torch._foreach_lerp_(fused, [p.detach() for p in online.parameters()], 0.005)
    soft_update(target, online, 0.005)
    for got, want, closed in zip(target.parameters(), fused, expected):
        assert torch.equal(got, want)
        torch.testing.assert_close(got, closed.detach())
