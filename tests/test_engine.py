"""The compiled training engine of the FB family (thesislib.agents.engine): the compiled
pure-function update against the eager autograd + torch.optim one, its Adam and α step
against torch's, resuming, determinism and the warned fallback. Shapes are tiny so that
each agent kind compiles in seconds; the compiled steps are shared across the tests."""

from __future__ import annotations

import copy
import dataclasses
import math
import warnings

import numpy as np
import pytest
import torch

from thesislib.agents import engine, losses, make
from thesislib.presets import FBConfig, get_preset
from thesislib.results import RunStore
from fixtures.ring import N_STATES, ring_dataset
from thesislib.training import train

from test_fb import _maybe_crash  # a simulated kill, once per step number

TINY = FBConfig(d=4, forward_hidden=(16, 16), backward_hidden=(16, 16), preprocessor_hidden=(16,),
                preprocessor_out=16, actor_hidden=(16,), batch_size=32, lr=3e-4, polyak=0.05,
                ood_action_samples=2, alpha_lr=1e-3, conservative_budget=0.5)
# the ring's shapes, so that the resume test reuses the compiled VC-FB step (one
# compilation per agent kind costs about 80 s on 2 cores from an empty inductor cache)
S, N, OBS, ACT = 2, 32, N_STATES, 1
#: fp32 tolerance after 50 updates: Adam written out and torch's fused kernel round
#: differently in the last bit, and 50 steps of training amplify that
ATOL_PARAMS, RTOL_LOSS = 5e-4, 2e-3


