"""FB with memory (Chapter 4): the memory models (thesislib.agents.memory), trajectory
windows (thesislib.data.sequences), FB-M / FB-stack / oracle in thesislib.agents.fb, and
their integration with the training loop and the lock-step rollouts."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from thesislib.agents import AgentConfigError, losses, make
from thesislib.agents.memory import MEMORY_MODELS, MemoryEncoder, encoder_for, state_size
from thesislib.agents.networks import StackedMLP, make_generators
from thesislib.data.dataset import OfflineDataset
from thesislib.data.sequences import sample_stacked_sequences, windows
from thesislib.evaluation import TaskLabels, rollout_returns
from thesislib.presets import FBConfig, get_preset
from thesislib.training import train

KINDS = ("gru", "transformer", "s4d")
OBS, ACT = 5, 2


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def small_encoder(kind: str, seeds=(0,), in_dim=OBS, out=16, stack=3) -> MemoryEncoder:
    return MemoryEncoder(kind, in_dim, out, make_generators(seeds), embed=16, gru_hidden=16, dim=8, heads=2, N=4,
                         layers=2, stack=stack)


def cfg_for(memory: str, route: str = "all", **kw) -> FBConfig:
    return dataclasses.replace(get_preset("smoke").fb, memory=memory, memory_route=route, **kw)


def toy_dataset(episodes=6, T=20, seed=0) -> OfflineDataset:
    rng = np.random.default_rng(seed)
    eps = [dict(observation=rng.standard_normal((T + 1, OBS)).astype(np.float32),
                action=rng.uniform(-1, 1, (T + 1, ACT)).astype(np.float32),
                physics=np.zeros((T + 1, 1)), discount=np.ones(T + 1, np.float32)) for _ in range(episodes)]
    return OfflineDataset.from_episodes(eps)


def window_batch(agent, data, n=32, seed=0):
    rngs = [np.random.default_rng([s, seed]) for s in agent.seeds]
    return sample_stacked_sequences(data, rngs, n, agent.sequence_length)


# --------------------------------------------------------------------------------------
# memory models
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", MEMORY_MODELS)
def test_every_memory_model_is_causal(kind):
    enc = small_encoder(kind, seeds=(0, 1))
    x = torch.randn(2, 3, 9, OBS)
    y, _ = enc(x)
    x2 = x.clone()
    x2[:, :, 5:] += torch.randn(2, 3, 4, OBS)
    y2, _ = enc(x2)
    assert torch.equal(y[:, :, :5], y2[:, :, :5])  # earlier outputs untouched by later inputs
    assert not torch.allclose(y[:, :, 5:], y2[:, :, 5:])  # ... and the later ones do read them


@pytest.mark.parametrize("kind", MEMORY_MODELS)
def test_zero_initial_state(kind):
    enc = small_encoder(kind)
    zero = enc.zero_state(1, 4)
    assert all(float(t.abs().sum()) == 0.0 for t in zero)
    x = torch.randn(1, 4, 6, OBS)
    y_none, s_none = enc(x)
    y_zero, s_zero = enc(x, zero)
    assert torch.allclose(y_none, y_zero, atol=1e-6)
    for a, b in zip(s_none, s_zero):
        assert torch.allclose(a, b, atol=1e-6)


@pytest.mark.parametrize("kind", MEMORY_MODELS)
def test_carried_state_equals_reencoding_the_whole_history(kind):
    enc = small_encoder(kind, seeds=(0, 1))
    x = torch.randn(2, 3, 12, OBS)
    full, _ = enc(x)
    state, steps = enc.zero_state(2, 3), []
    for t in range(12):
        y, state = enc(x[:, :, t:t + 1], state)
        steps.append(y)
    assert torch.allclose(torch.cat(steps, 2), full, atol=1e-5)
    # and a split into chunks continues the same sequence
    a, s = enc(x[:, :, :5])
    b, _ = enc(x[:, :, 5:], s)
    assert torch.allclose(torch.cat([a, b], 2), full, atol=1e-5)


def test_equal_hidden_state_sizes_for_the_comparison():
    cfg = dataclasses.replace(FBConfig(), memory_state_size=32 ** 2)
    gens = make_generators((0,))
    sizes = {k: state_size(encoder_for(k, 30, cfg, gens, "cpu", context=32), 32) for k in KINDS}
    assert sizes == {"gru": 1024, "transformer": 1024, "s4d": 1024}
    assert encoder_for("gru", 30, FBConfig(), gens, "cpu", context=32).core.hidden == 512  # thesis GRU


def test_memory_solves_cue_recall_that_a_memoryless_network_cannot():
    """The cue-recall POMDP (Chapter 2's memory demo): the cue is shown at t = 0 only; at
    the last step the network must report it. The memory encoders (reading the history)
    learn it; FB's memory-free preprocessor on the latest observation stays at chance."""
    T = 6
    g = torch.Generator().manual_seed(0)

    def episodes(n):
        cue = torch.randint(0, 2, (n,), generator=g)
        obs = torch.zeros(1, n, T, 3)
        obs[0, torch.arange(n), 0, cue] = 1.0
        obs[..., 2] = torch.randn(1, n, T, generator=g) * 0.5  # distractor noise
        return obs, cue.float()

    def fit(net, read):
        head = torch.nn.Linear(16, 1)
        opt = torch.optim.Adam([*net.parameters(), *head.parameters()], lr=1e-2)
        for _ in range(120):
            obs, cue = episodes(64)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(head(read(net, obs)).squeeze(-1), cue)
            opt.zero_grad()
            loss.backward()
            opt.step()
        obs, cue = episodes(1000)
        with torch.no_grad():
            return float(((head(read(net, obs)).squeeze(-1) > 0).float() == cue).float().mean())

    torch.manual_seed(0)
    for kind in KINDS:
        enc = MemoryEncoder(kind, 3, 16, make_generators((0,)), embed=16, gru_hidden=16, dim=16, heads=2, N=8)
        acc = fit(enc, lambda net, o: net(o)[0][0, :, -1])
        assert acc > 0.9, (kind, acc)
    mlp = StackedMLP(3, (16,), 16, make_generators((0,)), input_norm=True, output_activation="relu")
    acc = fit(mlp, lambda net, o: net(o[:, :, -1])[0])
    assert acc < 0.6, acc


# --------------------------------------------------------------------------------------
# windows
# --------------------------------------------------------------------------------------
def test_windows_are_zero_padded_before_the_episode_start():
    data = toy_dataset(episodes=3, T=6)
    start = data.episode_start[1]  # the second episode's reset row
    rows = np.array([start + 1, start + 3])  # its first and third transitions
    w = windows(data, rows, 5)
    # first transition: t = 0, window tau = -3..1
    assert w["seq_mask"][0].tolist() == [False, False, False, True, True]
    assert np.all(w["seq_obs"][0, :3] == 0) and np.all(w["seq_action"][0, :3] == 0)
    np.testing.assert_array_equal(w["seq_obs"][0, 3], data.observation[start])  # o_0, not the previous episode
    np.testing.assert_array_equal(w["seq_obs"][0, 4], data.observation[start + 1])
    np.testing.assert_array_equal(w["seq_action"][0, 3], data.action[start + 1])  # a_0
    assert np.all(w["seq_action"][:, -1] == 0)  # a_{t+1} is the agent's to choose
    assert np.all(w["seq_prev_action"][0, 3] == 0)  # no action before o_0
    np.testing.assert_array_equal(w["seq_prev_action"][0, 4], data.action[start + 1])
    # third transition: t = 2, window tau = -1..3
    assert w["seq_mask"][1].tolist() == [False, True, True, True, True]
    np.testing.assert_array_equal(w["seq_obs"][1, 1:], data.observation[start:start + 4])
    np.testing.assert_array_equal(w["seq_prev_action"][1, 3], data.action[start + 2])


def test_window_batches_match_the_transitions():
    data = toy_dataset()
    b = sample_stacked_sequences(data, [np.random.default_rng(0), np.random.default_rng(1)], 64, 4)
    assert b["seq_obs"].shape == (2, 64, 4, OBS) and b["action"].shape == (2, 64, ACT)
    np.testing.assert_array_equal(b["seq_obs"][:, :, -2], b["obs"])
    np.testing.assert_array_equal(b["seq_obs"][:, :, -1], b["next_obs"])
    np.testing.assert_array_equal(b["seq_action"][:, :, -2], b["action"])


# --------------------------------------------------------------------------------------
# the agent
# --------------------------------------------------------------------------------------
def test_registry_and_config_errors():
    cfg = get_preset("smoke").fb
    assert make("fbm", OBS, ACT, cfg).memory == "gru"  # cfg.memory == "none": FB-M's GRU
    assert make("fbm", OBS, ACT, cfg_for("s4d")).memory == "s4d"
    assert make("fb", OBS, ACT, cfg_for("gru")).memory == "none"  # fb stays memory-free
    stack = make("fb_stack", OBS, ACT, cfg)
    assert stack.memory == "stack" and stack.context_forward == stack.context_backward == cfg.stack_frames
    oracle = make("oracle", OBS, ACT, cfg)
    assert oracle.memory == "none" and not oracle.recurrent
    with pytest.raises(AgentConfigError, match="conservative"):
        from thesislib.agents.fb import FB

        FB(OBS, ACT, cfg, conservative="value", memory="gru")
    with pytest.raises(AgentConfigError, match="memory_route"):
        make("fbm", OBS, ACT, cfg_for("gru", route="f_only"))
    agent = make("fbm", OBS, ACT, cfg)
    with pytest.raises(AgentConfigError, match="windows"):
        agent.update(dict(obs=torch.randn(8, OBS), action=torch.zeros(8, ACT), next_obs=torch.randn(8, OBS)))
    with pytest.raises(AgentConfigError, match="start_episode"):
        agent.act(torch.randn(2, OBS), torch.randn(cfg.d))
    routes = {r: make("fbm", OBS, ACT, cfg_for("gru", route=r)) for r in ("all", "b_only", "f_pi_only")}
    assert [(a.recurrent, a.needs_trajectories) for a in routes.values()] == [(True, True), (False, True),
                                                                               (True, False)]
    assert routes["all"].sequence_length == max(cfg.context_length + 1, cfg.context_length_backward)


@pytest.mark.parametrize("memory,name", [("gru", "fbm"), ("transformer", "fbm"), ("s4d", "fbm"),
                                         ("none", "fb_stack")])
def test_fbm_update_reduces_its_loss(memory, name):
    agent = make(name, OBS, ACT, cfg_for(memory), seeds=(0,))
    batch = window_batch(agent, toy_dataset())
    curve = []
    for k in range(60):
        m = agent.update(batch, k)
        curve.append(m["fb_loss"] + agent.cfg.orthonormality_coef * m["orth_loss"])
    assert np.mean(curve[-10:]) < np.mean(curve[:10])
    assert all(math.isfinite(v) for v in m.values())


@pytest.mark.parametrize("memory,route", [("gru", "all"), ("transformer", "all"), ("s4d", "all"),
                                          ("stack", "all"), ("gru", "b_only")])
def test_stacked_seeds_equal_separate_runs(memory, route):
    name = "fb_stack" if memory == "stack" else "fbm"
    cfg = cfg_for("none" if memory == "stack" else memory, route)
    stacked = make(name, OBS, ACT, cfg, seeds=(3, 7))
    single = {s: make(name, OBS, ACT, cfg, seeds=(s,)) for s in (3, 7)}
    data = toy_dataset()
    for step in range(3):
        b = window_batch(stacked, data, seed=step)
        stacked.update(b, step)
        for k, s in enumerate((3, 7)):
            single[s].update({key: v[k:k + 1] for key, v in b.items()}, step)
    for k, s in enumerate((3, 7)):
        for net in ("F", "B", "actor", "F_target", "B_target"):
            separate = dict(getattr(single[s], net).named_parameters())
            for name, p1 in getattr(stacked, net).named_parameters():
                if ".grus." in name:  # one nn.GRU per seed: module k of the stack is seed k's
                    head, rest = name.split(".grus.")
                    idx, tail = rest.split(".", 1)
                    if int(idx) == k:
                        assert torch.allclose(p1, separate[f"{head}.grus.0.{tail}"], atol=1e-5), f"{net}.{name}"
                    continue
                p2 = separate[name]
                per = p1.reshape(p1.shape[0], -1)
                rows = per[2 * k:2 * k + 2] if p1.shape[0] == 4 else per[k:k + 1]  # twin heads: (seed, head) pairs
                diff = (rows - p2.reshape(rows.shape)).abs()
                if name.endswith("qkv.bias"):
                    # attention's key bias has an exactly zero gradient (a softmax is blind to
                    # a shift shared by its inputs): its "gradient" is rounding noise, which
                    # differs between stacked and separate matmuls and which Adam turns into
                    # steps of up to lr (seen on this CPU: up to 7.6e-5 after 3 updates)
                    width = diff.shape[-1] // 3
                    assert diff[..., width:2 * width].max() <= 3 * cfg.lr + 1e-6, f"{net}.{name} (key bias)"
                    diff = torch.cat([diff[..., :width], diff[..., 2 * width:]], -1)
                assert diff.max() <= 1e-5, f"{net}.{name}"


def _episode(agent, T=7, n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(T, agent.S, n, OBS, generator=g)


@pytest.mark.parametrize("memory", ["gru", "transformer", "s4d", "stack"])
def test_evaluation_carries_the_state_and_equals_reencoding_the_history(memory):
    name = "fb_stack" if memory == "stack" else "fbm"
    agent = make(name, OBS, ACT, cfg_for("none" if memory == "stack" else memory), seeds=(0, 1))
    agent.update(window_batch(agent, toy_dataset()), 0)
    z = agent.infer_task_from_trajectories(np.zeros((4, 8, OBS)), np.zeros((4, 8, ACT)), np.ones(4))
    obs = _episode(agent)
    mem = agent.start_episode(3)
    assert float(mem.prev_action.abs().sum()) == 0.0
    tokens, prev = [], torch.zeros(2, 3, ACT)
    for t in range(len(obs)):
        a = agent.act_step(obs[t], z, mem)
        tokens.append(torch.cat([obs[t], prev], -1))
        with torch.no_grad():  # re-encode the whole history o_0..o_t, a_{-1}..a_{t-1} from zeros
            y, _ = agent.actor.s(torch.stack(tokens, 2))
            ref = agent.actor.from_embedding(y[:, :, -1], obs[t], agent.task_tensor(z, 3))
        assert torch.allclose(a, ref, atol=1e-5), t
        prev = a
    # the sliding-window option re-encodes the last w steps from zeros at every step
    windowed = dataclasses.replace(agent.cfg, eval_window=3)
    agent.cfg = windowed
    mem, prev, tokens = agent.start_episode(3), torch.zeros(2, 3, ACT), []
    for t in range(len(obs)):
        a = agent.act_step(obs[t], z, mem)
        tokens.append(torch.cat([obs[t], prev], -1))
        with torch.no_grad():
            y, _ = agent.actor.s(torch.stack(tokens[-3:], 2))
            ref = agent.actor.from_embedding(y[:, :, -1], obs[t], agent.task_tensor(z, 3))
        assert torch.allclose(a, ref, atol=1e-5), t
        prev = a


def test_rollouts_carry_memory_per_environment():
    """rollout_returns steps a recurrent agent with its carried memory, per environment."""
    agent = make("fbm", OBS, ACT, cfg_for("gru"), seeds=(0, 1))
    obs = _episode(agent, T=5, n=2)
    z = torch.randn(2, agent.d)

    class FakeBatch:
        envs = [None] * 4
        actions = []

        def rollout(self, policy, max_steps=None):
            for t in range(len(obs)):
                self.actions.append(policy(obs[t].reshape(4, OBS).numpy()))
            return np.zeros(4)

    fake = FakeBatch()
    rollout_returns(agent, z, fake, episodes=2)
    mem = agent.start_episode(2)
    for t in range(len(obs)):
        ref = agent.act_step(obs[t], z, mem).reshape(4, ACT).numpy()
        np.testing.assert_allclose(fake.actions[t], ref, atol=1e-6)


class _ToyEnv:
    """A dm_env-like environment of ``T`` steps: its observation depends on its seed, its
    step and its last action, and its reward on the action, so returns follow every action."""

    def __init__(self, seed: int, T: int):
        self.seed, self.T = seed, T

    def _obs(self, a):
        g = np.random.default_rng([self.seed, self.t])
        return {"x": (g.standard_normal(OBS) + 0.5 * np.resize(a, OBS)).astype(np.float32)}

    def reset(self):
        import dm_env

        self.t = 0
        return dm_env.restart(self._obs(np.zeros(ACT)))

    def step(self, a):
        import dm_env

        self.t += 1
        r = float(np.sin(3 * a).sum())
        return (dm_env.truncation if self.t == self.T else dm_env.transition)(r, self._obs(a))


@pytest.mark.parametrize("memory", ["gru", "stack"])
def test_every_task_at_once_carries_memory_like_the_per_task_rollouts(memory):
    """FB-M on all tasks in one act_step per environment step (rollout_tasks) gives each
    task's per-task returns, also when one task's episodes end before the others'."""
    from thesislib.evaluation import EnvBatch, rollout_tasks

    S, E = 2, 3
    agent = make("fbm" if memory == "gru" else "fb_stack", OBS, ACT, cfg_for(memory), seeds=(0, 1))
    assert agent.recurrent and agent.batched_tasks
    lengths = {"a": 7, "b": 4, "c": 7}

    def batches():
        out = {}
        for k, (t, T) in enumerate(lengths.items()):
            out[t] = EnvBatch.__new__(EnvBatch)
            out[t].task, out[t].envs = t, [_ToyEnv(100 * k + i, T) for i in range(S * E)]
        return out

    g = torch.Generator().manual_seed(0)
    zs = {t: torch.randn(S, agent.d, generator=g) for t in lengths}
    calls, act_step = [], agent.act_step
    agent.act_step = lambda o, z, m, eval=True: calls.append(tuple(o.shape)) or act_step(o, z, m, eval=eval)
    together = rollout_tasks(agent, zs, batches(), E)
    assert calls == [(S, 3 * E, OBS)] * 7  # one call per step for every task, rows kept to the end
    apart = {t: rollout_returns(agent, zs[t], b, E) for t, b in batches().items()}
    for t in lengths:
        assert together[t].shape == (S, E)
        np.testing.assert_allclose(together[t], apart[t], rtol=1e-5, atol=1e-5)
    assert not np.allclose(together["a"], together["c"])


def test_trajectory_task_inference_recovers_a_history_dependent_reward():
    """The reward depends on what was seen 5 steps earlier; every labelled trajectory ends in
    the same observation. FB-M's B reads the history, so the inferred z ranks the rewarded
    trajectories first; a memory-free B sees identical states and cannot tell them apart."""
    cfg = cfg_for("gru", context_length_backward=6)
    agent = make("fbm", OBS, ACT, cfg, seeds=(0, 1))
    k, W = 40, 6
    seq_obs = np.zeros((k, W, OBS), np.float32)
    seq_obs[:, :, 0] = 0.3
    rewarded = np.arange(k) % 2 == 0
    seq_obs[rewarded, 0, 1] = 1.0  # the cue, seen only at the window's start
    seq_obs[~rewarded, 0, 2] = 1.0
    seq_act = np.zeros((k, W, ACT), np.float32)
    r = rewarded.astype(np.float32)
    z = agent.infer_task_from_trajectories(seq_obs, seq_act, r)
    assert z.shape == (2, agent.d)
    assert torch.allclose(z.norm(dim=-1), torch.full((2,), math.sqrt(agent.d)), atol=1e-4)
    with torch.no_grad():
        Bt = agent.B(torch.cat([torch.as_tensor(seq_obs), torch.as_tensor(seq_act)], -1).expand(2, k, W, OBS + ACT))
    # Eq. (z inference with trajectories): sqrt(d) normalise(E[R B(f_B(tau))])
    assert torch.allclose(z, losses.fb_task(Bt, torch.as_tensor(r).expand(2, -1)), atol=1e-5)
    pred = (Bt * z.unsqueeze(1)).sum(-1)  # predicted reward of each labelled trajectory
    assert bool((pred[:, rewarded].min(1).values > pred[:, ~rewarded].max(1).values).all())
    # chunking does not change the estimate
    assert torch.allclose(agent.infer_task_from_trajectories(seq_obs, seq_act, r, chunk=7), z, atol=1e-5)
    # a memory-free B sees the same last observation in every trajectory
    plain = make("fbm", OBS, ACT, cfg_for("gru", route="f_pi_only"), seeds=(0, 1))
    zp = plain.infer_task_from_trajectories(seq_obs, seq_act, r)
    with torch.no_grad():
        Bp = plain.B(plain.tensor(seq_obs[:, -1], OBS))
    pp = (Bp * zp.unsqueeze(1)).sum(-1)
    assert float(pp.max() - pp.min()) < 1e-5
    # TaskLabels routes agents whose B has memory to the trajectories
    labels = TaskLabels(obs=seq_obs[:, -1], rewards=r, trajectories={"seq_obs": seq_obs, "seq_prev_action": seq_act})
    assert torch.allclose(labels.infer(agent), z)
    with pytest.raises(ValueError, match="trajectories"):
        TaskLabels(obs=seq_obs[:, -1], rewards=r).infer(agent)


def test_training_loop_trains_fbm_on_window_batches_and_state_dict_round_trips():
    data = toy_dataset()
    agent = make("fbm", OBS, ACT, cfg_for("gru"), seeds=(0, 1))
    hist = train(agent, data, steps=6, batch_size=16, log_every=2)
    assert len(hist["log"]["fb_loss"]) == 3 and all(math.isfinite(v) for v in hist["log"]["fb_loss"])
    state = agent.state_dict()
    buf = __import__("io").BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    other = make("fbm", OBS, ACT, cfg_for("gru"), seeds=(0, 1))
    other.load_state_dict(torch.load(buf, weights_only=True))
    b = window_batch(agent, data, seed=5)
    assert agent.update(b, 7) == other.update(b, 7)
    # a memory-free FB with B's own view (the failure-mode routing) trains on 2-step windows
    fb = make("fb", OBS, ACT, get_preset("smoke").fb)
    noisy = (data.observation + 0.2 * np.random.default_rng(0).standard_normal(data.observation.shape)).astype(
        np.float32)
    hist = train(fb, data, steps=3, batch_size=16, log_every=1, views={"backward_observation": noisy})
    assert len(hist["log"]["fb_loss"]) == 3


@pytest.mark.parametrize("preset", ["smoke", "default"])
def test_chapter4_presets_build_every_method(preset):
    p = get_preset(preset)
    cfg = p.partial.fb or p.fb
    for name in (*p.partial.methods, "oracle"):
        if name == "hilp":
            continue  # HILP is Chapter 3's USF baseline (thesislib.agents.sf), unchanged here
        agent = make(name, 24, 6, cfg)
        assert agent.memory == {"fb": "none", "oracle": "none", "fb_stack": "stack", "fbm": "gru"}[name]
    for kind in p.partial.memory_models:
        for route in p.partial.memory_routes:
            make("fbm", 24, 6, dataclasses.replace(cfg, memory=kind, memory_route=route,
                                                   memory_state_size=p.partial.memory_state_size))
    assert set(p.partial.observations) <= {"noisy", "flickering"}


def test_full_preset_is_the_thesis_protocol():
    p = get_preset("full")
    part, fb = p.partial, p.partial.fb or p.fb
    assert part.domains == ("walker", "cheetah", "quadruped") and part.observations == ("noisy", "flickering")
    assert (part.noise_std, part.flicker_prob) == (0.2, 0.2)
    assert (part.dynamics_train, part.dynamics_test) == ((0.5, 1.5), (1.0, 2.0))
    assert part.memory_state_size == 1024 and part.context_sweep == (2, 4, 8, 16, 32)
    assert (fb.memory_embed, fb.gru_hidden, fb.context_length, fb.transformer_dim, fb.transformer_heads,
            fb.s4d_dim) == (512, 512, 32, 32, 4, 32)
    assert p.seeds == (0, 1, 2, 3, 4) and fb.learning_steps == 1_000_000 and fb.eval_every == 20_000


@pytest.mark.parametrize("kind", MEMORY_MODELS)
def test_outputs_of_the_last_positions_only_equal_the_full_pass(kind):
    """What F's prefix (state only), B (last step) and π (t and t+1) ask an encoder for."""
    enc = small_encoder(kind, seeds=(0, 1))
    x = torch.randn(2, 3, 9, OBS)
    full, state = enc(x)
    for last in (0, 1, 2):
        y, s = enc(x, last=last)
        assert y.shape[2] == last and torch.allclose(y, full[:, :, 9 - last:], atol=1e-5)
        for a, b in zip(s, state):
            assert torch.allclose(a, b, atol=1e-5)


def cue_dataset(episodes=400, seed=0) -> OfflineDataset:
    """An offline cue-recall POMDP: o_0 shows a cue (left/right), o_1 is blank, and the
    action at t = 1 leads to a "correct" state (its sign matches the cue) or a "wrong" one;
    uniform random actions, episodes end at t = 2. Observations: [left, right, correct, wrong]."""
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(episodes):
        c = rng.integers(2)
        o = np.zeros((3, 4), np.float32)
        o[0, c] = 1.0
        a = rng.uniform(-1, 1, (3, 1)).astype(np.float32)
        o[2, 2 if (a[2, 0] > 0) == (c == 1) else 3] = 1.0
        eps.append(dict(observation=o, action=a, physics=np.zeros((3, 1)), discount=np.array([1, 1, 0], np.float32)))
    return OfflineDataset.from_episodes(eps)


def test_fbm_solves_a_cue_recall_pomdp_that_memoryless_fb_cannot():
    """Zero-shot on the cue-recall POMDP with the task "reach the correct state" inferred
    from reward-labelled trajectories: FB-M's F (memory over the history) values the
    action matching the cue above the other one for both cues and every seed; memory-free
    FB sees the same blank observation whichever the cue, so its Q cannot prefer the
    correct action for both cues."""
    data = cue_dataset()
    base = dataclasses.replace(get_preset("smoke").fb, d=8, lr=3e-3, discount=0.9, memory_embed=32, gru_hidden=32,
                               context_length=2, context_length_backward=1, polyak=0.05)
    labelled = data.episode_start[:50] + 2  # the final states
    w = windows(data, labelled, 2)
    reward = data.observation[labelled][:, 2]
    gaps = {}
    for name in ("fbm", "fb"):
        agent = make(name, 4, 1, dataclasses.replace(base, memory="gru", memory_route="f_pi_only"), seeds=(0, 1, 2))
        rngs = [np.random.default_rng([s, 0]) for s in agent.seeds]
        for k in range(250):
            agent.update(sample_stacked_sequences(data, rngs, 64, max(agent.sequence_length, 2)), k)
        z = agent.infer_task_from_trajectories(w["seq_obs"], w["seq_prev_action"], reward)
        zz = agent.task_tensor(z, 1)
        blank = torch.zeros(agent.S, 1, 4)
        per_cue = []
        with torch.no_grad():
            for c in (0, 1):
                o0 = blank.clone()
                o0[:, :, c] = 1.0
                if agent.recurrent:  # the history: (o_0, a_0), then (o_1, a)
                    x = agent.F.prefix(torch.cat([o0, torch.zeros(agent.S, 1, 1)], -1).unsqueeze(2), blank)
                else:
                    x = blank
                h = agent.F.embed_sz(blank, zz)
                q = [torch.minimum(*(agent.F.from_sz(x, torch.full((agent.S, 1, 1), s), h) * zz.unsqueeze(1))
                                   .sum(-1).unbind(1))[:, 0] for s in (0.8, -0.8)]
                per_cue.append((q[0] - q[1]) * (1 if c == 1 else -1))  # Q(correct) - Q(wrong)
        gaps[name] = torch.stack(per_cue)  # cues x seeds
    assert bool((gaps["fbm"] > 0.5).all()), gaps["fbm"]
    assert torch.allclose(gaps["fb"][0], -gaps["fb"][1], atol=1e-5)  # the same Q whichever the cue
    assert bool((gaps["fb"].min(0).values <= 1e-5).all())


def test_maze_tasks_reach_a_memory_b_as_reward_labelled_windows(tmp_path):
    """On the point-mass maze a memory-free B reads the goal state g = (x, y, 0, 0); a B
    with memory reads windows, so it is given the goal's reward relabelled on the data's
    windows instead, and FB-M infers a task from them (it failed with "needs reward-labelled
    trajectories" before)."""
    from thesislib.data import exorl
    from thesislib.data.relabel import relabel
    from thesislib.data.uniform_maze import ALGO, collect_uniform_maze
    from thesislib.training import task_labels

    collect_uniform_maze(tmp_path, episodes=12, steps=20, seed=0)
    data = exorl.load("point_mass_maze", ALGO, root=tmp_path)
    task = "point_mass_maze_reach_top_left"
    plain = task_labels(data, task, 50)
    assert plain.goal is not None and plain.trajectories is None
    labels = task_labels(data, task, 50, context=3)
    assert labels.goal is None and labels.trajectories["seq_obs"].shape == (50, 3, data.obs_dim)
    rows = np.sort(np.random.default_rng(0).choice(data.transitions, 50, replace=False))
    np.testing.assert_allclose(labels.rewards, relabel(data, task)[rows])
    cfg = dataclasses.replace(cfg_for("gru"), context_length=3, context_length_backward=3)
    agent = make("fbm", data.obs_dim, data.action_dim, cfg)
    z = labels.infer(agent)
    assert z.shape[-1] == cfg.d and torch.isfinite(z).all()
    with pytest.raises(ValueError, match="reward-labelled trajectories"):
        plain.infer(agent)


def test_the_walker_evaluation_benchmark_times_both_paths_and_they_agree(tmp_path):
    """benchmarks/bench_evaluation.py --memory: FB-M on walker's tasks, every task at once
    against one at a time, on fresh environments of the same seeds."""
    import json

    from fixtures.scripts import benchmark_script

    bench = benchmark_script("bench_evaluation")
    out = tmp_path / "e.json"
    assert bench.main(["--memory", "gru", "--episodes", "1", "--max-steps", "5", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["all_tasks_at_once_s"] > 0 and r["one_task_at_a_time_s"] > 0
    assert r["max_abs_return_difference"] < 1e-4
