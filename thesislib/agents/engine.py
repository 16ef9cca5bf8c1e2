"""The compiled training engine of the Chapter 3-4 agents: the FB family (FB, VC-FB,
MC-FB, DVC-FB), FB-M and FB-stack, the offline baselines (CQL, TD3, GC-IQL) and the
successor-feature agents (SF-LAP, VC-SF, HILP).

At the sizes this package runs on a CPU, one eager FB update costs far more than its
arithmetic: every small matmul, layer norm and optimiser kernel pays Python and
dispatcher overhead. The engine removes that overhead by writing the whole update as
**one pure function** of tensors and compiling it once:

    step(parameters, targets, optimiser state, batch, draws) -> metrics

with the equations read from the agent's own :meth:`~.fb.FB.fb_objective` and
:meth:`~.fb.FB.actor_objective` (which call :mod:`.losses`), the parameters swapped in
with :func:`torch.func.functional_call` and the gradients taken with
:func:`torch.func.grad_and_value`. Inside the step, in this order, as the eager update:

1. F's and B's gradient of Eq. (FB loss) + orthonormality (+ α x penalty), with α's dual
   step (Eq. α Lagrangian, :func:`.losses.alpha_loss_grad`) taken first;
2. the element-wise gradient clamp (Appendix G) and Adam on F and B;
3. the actor's gradient at the updated F, clamped likewise, and Adam on the actor;
4. the Polyak averages of F's and B's targets.

Adam is ``torch.optim.Adam``'s update written out (:func:`adam_`), on the very state
tensors of the agent's optimisers, so checkpoints are the eager engine's and a run may
switch engine at any step. The random numbers of an update are drawn eagerly from the
seeds' generators (:meth:`~.fb.FB.draw`) and passed in as the step's random key: both
engines see the same numbers, and a stacked seed ``k`` still trains as a separate run.

FB-M's windows go through the same step (:meth:`~.fb.FB.fb_objective` reads them), its
GRU in the unrolled form a compiler can trace (:meth:`~.memory.StackedGRU.unrolled`).
The offline baselines' steps (:func:`_build_cql`, :func:`_build_td3`,
:func:`_build_gciql`) and the successor features' (:func:`_build_sf`) follow the same
pattern over their own objectives; :class:`Layout` says which optimiser trains
which parameters, and :class:`Step` binds a step to one agent's tensors.

On CPU the step is compiled with inductor; on CUDA with ``mode="reduce-overhead"`` (CUDA
graphs). A compiled step is shared by every agent of the same kind, shapes and config
in a process (:data:`_STEPS`), so a sweep compiles once per agent kind. Where
compilation fails or is unavailable the agent warns once and trains eagerly.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from . import losses
from .fb import Prefix
from .memory import unroll_gru

#: compiled steps shared across agents: (kind, shapes, config, device) -> (template agent, step)
_STEPS: dict[tuple, tuple[object, Callable]] = {}


class EngineUnavailable(RuntimeError):
    """The compiled engine cannot run here (no compiler, or compilation failed)."""


def adam_(params: list[torch.Tensor], grads: list[torch.Tensor], exp_avg: list[torch.Tensor],
          exp_avg_sq: list[torch.Tensor], steps: list[torch.Tensor], *, lr: float, betas: tuple[float, float],
          eps: float) -> None:
    """Adam (Kingma & Ba 2015, Algorithm 1) as ``torch.optim.Adam`` computes it, in place
    on ``params``, the moment estimates and the step counters (0-d tensors)."""
    b1, b2 = betas
    for p, g, m, v, t in zip(params, grads, exp_avg, exp_avg_sq, steps):
        t.add_(1)
        m.lerp_(g, 1 - b1)
        v.mul_(b2).addcmul_(g, g, value=1 - b2)
        step_size = lr / (1 - b1 ** t)
        denom = v.sqrt() / torch.sqrt(1 - b2 ** t) + eps
        p.sub_(step_size * m / denom)


def _adam_scalar(x, g, m, v, t, h: dict):
    """Adam's step on one small tensor, out of place: ``(x, m, v, t)`` after it."""
    b1, b2 = h["betas"]
    m = torch.lerp(m, g, 1 - b1)
    v = v * b2 + (1 - b2) * g * g
    t = t + 1
    x = x - h["lr"] / (1 - b1 ** t) * m / (v.sqrt() / torch.sqrt(1 - b2 ** t) + h["eps"])
    return x, m, v, t