def batches(k=50, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [dict(obs=torch.randn(S, N, OBS, generator=g), action=torch.rand(S, N, ACT, generator=g) * 2 - 1,
                 next_obs=torch.randn(S, N, OBS, generator=g),
                 discount=(torch.rand(S, N, generator=g) > 0.05).float()) for _ in range(k)]


def pair(method, **changes):
    cfg = dataclasses.replace(TINY, **changes, engine="compiled")
    eager = make(method, OBS, ACT, dataclasses.replace(cfg, engine="eager"), seeds=(0, 1))
    compiled = make(method, OBS, ACT, dataclasses.replace(cfg, engine="compiled"), seeds=(0, 1))
    return eager, compiled


@pytest.mark.parametrize("method", ["fb", "vcfb", "mcfb", "dvcfb"])
def test_compiled_updates_match_eager_updates(method):
    torch.set_num_threads(1)
    eager, compiled = pair(method)
    for b in batches():
        me, mc = eager.update(b), compiled.update(b)
    assert compiled.engine == "compiled" and compiled._compiled is not None
    assert mc.keys() == me.keys()
    for k in me:
        assert mc[k] == pytest.approx(me[k], rel=RTOL_LOSS, abs=1e-4), k
    for (name, pe), pc in zip(eager.nets.named_parameters(), compiled.nets.parameters()):
        torch.testing.assert_close(pc, pe, atol=ATOL_PARAMS, rtol=0, msg=lambda m: f"{method} {name}: {m}")
    if method != "fb":  # the dual variable moved, and moved alike
        assert not torch.equal(eager.log_alpha, torch.zeros(S))
        torch.testing.assert_close(compiled.log_alpha, eager.log_alpha, atol=1e-4, rtol=0)


@pytest.mark.parametrize("method,changes", [("mcfb", {}), ("dvcfb", {}), ("vcfb", {"penalty_samples": "reference"}),
                                            ("vcfb", {"grad_clip": None}), ("fb", {"input_norm": "reference"})])
def test_the_pure_step_uncompiled_matches_eager_updates(method, changes):
    """The engine's pure function itself (no compiler) against autograd + torch.optim."""
    torch.set_num_threads(1)
    eager, pure = pair(method, **changes)
    step = engine.uncompiled_fb_step(pure)
    for b in batches(20):
        me = eager.update(b)
        t = pure.batch_tensors(b)
        mp = step(t["obs"], t["action"], t["next_obs"], t["discount"], pure.draw(N))
    for k in me:
        assert float(mp[k]) == pytest.approx(me[k], rel=RTOL_LOSS, abs=1e-4), k
    for pe, pp in zip(eager.nets.parameters(), pure.nets.parameters()):
        torch.testing.assert_close(pp, pe, atol=ATOL_PARAMS, rtol=0)


def test_the_first_compiled_update_equals_the_eager_one_closely():
    """From identical state one update differs by rounding only."""
    eager, compiled = pair("vcfb")
    b = batches(1)[0]
    me, mc = eager.update(b), compiled.update(b)
    for k in me:
        assert mc[k] == pytest.approx(me[k], rel=1e-5, abs=1e-6), k
    for pe, pc in zip(eager.nets.parameters(), compiled.nets.parameters()):
        torch.testing.assert_close(pc, pe, atol=1e-6, rtol=1e-5)


def test_adam_written_out_is_torch_adam():
    g = torch.Generator().manual_seed(0)
    p = torch.randn(3, 4, generator=g)
    ref = p.clone().requires_grad_(True)
    opt = torch.optim.Adam([ref], lr=1e-2, fused=True)
    m, v, t = torch.zeros_like(p), torch.zeros_like(p), torch.zeros(())
    for _ in range(5):
        grad = torch.randn(3, 4, generator=g)
        ref.grad = grad.clone()
        opt.step()
        engine.adam_([p], [grad], [m], [v], [t], lr=1e-2, betas=(0.9, 0.999), eps=1e-8)
    torch.testing.assert_close(p, ref.detach(), atol=1e-7, rtol=1e-6)
    assert t.item() == 5


@pytest.mark.parametrize("log_alpha", [-2.0, 0.0, 3.0, 14.0])  # 14: exp > 1e6, outside the clamp
def test_alpha_gradient_in_closed_form_is_autograds(log_alpha):
    la = torch.tensor([log_alpha, log_alpha], requires_grad=True)
    penalty = torch.tensor([7.0, -2.0])
    losses.alpha_loss(la, penalty, 5.0).sum().backward()
    torch.testing.assert_close(losses.alpha_loss_grad(la.detach(), penalty, 5.0), la.grad)


def test_same_seed_same_numbers_and_one_compilation_per_kind():
    torch.set_num_threads(1)
    cfg = dataclasses.replace(TINY, engine="compiled")
    a, b = (make("fb", OBS, ACT, cfg, seeds=(0, 1)) for _ in range(2))
    for batch in batches(5):
        ma, mb = a.update(batch), b.update(batch)
    assert ma == mb
    for pa, pb in zip(a.nets.parameters(), b.nets.parameters()):
        assert torch.equal(pa, pb)
    assert a._compiled.fn is b._compiled.fn  # the second agent reused the first one's step


def _compiled_run(cfg, ctx):
    torch.set_num_threads(1)
    agent = make("vcfb", N_STATES, 1, dataclasses.replace(TINY, engine="compiled"), seeds=(0, 1))
    probe = lambda ag: {"probe": ag.infer_task_from_goal(np.eye(N_STATES, dtype=np.float32)[0]).numpy()}  # noqa: E731
    crash = cfg.get("crash")
    hist = train(agent, ring_dataset(episodes=3, T=50), steps=cfg["steps"], batch_size=N, eval_every=10,
                 evaluate=probe, ctx=ctx, log_every=5,
                 on_step=crash and (lambda step, m: _maybe_crash(step, crash)))
    assert agent.engine == "compiled"
    return {"log": hist["log"], "evaluations": hist["evaluations"],
            "log_alpha": agent.log_alpha.tolist()}


def test_killed_compiled_run_resumes_to_the_uninterrupted_numbers(tmp_path):
    store = RunStore(tmp_path)
    full = store.run(_compiled_run, {"steps": 30}, name="a")
    with pytest.raises(KeyboardInterrupt):
        store.run(_compiled_run, {"steps": 30, "crash": 15}, name="b")
    resumed = store.run(_compiled_run, {"steps": 30, "crash": 15}, name="b")  # from step 10's checkpoint
    assert resumed == full


def test_fallback_when_compilation_fails_warns_and_trains_eagerly(monkeypatch):
    def broken(fn, device):
        def fails(*args):
            raise RuntimeError("no C++ compiler")
        return fails

    monkeypatch.setattr(engine, "_compile", broken)
    monkeypatch.setattr(engine, "_STEPS", {})
    eager, compiled = pair("vcfb", lr=2e-3)  # a config no other test compiled
    b = batches(2)
    with pytest.warns(RuntimeWarning, match="compiled training engine is unavailable .*no C\\+\\+ compiler"):
        mc = compiled.update(b[0])
    assert compiled.engine == "eager"
    assert mc == eager.update(b[0])  # the same draws, trained eagerly
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once, not at every step
        assert compiled.update(b[1]) == eager.update(b[1])


def test_cuda_compiles_with_cuda_graphs(monkeypatch):
    seen = {}
    monkeypatch.setattr(torch, "compile", lambda fn, **kw: seen.update(kw) or fn)
    engine._compile(lambda: None, torch.device("cuda"))
    assert seen["mode"] == "reduce-overhead" and seen["fullgraph"]
    engine._compile(lambda: None, torch.device("cpu"))
    assert "mode" not in seen or seen.get("options") == {"cpp_wrapper": True}


def test_presets_train_the_fb_family_compiled_except_smoke():
    for name in ("default", "long", "full"):
        p = get_preset(name)
        assert p.fb.engine == "compiled"
        assert (p.conservative.fb or p.fb).engine == "compiled"
        assert (p.partial.fb or p.fb).engine == "compiled"
        assert (p.conservative.offline or p.offline).engine == "compiled"  # CQL
    assert get_preset("smoke").conservative.fb.engine == "eager"
    assert get_preset("smoke").conservative.offline.engine == "eager"
    with pytest.raises(ValueError, match="engine must be one of"):
        make("fb", OBS, ACT, dataclasses.replace(TINY, engine="jit"))


# --------------------------------------------------------------------------------------
# FB-M and FB-stack (Chapter 4): window batches through the same pure step
# --------------------------------------------------------------------------------------
def _memory_pair(memory, route="all"):
    from test_fb_memory import cfg_for

    name = "fb_stack" if memory == "stack" else "fbm"
    cfg = cfg_for("gru" if memory == "stack" else memory, route=route, engine="eager")
    return (make(name, OBS_M, ACT_M, cfg, seeds=(0, 1)),
            make(name, OBS_M, ACT_M, dataclasses.replace(cfg, engine="compiled"), seeds=(0, 1)))


def _window_batches(agent, k):
    from test_fb_memory import toy_dataset, window_batch

    data = toy_dataset()
    return [window_batch(agent, data, seed=i) for i in range(k)]


OBS_M, ACT_M = 5, 2  # test_fb_memory's toy shapes


def _assert_memory_agents_agree(eager, other, me, mo, memory):
    for k in me:
        assert mo[k] == pytest.approx(me[k], rel=RTOL_LOSS, abs=1e-4), k
    for (name, pe), po in zip(eager.nets.named_parameters(), other.nets.parameters()):
        if memory == "transformer" and name.endswith("qkv.bias"):
            # the key bias adds q.b_k to every score of a query alike, so softmax makes its
            # gradient zero in exact arithmetic: Adam turns each engine's rounding noise into
            # +-lr steps, and only the query and value biases can be compared
            pe, po = (p.reshape(*p.shape[:-1], 3, -1)[..., [0, 2], :] for p in (pe, po))
        torch.testing.assert_close(po, pe, atol=ATOL_PARAMS, rtol=0, msg=lambda m: f"{memory} {name}: {m}")


def test_the_unrolled_gru_is_nn_gru():
    from thesislib.agents.memory import StackedGRU
    from thesislib.agents.networks import make_generators

    for layers in (1, 2):
        gru = StackedGRU(5, 7, make_generators([0, 1, 2]), layers=layers)
        x = torch.randn(3, 4, 6, 5)
        for state in (None, (torch.randn(3, 4, layers, 7),)):
            y, (h,) = gru(x, state)
            yu, (hu,) = gru.unrolled(x, state)
            torch.testing.assert_close(yu, y, atol=1e-6, rtol=1e-5)
            torch.testing.assert_close(hu, h, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("memory,route", [("gru", "all"), ("gru", "b_only"), ("gru", "f_pi_only"),
                                          ("transformer", "all"), ("s4d", "all"), ("stack", "all")])
def test_the_pure_step_uncompiled_matches_eager_updates_with_memory(memory, route):
    """FB-M's memory models and FB-stack: window batches through the engine's pure step
    (the GRU unrolled, as the compiler sees it) against autograd + torch.optim, the actor's
    gradient reaching its own memory encoder."""
    torch.set_num_threads(1)
    eager, pure = _memory_pair(memory, route)
    step = engine.uncompiled_fb_step(pure)
    pi_memory = next(pure.actor.s.parameters()).detach().clone()
    for b in _window_batches(eager, 10):
        me = eager.update(b)
        t, seq = pure.batch_tensors(b), pure._sequence_tensors(b)
        mp = {k: float(v) for k, v in step(t["obs"], t["action"], t["next_obs"], t["discount"],
                                           pure.draw(t["obs"].shape[1]), seq).items()}
    assert mp.keys() == me.keys()
    _assert_memory_agents_agree(eager, pure, me, mp, memory)
    if route != "b_only":  # π's memory encoder trained
        assert not torch.equal(next(pure.actor.s.parameters()), pi_memory)


def test_compiled_fbm_matches_eager_updates():
    """The compiled GRU FB-M (one compilation, about 80 s on 2 cores)."""
    torch.set_num_threads(1)
    eager, compiled = _memory_pair("gru")
    for b in _window_batches(eager, 10):
        me, mc = eager.update(b), compiled.update(b)
    assert compiled.engine == "compiled" and compiled._compiled is not None
    _assert_memory_agents_agree(eager, compiled, me, mc, "gru")


# --------------------------------------------------------------------------------------
# CQL (Chapter 3's offline baseline)
# --------------------------------------------------------------------------------------
def _cql_pair(method="cql", **changes):
    from thesislib.presets import OfflineBaselineConfig

    cfg = OfflineBaselineConfig(critic_hidden=(16, 16), actor_hidden=(16, 16), batch_size=N, lr=3e-4, **changes)
    return (make(method, OBS, ACT, cfg, seeds=(0, 1)),
            make(method, OBS, ACT, dataclasses.replace(cfg, engine="compiled"), seeds=(0, 1)))


def _labelled(k=20, seed=0):
    g = torch.Generator().manual_seed(seed + 100)
    return [b | {"reward": torch.rand(S, N, generator=g), "future_obs": torch.randn(S, N, OBS, generator=g)}
            for b in batches(k, seed)]


def _assert_cql_agree(eager, other, me, mo):
    for k in me:
        assert float(mo[k]) == pytest.approx(me[k], rel=RTOL_LOSS, abs=1e-4), k
    for (name, pe), po in zip(eager.nets.named_parameters(), other.nets.parameters()):
        torch.testing.assert_close(po, pe, atol=ATOL_PARAMS, rtol=0, msg=lambda m: f"cql {name}: {m}")
    assert not torch.equal(eager.log_temperature, torch.full((S,), math.log(0.1)))  # T moved, and moved alike
    torch.testing.assert_close(other.log_temperature, eager.log_temperature, atol=1e-5, rtol=0)


def test_the_cql_pure_step_uncompiled_matches_eager_updates():
    torch.set_num_threads(1)
    eager, pure = _cql_pair()
    step = engine.uncompiled_offline_step(pure)
    for b in _labelled():
        me = eager.update(b)
        t = pure._batch(b)
        mp = step(t["obs"], t["action"], t["next_obs"], t["reward"], t["gamma"], pure.draw(N))
    assert mp.keys() == me.keys()
    _assert_cql_agree(eager, pure, me, mp)


def test_compiled_cql_matches_eager_updates_and_resumes_from_a_checkpoint():
    torch.set_num_threads(1)
    eager, compiled = _cql_pair()
    data = _labelled()
    for b in data[:10]:
        me, mc = eager.update(b), compiled.update(b)
    assert compiled.engine == "compiled" and compiled._compiled is not None
    _assert_cql_agree(eager, compiled, me, mc)
    resumed = _cql_pair()[1]
    # as from a checkpoint file (a state_dict shares the optimisers' tensors); the step rebinds to the new ones
    resumed.load_state_dict(copy.deepcopy(compiled.state_dict()))
    for b in data[10:]:
        mc, mr = compiled.update(b), resumed.update(b)
    assert mr == mc
    for pc, pr in zip(compiled.nets.parameters(), resumed.nets.parameters()):
        assert torch.equal(pc, pr)


def test_lagrangian_cql_is_not_compiled_and_says_so(monkeypatch):
    monkeypatch.setattr(engine, "_STEPS", {})
    eager, compiled = _cql_pair(cql_lagrange=True)
    b = _labelled(1)[0]
    with pytest.warns(RuntimeWarning, match="compiled training engine is unavailable .*fixed α"):
        mc = compiled.update(b)
    assert compiled.engine == "eager"
    assert mc == eager.update(b)


# --------------------------------------------------------------------------------------
# Successor features: SF-LAP, VC-SF, HILP
# --------------------------------------------------------------------------------------
def _sf_batches(k=20, seed=0):
    g = torch.Generator().manual_seed(seed + 200)
    return [b | {"future_obs": torch.randn(S, N, OBS, generator=g)} for b in batches(k, seed)]


def _assert_sf_agree(eager, other, me, mo, method):
    for k in me:
        assert float(mo[k]) == pytest.approx(me[k], rel=RTOL_LOSS, abs=1e-4), k
    for (name, pe), po in zip(eager.nets.named_parameters(), other.nets.parameters()):
        if method == "hilp" and name.endswith(f"layers.{len(TINY.hilp_hidden)}.bias") and name.startswith("phi"):
            # V(s, g) = -||φ(s) - φ(g)|| cannot see φ's output bias, so its gradient is zero in
            # exact arithmetic and Adam turns rounding noise into +-lr steps (the running mean
            # that centres φ follows that bias, so it is compared loosely below)
            continue
        torch.testing.assert_close(po, pe, atol=ATOL_PARAMS, rtol=0, msg=lambda m: f"{method} {name}: {m}")
    for k in eager._tensors:
        torch.testing.assert_close(getattr(other, k), getattr(eager, k), atol=2e-4, rtol=0, msg=k)


@pytest.mark.parametrize("method,changes", [("sf_lap", {}), ("vcsf", {}), ("hilp", {}),
                                            ("hilp", {"hilp_sf_loss": "vector"})])
def test_the_sf_pure_step_uncompiled_matches_eager_updates(method, changes):
    torch.set_num_threads(1)
    cfg = dataclasses.replace(TINY, hilp_hidden=(16, 16), **changes)
    eager = make(method, OBS, ACT, cfg, seeds=(0, 1))
    pure = make(method, OBS, ACT, dataclasses.replace(cfg, engine="compiled"), seeds=(0, 1))
    step = engine.uncompiled_sf_step(pure)
    # HILP: 10 updates, before the drift of φ's unseen output bias (below) reaches ψ through the centring
    for b in _sf_batches(10 if method == "hilp" else 20):
        me = eager.update(b)
        t = pure.batch_tensors(b)
        mp = step(t["obs"], t["action"], t["next_obs"], t["discount"], t["future_obs"], pure.draw(N))
    assert mp.keys() == me.keys()
    _assert_sf_agree(eager, pure, me, mp, method)
    if method == "hilp":
        assert not torch.equal(pure.phi_mean, torch.zeros_like(pure.phi_mean))  # the running mean moved


def test_the_first_compiled_hilp_update_equals_the_eager_one_closely():
    """HILP, Chapter 4's USF baseline (one compilation). One update only: φ's output bias,
    which V cannot see, takes Adam's first step of +-lr on the sign of each engine's
    rounding noise, and the centred features pass that on to ψ from the second update on
    (measured: 0.1% in ψ's loss after two updates)."""
    torch.set_num_threads(1)
    cfg = dataclasses.replace(TINY, hilp_hidden=(16, 16))
    eager = make("hilp", OBS, ACT, cfg, seeds=(0, 1))
    compiled = make("hilp", OBS, ACT, dataclasses.replace(cfg, engine="compiled"), seeds=(0, 1))
    b = _sf_batches(1)[0]
    me, mc = eager.update(b), compiled.update(b)
    assert compiled.engine == "compiled" and compiled._compiled is not None
    for k in me:
        assert mc[k] == pytest.approx(me[k], rel=1e-5, abs=1e-6), k
    for (name, pe), pc in zip(eager.nets.named_parameters(), compiled.nets.parameters()):
        if not name.endswith(f"layers.{len(cfg.hilp_hidden)}.bias") or not name.startswith("phi"):
            torch.testing.assert_close(pc, pe, atol=1e-6, rtol=1e-5, msg=lambda m: f"{name}: {m}")
    torch.testing.assert_close(compiled.phi_mean, eager.phi_mean, atol=1e-8, rtol=0)


# --------------------------------------------------------------------------------------
# TD3 and GC-IQL (the `full` preset's other offline baselines)
# --------------------------------------------------------------------------------------
def _pure_offline_update(agent, step, b, k):
    if type(agent).__name__ == "TD3":
        t = agent._batch(b)
        return step(t["obs"], t["action"], t["next_obs"], t["reward"], t["gamma"], agent.draw(N),
                    k % int(agent.cfg.td3_actor_delay) == 0)
    t = agent.batch_tensors(b)
    return step(t["obs"], t["action"], t["next_obs"], t["discount"], t["future_obs"], agent.draw(N))


@pytest.mark.parametrize("method,changes", [("td3", {}), ("td3", {"td3_actor_delay": 2, "td3_target_actor": True}),
                                            ("gciql", {})])
def test_the_td3_and_gciql_pure_steps_uncompiled_match_eager_updates(method, changes):
    torch.set_num_threads(1)
    eager, pure = _cql_pair(method, **changes)
    step = engine.uncompiled_offline_step(pure)
    for k, b in enumerate(_labelled(), start=1):
        me = eager.update(b, k)
        mp = _pure_offline_update(pure, step, b, k)
    assert mp.keys() == me.keys()
    for key in me:
        assert float(mp[key]) == pytest.approx(me[key], rel=RTOL_LOSS, abs=1e-4), key
    for (name, pe), pp in zip(eager.nets.named_parameters(), pure.nets.parameters()):
        torch.testing.assert_close(pp, pe, atol=ATOL_PARAMS, rtol=0, msg=lambda m: f"{method} {name}: {m}")


@pytest.mark.parametrize("method", ["td3", "gciql"])
def test_compiled_td3_and_gciql_match_eager_updates(method):
    torch.set_num_threads(1)
    eager, compiled = _cql_pair(method)
    for k, b in enumerate(_labelled(10), start=1):
        me, mc = eager.update(b, k), compiled.update(b, k)
    assert compiled.engine == "compiled" and compiled._compiled is not None
    for key in me:
        assert mc[key] == pytest.approx(me[key], rel=RTOL_LOSS, abs=1e-4), key
    for (name, pe), pc in zip(eager.nets.named_parameters(), compiled.nets.parameters()):
        torch.testing.assert_close(pc, pe, atol=ATOL_PARAMS, rtol=0, msg=lambda m: f"{method} {name}: {m}")