def _alpha_step(opt: dict, h: dict, budget: float, into: dict) -> Callable:
    """``alpha_of(penalty)``: α's dual step (Eq. α Lagrangian, its gradient in closed form,
    :func:`.losses.alpha_loss_grad`) taken out of place, the new state put ``into`` a
    dict, and the new α returned (no gradient), as the eager engine's ``tune_alpha``."""

    def alpha_of(penalty):
        g = losses.alpha_loss_grad(opt["log_alpha"], penalty, budget)
        la, m, v, t = _adam_scalar(opt["log_alpha"], g, opt["alpha_m"], opt["alpha_v"], opt["alpha_t"], h)
        into.update(log_alpha=la, alpha_m=m, alpha_v=v, alpha_t=t)
        return losses.alpha(la).detach()

    return alpha_of


def _adam_state(opt: torch.optim.Optimizer) -> tuple[list, list, list, list]:
    """The parameters of ``opt``'s single group and their Adam state tensors, created as
    ``torch.optim.Adam`` creates them if the optimiser has not stepped yet."""
    (group,) = opt.param_groups
    params, m, v, t = [], [], [], []
    for p in group["params"]:
        state = opt.state[p]
        if not state:
            dev = p.device if group.get("fused") or group.get("capturable") else torch.device("cpu")
            state["step"] = torch.zeros((), dtype=torch.float32, device=dev)
            state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        if state["step"].device != p.device:
            raise EngineUnavailable("the compiled engine needs the optimiser's step counters on the "
                                    "parameters' device (build the optimisers with fused=True)")
        params.append(p.detach())
        m.append(state["exp_avg"])
        v.append(state["exp_avg_sq"])
        t.append(state["step"])
    return params, m, v, t


def _hyper(opt: torch.optim.Optimizer) -> dict:
    (group,) = opt.param_groups
    if group["weight_decay"] or group["amsgrad"] or group.get("maximize"):
        raise EngineUnavailable("the compiled engine implements plain Adam only")
    return {"lr": float(group["lr"]), "betas": tuple(float(b) for b in group["betas"]), "eps": float(group["eps"])}


def _key(agent) -> tuple:
    return (type(agent).__name__, agent.conservative, agent.memory, agent.obs_dim, agent.action_dim, agent.S,
            repr(agent.cfg), str(agent.device),
            tuple((name, _hyper(getattr(agent, name))["lr"]) for name in agent._optimisers))


def _build(agent) -> Callable:
    """The pure update of ``agent``'s kind; ``agent`` is the template whose networks give
    the structure (every parameter is swapped in) and whose config gives the constants."""
    nets, cfg = agent.nets, agent.cfg
    names = _names(agent, _fb_layout(agent))
    fb_names, actor_names, target_names = names["fb"], names["actor"], names["targets"]
    buffers = dict(nets.named_buffers())  # constants (FB-stack's device anchor), read as they are
    h_fb, h_actor = _hyper(agent.fb_opt), _hyper(agent.actor_opt)
    conservative = agent.conservative != "none"
    h_alpha = _hyper(agent.alpha_opt) if conservative else None
    clip, polyak, budget = cfg.grad_clip, float(cfg.polyak), float(getattr(cfg, "conservative_budget", 0.0))

    def fb_fn(n, *args):
        loss, (context, out) = agent.fb_objective(n, *args)
        return loss, (_flat_context(context), out)

    def actor_fn(n, context, noise, seq):
        context = _full_context(context)
        if "pi_now" in context:  # π's memory embedding, taken again so that the actor's gradient reaches it
            context["pi_now"] = agent._pi_embeddings(n, seq)[:, :, -2]
        return agent.actor_objective(n, context, noise)

    def step(P: dict, T: dict, opt: dict, obs, action, next_obs, discount, r: dict, seq: dict | None = None) -> dict:
        def fb_loss(n):
            dual = {}  # α's new state leaves through the aux output
            loss, (context, out) = fb_fn(n, obs, action, next_obs, discount, seq, r,
                                         _alpha_step(opt, h_alpha, budget, dual))
            return loss, (context, out, dual)

        # element-wise clamp of F's, B's and the actor's gradients (Appendix G, VC-FB update
        # step; the reference's update_actor clamps the actor's too)
        context, out, dual = _grad_step(nets, P, T, opt, "fb", fb_names, actor_names, fb_loss, h_fb, clip=clip,
                                        constants=buffers)
        for k, v in dual.items():
            opt[k].copy_(v)
        pi_loss = _grad_step(nets, P, T, opt, "actor", actor_names, fb_names,
                             lambda n: _with_value(actor_fn(n, context, r["noise"], seq)), h_actor, clip=clip,
                             constants=buffers)
        _polyak_(T, P, target_names, polyak)
        out = {**out, "actor_loss": pi_loss}
        return {k: v.float().mean() for k, v in out.items()}

    return step


def _flat_context(context: dict) -> dict:
    """The actor's context with F's memory :class:`~.fb.Prefix` as plain tensors (what
    :func:`torch.func.grad_and_value` lets a step return beside its loss)."""
    f_pi = context["f_pi"]
    if isinstance(f_pi, Prefix):
        context = {**context, "f_pi": f_pi.obs, "f_pi_state": tuple(f_pi.state)}
    return context


def _full_context(context: dict) -> dict:
    """:func:`_flat_context` undone."""
    context = dict(context)
    if "f_pi_state" in context:
        context["f_pi"] = Prefix(tuple(context.pop("f_pi_state")), context["f_pi"])
    return context


def _compile(fn: Callable, device: torch.device) -> Callable:
    import torch._dynamo

    cfg = torch._dynamo.config
    for name in ("recompile_limit", "cache_size_limit"):  # a sweep meets many batch shapes
        if hasattr(cfg, name):
            setattr(cfg, name, max(getattr(cfg, name), 64))
    if hasattr(cfg, "allow_rnn"):  # let Dynamo trace nn.GRU modules (FB-M runs their unrolled form)
        cfg.allow_rnn = True
    if device.type == "cuda":  # CUDA graphs: one launch per update
        return torch.compile(fn, mode="reduce-overhead", fullgraph=True, dynamic=False)
    # the C++ wrapper calls the kernels without Python in between (measured: 9.6 against
    # 11-13 ms per update at the `default` Chapter 3 size, one thread; benchmarks/)
    return torch.compile(fn, fullgraph=True, dynamic=False, options={"cpp_wrapper": True})


@dataclass(frozen=True)
class Layout:
    """How an agent's tensors enter its pure step: ``groups`` maps a name to (the
    parameter-name prefixes one optimiser trains, that optimiser's attribute); ``targets``
    are the prefixes of the Polyak targets; ``scalars`` maps a name to (a small trained
    tensor's attribute, its optimiser's attribute: α, SAC's temperature); ``carried``
    are tensors the step updates in place (HILP's running feature mean)."""

    groups: dict[str, tuple[tuple[str, ...], str]]
    targets: tuple[str, ...]
    scalars: dict[str, tuple[str, str]] = field(default_factory=dict)
    carried: tuple[str, ...] = ()


def _polyak_(T: dict, P: dict, names, rate: float | Callable[[str], float]) -> None:
    """The Polyak averages, in place: each target ``T[k]`` of ``names`` moves to its online
    parameter (``k`` without ``_target``) by ``lerp`` with weight ``rate`` (a number, or a
    function of the target's name), as the eager agents' ``soft_update``."""
    for k in names:
        T[k].lerp_(P[k.replace("_target.", ".", 1)], rate(k) if callable(rate) else rate)


def _names(agent, layout: Layout) -> dict[str, list[str]]:
    """The parameter names each of ``layout``'s optimiser groups trains, and (``"targets"``)
    its Polyak targets', in the networks' order: the one place where a step and
    :meth:`Step.rebind` learn them from the layout's prefixes."""
    names = [n for n, _ in agent.nets.named_parameters()]
    out = {group: [n for n in names if n.startswith(prefixes)] for group, (prefixes, _) in layout.groups.items()}
    return out | {"targets": [n for n in names if n.startswith(layout.targets)]}


class Step:
    """A pure step bound to one agent's tensors, as ``step(P, T, opt, *inputs)`` reads them:
    ``P`` the trained parameters by name, ``T`` the targets, ``opt`` every optimiser's Adam
    state (``<group>_m``, ``_v``, ``_t``; a scalar's own value beside its ``<name>_m`` ...)
    and the carried tensors. :meth:`rebind` after loading a checkpoint. ``eager(*inputs)``
    trains the update eagerly instead, from the same draws, if compilation fails."""

    def __init__(self, agent, step: Callable, layout: Layout, eager: Callable):
        self.agent, self.fn, self.layout, self.eager = agent, step, layout, eager
        self.checked = False
        self.rebind()

    def rebind(self) -> None:
        a, lay = self.agent, self.layout
        named, names = dict(a.nets.named_parameters()), _names(a, lay)
        self.P = {k: p.detach() for k, p in named.items() if not k.startswith(lay.targets)}
        self.T = {k: p.detach() for k, p in named.items() if k.startswith(lay.targets)}
        opt = {}
        for group, (prefixes, attr) in lay.groups.items():
            params, m, v, t = _adam_state(getattr(a, attr))
            # the engine indexes parameters by name: the optimiser must hold them in the nets' order
            order = names[group]
            if [self.P[k].data_ptr() for k in order] != [p.data_ptr() for p in params]:
                raise EngineUnavailable(f"the {group} optimiser's parameters are not the networks' in order")
            opt |= {f"{group}_m": m, f"{group}_v": v, f"{group}_t": t}
        for name, (attr, opt_attr) in lay.scalars.items():
            _, (m,), (v,), (t,) = _adam_state(getattr(a, opt_attr))
            opt |= {attr: getattr(a, attr).detach(), f"{name}_m": m, f"{name}_v": v, f"{name}_t": t}
        for attr in lay.carried:
            opt[attr] = getattr(a, attr)
        self.opt = opt

    def __call__(self, *inputs) -> dict[str, torch.Tensor]:
        if self.checked:
            return self.fn(self.P, self.T, self.opt, *inputs)
        try:  # compilation happens at the first call; the draws are reused if it fails
            out = self.fn(self.P, self.T, self.opt, *inputs)
        except Exception as e:  # noqa: BLE001 - any compiler failure falls back, loudly
            _warn(f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
            self.agent.engine = "eager"
            self.agent._compiled = None
            metrics = self.eager(*inputs)
            return {k: v.detach().float().mean() for k, v in metrics.items()}
        self.checked = True
        return out


def _fb_layout(agent) -> Layout:
    scalars = {"alpha": ("log_alpha", "alpha_opt")} if agent.conservative != "none" else {}
    return Layout(groups={"fb": (("F.", "B."), "fb_opt"), "actor": (("actor.",), "actor_opt")},
                  targets=("F_target.", "B_target."), scalars=scalars)


def _fb_eager(agent) -> Callable:
    return lambda obs, action, next_obs, discount, r, seq=None: agent._update(obs, action, next_obs, discount, seq, r)


def _warn(why: str) -> None:
    warnings.warn(f"thesislib: the compiled training engine is unavailable ({why}); training eagerly",
                  RuntimeWarning, stacklevel=3)


def compiled_fb_step(agent) -> Step | None:
    """The compiled update for ``agent`` (an :class:`~.fb.FB`, FB-M or FB-stack), shared with
    every agent of the same kind, shapes and config in this process; None (with a
    one-line warning) where it cannot be built. ``THESISLIB_ENGINE=eager`` forces the
    eager engine without a warning (a user's explicit choice)."""
    return _shared_step(agent, _key(agent), _build, _fb_layout, _fb_eager(agent))


# --------------------------------------------------------------------------------------
# CQL (the offline baseline of Chapter 3)
# --------------------------------------------------------------------------------------
def _grad_step(nets, P, T, opt, group: str, keys: list, others: list, fn: Callable, h: dict, *,
               clip: float | None = None, constants: dict | None = None):
    """Adam on the parameters ``keys`` (optimiser ``group``) down the gradient of
    ``fn(nets) -> (per-seed loss, aux)``, with the ``others``, the targets and the
    ``constants`` (buffers) read as they are; ``clip`` clamps the gradient element-wise
    first. Returns ``aux``."""

    def loss_of(p):
        swapped = {**p, **{k: P[k] for k in others}, **T, **(constants or {})}
        loss, aux = torch.func.functional_call(nets, swapped, (fn,), strict=True)
        return loss.sum(), aux

    grads, (_, aux) = torch.func.grad_and_value(loss_of, has_aux=True)({k: P[k] for k in keys})
    g = [grads[k] for k in keys]
    if clip is not None:
        g = [x.clamp(-clip, clip) for x in g]
    adam_([P[k] for k in keys], g, opt[f"{group}_m"], opt[f"{group}_v"], opt[f"{group}_t"], **h)
    return aux


def _build_cql(agent) -> Callable:
    """The pure update of :class:`~.offline.CQL` (fixed α, the thesis's table): the critics'
    step of :meth:`~.offline.CQL.critic_objective`, the temperature's step (its gradient
    in closed form, ``-mean(log π + H_target)``), the actor's step of
    :meth:`~.offline.CQL.actor_objective` at the updated critics, then the Polyak target."""
    nets, cfg = agent.nets, agent.cfg
    if cfg.cql_lagrange:
        raise EngineUnavailable("the compiled CQL step implements the thesis's fixed α (cql_lagrange=False)")
    names = _names(agent, _cql_layout(agent))
    critic_names, actor_names, target_names = names["critic"], names["actor"], names["targets"]
    h_c, h_a, h_t = _hyper(agent.critic_opt), _hyper(agent.actor_opt), _hyper(agent.temperature_opt)
    polyak, H = float(cfg.cql_polyak), float(agent.target_entropy)

    def step(P: dict, T: dict, opt: dict, obs, action, next_obs, reward, gamma, r: dict) -> dict:
        S = obs.shape[0]
        fixed = torch.full((S,), float(cfg.cql_alpha), device=obs.device)

        out = _grad_step(nets, P, T, opt, "critic", critic_names, actor_names,
                         lambda n: agent.critic_objective(obs, action, next_obs, reward, gamma, r, lambda _: fixed,
                                                          opt["log_temperature"]), h_c)
        new = {}

        def temperature_of(log_pi):  # the temperature's step first, as the eager engine
            g = -(log_pi + H).mean(-1)  # d/d log T of losses.temperature_loss
            x, m, v, t = _adam_scalar(opt["log_temperature"], g, opt["temp_m"], opt["temp_v"], opt["temp_t"], h_t)
            new.update(log_temperature=x, temp_m=m, temp_v=v, temp_t=t)
            return x.exp().detach()

        def actor_loss(n):
            loss, a_out = agent.actor_objective(obs, r, temperature_of)
            return loss, (a_out, new)  # the temperature's new state leaves through the aux output

        a_out, new = _grad_step(nets, P, T, opt, "actor", actor_names, critic_names, actor_loss, h_a)
        for k, v in new.items():
            opt[k].copy_(v)
        _polyak_(T, P, target_names, polyak)
        return {k: v.float().mean() for k, v in {**out, **a_out}.items()}

    return step


def _cql_layout(agent) -> Layout:
    return Layout(groups={"critic": (("critic.",), "critic_opt"), "actor": (("actor.",), "actor_opt")},
                  targets=("critic_target.",), scalars={"temp": ("log_temperature", "temperature_opt")})


def compiled_cql_step(agent) -> Step | None:
    """The compiled update for a :class:`~.offline.CQL` agent, shared with every CQL agent
    of the same shapes and config in this process; None (with a one-line warning) where it
    cannot be built. ``THESISLIB_ENGINE=eager`` forces the eager engine without a warning."""
    return _shared_step(agent, ("CQL", agent.obs_dim, agent.action_dim, agent.S, repr(agent.cfg), str(agent.device)),
                        _build_cql, _cql_layout, agent._update)


def _with_value(loss: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A loss with its own value as the aux output (what a step reports of it)."""
    return loss, loss.detach()


def _build_td3(agent) -> Callable:
    """The pure update of :class:`~.offline.TD3`: the critics' step of
    :meth:`~.offline.TD3.critic_objective`, the actor's of
    :meth:`~.offline.TD3.actor_objective` when ``actor_step`` (every ``td3_actor_delay``
    updates; a Python flag, so a delayed TD3 compiles two variants), then the targets."""
    nets, cfg = agent.nets, agent.cfg
    names = _names(agent, _td3_layout(agent))
    critic, actor = names["critic"], names["actor"]
    h_c, h_a, polyak = _hyper(agent.critic_opt), _hyper(agent.actor_opt), float(cfg.polyak)

    def step(P: dict, T: dict, opt: dict, obs, action, next_obs, reward, gamma, r: dict, actor_step: bool) -> dict:
        out = _grad_step(nets, P, T, opt, "critic", critic, actor,
                         lambda n: agent.critic_objective(obs, action, next_obs, reward, gamma, r), h_c)
        if actor_step:
            out["actor_loss"] = _grad_step(nets, P, T, opt, "actor", actor, critic,
                                           lambda n: _with_value(agent.actor_objective(obs, r)),
                                           h_a)
        _polyak_(T, P, [k for k in T if actor_step or k.startswith("critic_target.")], polyak)
        return {k: v.float().mean() for k, v in out.items()}

    return step


def _td3_layout(agent) -> Layout:
    targets = ("critic_target.", "actor_target.") if agent.cfg.td3_target_actor else ("critic_target.",)
    return Layout(groups={"critic": (("critic.",), "critic_opt"), "actor": (("actor.",), "actor_opt")},
                  targets=targets)


def compiled_td3_step(agent) -> Step | None:
    """The compiled update for a :class:`~.offline.TD3` agent (shared per shapes and config)."""
    return _shared_step(agent, ("TD3", agent.obs_dim, agent.action_dim, agent.S, repr(agent.cfg), str(agent.device)),
                        _build_td3, _td3_layout, agent._update)


def _build_gciql(agent) -> Callable:
    """The pure update of :class:`~.offline.GCIQL`: the value's expectile step of
    :meth:`~.offline.GCIQL.value_objective`, the actor's AWR step of
    :meth:`~.offline.GCIQL.actor_objective` at the advantage from before it, the target."""
    nets, cfg = agent.nets, agent.cfg
    names = _names(agent, _gciql_layout(agent))
    value, actor = names["value"], names["actor"]
    h_v, h_a, polyak = _hyper(agent.value_opt), _hyper(agent.actor_opt), float(cfg.polyak)

    def step(P: dict, T: dict, opt: dict, obs, action, next_obs, discount, future_obs, r: dict) -> dict:
        context, out = _grad_step(nets, P, T, opt, "value", value, actor,
                                  lambda n: agent.value_objective(obs, next_obs, discount, future_obs, r), h_v)
        out["actor_loss"] = _grad_step(nets, P, T, opt, "actor", actor, value,
                                       lambda n: _with_value(agent.actor_objective(obs, action, context)), h_a)
        _polyak_(T, P, T, polyak)
        return {k: v.float().mean() for k, v in out.items()}

    return step


def _gciql_layout(agent) -> Layout:
    return Layout(groups={"value": (("value.",), "value_opt"), "actor": (("actor.",), "actor_opt")},
                  targets=("value_target.",))


def compiled_gciql_step(agent) -> Step | None:
    """The compiled update for a :class:`~.offline.GCIQL` agent (shared per shapes and config)."""
    return _shared_step(agent, ("GCIQL", agent.obs_dim, agent.action_dim, agent.S, repr(agent.cfg),
                                str(agent.device)), _build_gciql, _gciql_layout, agent._update)


def uncompiled_offline_step(agent) -> Step:
    """The pure step of a CQL, TD3 or GC-IQL agent run without compilation (tests)."""
    build, layout = {"CQL": (_build_cql, _cql_layout), "TD3": (_build_td3, _td3_layout),
                     "GCIQL": (_build_gciql, _gciql_layout)}[type(agent).__name__]
    return Step(agent, build(agent), layout(agent), agent._update)


# --------------------------------------------------------------------------------------
# Successor features: SF-LAP, VC-SF and HILP (Chapters 3-4)
# --------------------------------------------------------------------------------------
def _build_sf(agent) -> Callable:
    """The pure update of :class:`~.sf.SF`: ψ's and φ's gradient of
    :meth:`~.sf.SF.sf_objective` (VC-SF's α dual step first), the element-wise clamp and
    Adam on each, HILP's running feature mean, the actor's step of
    :meth:`~.sf.SF.actor_objective` at the updated ψ, then the Polyak / EMA targets."""
    nets, cfg = agent.nets, agent.cfg
    names = _names(agent, _sf_layout(agent))
    psi_names, phi_names, actor_names, target_names = names["psi"], names["phi"], names["actor"], names["targets"]
    h_psi, h_phi, h_actor = _hyper(agent.psi_opt), _hyper(agent.phi_opt), _hyper(agent.actor_opt)
    h_alpha = _hyper(agent.alpha_opt) if agent.conservative != "none" else None
    hilp = agent.features_kind == "hilp"
    clip, budget = cfg.grad_clip, float(cfg.conservative_budget)
    rate = {"psi_target.": float(cfg.polyak), "phi_target.": float(cfg.hilp_polyak)}

    def step(P: dict, T: dict, opt: dict, obs, action, next_obs, discount, future_obs, r: dict) -> dict:
        actor_p = {k: P[k] for k in actor_names}

        def objective(sf_p):
            dual = {}
            alpha_of = _alpha_step(opt, h_alpha, budget, dual)

            loss, (context, out, mean) = torch.func.functional_call(
                nets, {**sf_p, **actor_p, **T},
                (lambda n: agent.sf_objective(obs, action, next_obs, discount, future_obs, r, alpha_of,
                                              opt["phi_mean"] if hilp else None),), strict=True)
            return loss, (context, out, mean if hilp else loss.detach(), dual)  # aux holds tensors only

        sf_p = {k: P[k] for k in (*psi_names, *phi_names)}
        grads, (_, (context, out, mean, dual)) = torch.func.grad_and_value(objective, has_aux=True)(sf_p)
        for group, h in (("psi", h_psi), ("phi", h_phi)):
            keys = psi_names if group == "psi" else phi_names
            g = [grads[k] for k in keys]
            if clip is not None:  # element-wise clamp of ψ's and φ's gradients
                g = [x.clamp(-clip, clip) for x in g]
            adam_([P[k] for k in keys], g, opt[f"{group}_m"], opt[f"{group}_v"], opt[f"{group}_t"], **h)
        for k, v in dual.items():
            opt[k].copy_(v)
        if hilp:
            opt["phi_mean"].copy_(mean)

        pi_loss = _grad_step(nets, P, T, opt, "actor", actor_names, (*psi_names, *phi_names),
                             lambda n: _with_value(agent.actor_objective(context, r["noise"])), h_actor)
        _polyak_(T, P, target_names, lambda k: rate[k[:k.index(".") + 1]])
        return {k: v.float().mean() for k, v in {**out, "actor_loss": pi_loss}.items()}

    return step


def _sf_layout(agent) -> Layout:
    scalars = {"alpha": ("log_alpha", "alpha_opt")} if agent.conservative != "none" else {}
    return Layout(groups={"psi": (("psi.",), "psi_opt"), "phi": (("phi.",), "phi_opt"),
                          "actor": (("actor.",), "actor_opt")},
                  targets=("psi_target.", "phi_target."), scalars=scalars,
                  carried=("phi_mean",) if agent.features_kind == "hilp" else ())


def compiled_sf_step(agent) -> Step | None:
    """The compiled update for an :class:`~.sf.SF` agent (SF-LAP, VC-SF, HILP), shared
    with every agent of the same kind, shapes and config in this process; None (with a
    one-line warning) where it cannot be built. ``THESISLIB_ENGINE=eager`` forces the
    eager engine without a warning."""
    return _shared_step(agent, ("SF", agent.features_kind, agent.conservative, agent.obs_dim, agent.action_dim,
                                agent.S, repr(agent.cfg), str(agent.device)), _build_sf, _sf_layout, agent._update)


def uncompiled_sf_step(agent) -> Step:
    """The SF agents' pure step run without compilation (tests)."""
    return Step(agent, _build_sf(agent), _sf_layout(agent), agent._update)


def _shared_step(agent, key: tuple, build: Callable, layout: Callable, eager: Callable) -> Step | None:
    """The compiled step of ``key`` (built from ``agent`` as its template once per process),
    bound to ``agent``; None, with a one-line warning, where it cannot be built."""
    if os.environ.get("THESISLIB_ENGINE", "").lower() == "eager":
        return None
    try:
        if key not in _STEPS:
            _STEPS[key] = (agent, _compile(build(agent), agent.device))
        return Step(agent, _STEPS[key][1], layout(agent), eager)
    except Exception as e:  # noqa: BLE001
        _warn(f"{type(e).__name__}: {e}")
        return None


def uncompiled_fb_step(agent) -> Step:
    """The engine's pure step run without compilation (tests: it isolates the compiler),
    with the GRU in the unrolled form the compiler sees."""
    pure = _build(agent)

    def step(*args):
        with unroll_gru():
            return pure(*args)

    return Step(agent, step, _fb_layout(agent), _fb_eager(agent))


__all__ = ["EngineUnavailable", "Layout", "Step", "adam_", "compiled_fb_step", "uncompiled_fb_step",
           "compiled_cql_step", "compiled_td3_step", "compiled_gciql_step", "uncompiled_offline_step",
           "compiled_sf_step", "uncompiled_sf_step"]
