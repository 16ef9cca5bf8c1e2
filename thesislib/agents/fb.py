"""Forward-backward representations and their conservative variants (Chapter 3).

One agent, :class:`FB`, with the conservative penalty as an option rather than a copy:

==================  =====================================================================
``conservative``    method
==================  =====================================================================
``"none"``          FB (Touati & Ollivier 2021; Touati et al. 2023)
``"value"``         VC-FB, Eq. (VC-FB loss): suppress ``F(s, a, z)^T z`` at OOD actions
``"measure"``       MC-FB, Eq. (MC-FB loss): suppress ``F(s, a, z)^T B(s_+)``
``"directed"``      DVC-FB, Eq. (DVC-FB loss), Appendix C: VC-FB with ``z = B(s_g)``,
                    ``s_g ~ D`` (not in the reference code)
==================  =====================================================================

Architecture and update follow Appendix C and the reference code (``../shared/SPEC.md``):
F = two preprocessors, ``(s, a)`` and ``(s, z)``, whose concatenation feeds twin heads;
B normalised to norm sqrt(d) with the orthonormality regulariser; an actor with
target-policy smoothing and clipped double-Q; Polyak targets for F and B (no target
actor); z drawn from the mixture of Appendix C "Task sampling distribution"; gradients of
F and B clamped element-wise to [-1, 1]. Every network carries a leading seed dimension
(:mod:`.networks`), so one :class:`FB` trains ``len(seeds)`` independent runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import torch
from torch import nn

from . import losses
from .base import AgentConfigError, StackedAgent, mean_metrics, noisy_action
from .networks import StackedMLP, TwinHeads, normalise_rows

Conservative = Literal["none", "value", "measure", "directed"]
CONSERVATIVE = ("none", "value", "measure", "directed")


class ForwardNet(nn.Module):
    """``F(s, a, z)``: preprocessors of ``(s, a)`` and ``(s, z)`` -> twin heads -> ``S x 2 x n x d``."""

    def __init__(self, obs_dim: int, action_dim: int, d: int, cfg, gens, device):
        super().__init__()
        pre = dict(input_norm=True, output_activation="relu", device=device)
        self.sa = StackedMLP(obs_dim + action_dim, cfg.preprocessor_hidden, cfg.preprocessor_out, gens, **pre)
        self.sz = StackedMLP(obs_dim + d, cfg.preprocessor_hidden, cfg.preprocessor_out, gens, **pre)
        self.heads = TwinHeads(2 * cfg.preprocessor_out, cfg.forward_hidden, d, gens, device=device)

    def embed_sz(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.sz(torch.cat([obs, z], -1))

    def from_sz(self, obs: torch.Tensor, action: torch.Tensor, h_sz: torch.Tensor) -> torch.Tensor:
        """F with a precomputed ``(s, z)`` embedding (broadcast over action samples)."""
        h_sa = self.sa(torch.cat([obs, action], -1))
        return self.heads(torch.cat([h_sa, h_sz.expand_as(h_sa)], -1))

    def forward(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.from_sz(obs, action, self.embed_sz(obs, z))


class BackwardNet(nn.Module):
    """``B(s)``, scaled to norm sqrt(d) (Appendix C)."""

    def __init__(self, obs_dim: int, d: int, cfg, gens, device):
        super().__init__()
        self.net = StackedMLP(obs_dim, cfg.backward_hidden, d, gens, input_norm=True, device=device)
        self.radius = math.sqrt(d)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return normalise_rows(self.net(obs), self.radius)


class Actor(nn.Module):
    """``π(s, z)``: preprocessors of ``s`` and ``(s, z)`` -> MLP -> tanh (Appendix C)."""

    def __init__(self, obs_dim: int, action_dim: int, d: int, cfg, gens, device):
        super().__init__()
        pre = dict(input_norm=True, output_activation="relu", device=device)
        self.s = StackedMLP(obs_dim, cfg.preprocessor_hidden, cfg.preprocessor_out, gens, **pre)
        self.sz = StackedMLP(obs_dim + d, cfg.preprocessor_hidden, cfg.preprocessor_out, gens, **pre)
        self.head = StackedMLP(2 * cfg.preprocessor_out, cfg.actor_hidden, action_dim, gens,
                               input_norm=False, output_activation="tanh", device=device)

    def forward(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.s(obs), self.sz(torch.cat([obs, z], -1))], -1))


def _q(F: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """``F^T z`` per head: ``S x 2 x ... x d`` with ``z`` ``S x ... x d`` -> ``S x 2 x ...``."""
    return (F * z.unsqueeze(1)).sum(-1)


def action_samples(agent, obs, next_obs, z) -> tuple[torch.Tensor, torch.Tensor]:
    """The maximum-value approximator's action samples, Eq. (logsumexp Q).

    Returns ``(states, actions)`` of shape ``S x K x n x .``: ``thesis`` draws N
    uniform actions, N policy actions at s and N policy actions at s' (all
    evaluated at s, as the thesis's equation and CQL's code do); ``reference``
    draws 3N uniform, N at s, N at s' evaluated at s' (as the zero-shot-rl code).
    ``agent`` needs ``cfg``, ``actor``, ``rand``/``randn`` and ``action_dim`` (FB and USF have them).
    """
    cfg, N = agent.cfg, agent.cfg.ood_action_samples
    S, n, _ = obs.shape
    ref = cfg.penalty_samples == "reference"
    n_unif = 3 * N if ref else N
    unif = agent.rand(n_unif, n, agent.action_dim) * 2 - 1  # S x N x n x a
    rep = lambda x, k: x.unsqueeze(1).expand(S, k, *x.shape[1:])  # noqa: E731
    with torch.no_grad():
        noise = agent.randn(2 * N, n, agent.action_dim)
        a_s = noisy_action(agent.actor(rep(obs, N), rep(z, N)), noise[:, :N], cfg.policy_noise_std,
                           cfg.policy_noise_clip)
        a_next = noisy_action(agent.actor(rep(next_obs, N), rep(z, N)), noise[:, N:], cfg.policy_noise_std,
                              cfg.policy_noise_clip)
    actions = torch.cat([unif, a_s, a_next], 1)
    states = torch.cat([rep(obs, n_unif + N), rep(next_obs if ref else obs, N)], 1)
    return states, actions


class FB(StackedAgent):
    """FB, VC-FB, MC-FB or DVC-FB (``conservative``), for ``len(seeds)`` seeds at once.

    ``cfg`` is a :class:`thesislib.presets.FBConfig` already resolved for the domain
    (``cfg.d``, ``cfg.discount``; see :func:`thesislib.agents.for_domain`).
    """

    _modules = ("F", "B", "actor", "F_target", "B_target")
    _optimisers = ("fb_opt", "actor_opt")

    def __init__(self, obs_dim: int, action_dim: int, cfg, *, conservative: Conservative = "none",
                 seeds: Sequence[int] = (0,), device="cpu"):
        super().__init__(obs_dim, action_dim, seeds=seeds, device=device)
        if conservative not in CONSERVATIVE:
            raise AgentConfigError(f"conservative must be one of {CONSERVATIVE}, not {conservative!r}")
        if cfg.penalty_samples not in ("thesis", "reference"):
            raise AgentConfigError(f"penalty_samples must be 'thesis' or 'reference', not {cfg.penalty_samples!r}")
        self.cfg, self.conservative, self.d = cfg, conservative, int(cfg.d)
        g, dev = self.generators, self.device
        self.F = ForwardNet(obs_dim, action_dim, self.d, cfg, g, dev)
        self.B = BackwardNet(obs_dim, self.d, cfg, g, dev)
        self.actor = Actor(obs_dim, action_dim, self.d, cfg, g, dev)
        self.F_target = ForwardNet(obs_dim, action_dim, self.d, cfg, g, dev)
        self.B_target = BackwardNet(obs_dim, self.d, cfg, g, dev)
        self.F_target.load_state_dict(self.F.state_dict())
        self.B_target.load_state_dict(self.B.state_dict())
        for p in [*self.F_target.parameters(), *self.B_target.parameters()]:
            p.requires_grad_(False)
        fused = dict(fused=True)  # one kernel per step for all parameters (CPU and CUDA)
        self.fb_opt = torch.optim.Adam(self.parameters_of("F", "B"), lr=cfg.lr, **fused)
        actor_lr = cfg.lr if conservative == "none" else cfg.actor_lr_conservative
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=actor_lr, **fused)
        if conservative != "none":
            self.log_alpha = torch.zeros(self.S, device=dev, requires_grad=True)
            self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.alpha_lr)
            self._optimisers = (*self._optimisers, "alpha_opt")
            self._tensors = ("log_alpha",)
        self._amp = bool(cfg.amp)

    # ------------------------------------------------------------------ z sampling
    def sample_z(self, obs: torch.Tensor) -> torch.Tensor:
        """Appendix C, task sampling distribution: uniform on the sqrt(d) sphere, each
        replaced with probability ``z_mix_ratio`` by B(s) of a shuffled batch state."""
        S, n, _ = obs.shape
        z = normalise_rows(self.randn(n, self.d), math.sqrt(self.d))
        mix = self.rand(n) < self.cfg.z_mix_ratio
        perm = self.randperm(n)
        with torch.no_grad():
            zb = self.B(torch.gather(obs, 1, perm.unsqueeze(-1).expand_as(obs)))
        return torch.where(mix.unsqueeze(-1), zb, z)

    # ------------------------------------------------------------------ update
    def update(self, batch, step: int = 0) -> dict[str, float]:
        """One gradient step of F, B (+ α) and the actor on a ``S x n`` batch (Algorithm VC-FB)."""
        b = self.batch_tensors(batch)
        metrics = self._update(b["obs"], b["action"], b["next_obs"], b["discount"])
        return mean_metrics(metrics)

    def _autocast(self):
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self._amp)

    def _update(self, obs, action, next_obs, discount) -> dict[str, torch.Tensor]:
        cfg = self.cfg
        S, n, _ = obs.shape
        z = self.sample_z(obs)
        noise = self.randn(2, n, self.action_dim)  # target-policy and actor smoothing noise
        with self._autocast():
            # ---- FB update, Eq. (FB loss)
            with torch.no_grad():
                next_a = noisy_action(self.actor(next_obs, z), noise[:, 0], cfg.policy_noise_std,
                                      cfg.policy_noise_clip)
                tF = self.F_target(next_obs, next_a, z)  # S x 2 x n x d
                tB = self.B_target(next_obs)  # S x n x d
                tM = torch.minimum(*(tF @ tB.unsqueeze(1).transpose(-2, -1)).float().unbind(1))  # S x n x n
            h_sz = self.F.embed_sz(obs, z)
            Fo = self.F.from_sz(obs, action, h_sz)  # S x 2 x n x d
            Bn = self.B(next_obs)  # S x n x d
            M = (Fo @ Bn.unsqueeze(1).transpose(-2, -1)).float()  # S x 2 x n x n
            gamma = (cfg.discount * discount).unsqueeze(1)  # S x 1 x n
            fb = losses.fb_measure_loss(M, tM.unsqueeze(1), gamma).sum(1)  # S
            orth = losses.orthonormality_loss(Bn.float())  # S
            loss = fb + cfg.orthonormality_coef * orth
            out = {"fb_loss": fb, "orth_loss": orth}
            # ---- conservative update, Eq. (logsumexp), (α Lagrangian)
            if self.conservative != "none":
                penalty = self._penalty(obs, action, next_obs, z, Fo, h_sz, Bn, M)
                alpha = self.tune_alpha(penalty, cfg.conservative_budget)
                loss = loss + alpha * penalty
                out |= {"penalty": penalty.detach(), "alpha": alpha}
        self.fb_opt.zero_grad(set_to_none=True)
        loss.sum().backward()
        if cfg.grad_clip is not None:  # element-wise clamp (Appendix G, VC-FB update step)
            grads = [p.grad for p in self.fb_opt.param_groups[0]["params"] if p.grad is not None]
            torch._foreach_clamp_min_(grads, -cfg.grad_clip)
            torch._foreach_clamp_max_(grads, cfg.grad_clip)
        self.fb_opt.step()

        # ---- actor update: maximise min(F_1^T z, F_2^T z)
        with self._autocast():
            a = noisy_action(self.actor(obs, z), noise[:, 1], cfg.policy_noise_std, cfg.policy_noise_clip)
            Q = _q(self.F.from_sz(obs, a, h_sz.detach()).float(), z)  # S x 2 x n
            pi_loss = losses.actor_loss(Q[:, 0], Q[:, 1])  # S
        params = list(self.actor.parameters())
        grads = torch.autograd.grad(pi_loss.sum(), params)  # no gradient into F's weights
        for p, g in zip(params, grads):
            p.grad = g
        self.actor_opt.step()

        # ---- Polyak targets
        with torch.no_grad():
            for tgt, src in ((self.F_target, self.F), (self.B_target, self.B)):
                torch._foreach_lerp_(list(tgt.parameters()), list(src.parameters()), cfg.polyak)
        out |= {"actor_loss": pi_loss.detach(), "q": torch.minimum(*_q(Fo.detach().float(), z).unbind(1)).mean(-1)}
        return out

    def _penalty(self, obs, action, next_obs, z, Fo, h_sz, Bn, M) -> torch.Tensor:
        """The conservative penalty of the chosen variant, summed over the two heads (``S``)."""
        S, n, _ = obs.shape
        if self.conservative == "directed":  # z = B(s_g), s_g ~ D (Eq. DVC-FB loss)
            with torch.no_grad():
                perm = self.randperm(n)
                z = self.B(torch.gather(next_obs, 1, perm.unsqueeze(-1).expand_as(next_obs)))
            h_sz = self.F.embed_sz(obs, z)
            Fo = self.F.from_sz(obs, action, h_sz)
        states, actions = action_samples(self, obs, next_obs, z)
        K = actions.shape[1]
        if self.cfg.penalty_samples == "reference":
            h = self.F.embed_sz(states.reshape(S, K * n, -1), z.repeat(1, K, 1))
        else:
            h = h_sz.repeat(1, K, 1)
        Fk = self.F.from_sz(states.reshape(S, K * n, -1), actions.reshape(S, K * n, -1), h)
        Fk = Fk.reshape(S, 2, K, n, self.d)
        if self.cfg.penalty_samples == "reference":  # the reference also puts the data actions in the logsumexp
            Fk = torch.cat([Fk, Fo.unsqueeze(2).expand(S, 2, self.cfg.ood_action_samples, n, self.d)], 2)
        if self.conservative == "measure":
            Bt = Bn.unsqueeze(1).unsqueeze(1).transpose(-2, -1)  # S x 1 x 1 x d x n
            q_samples = (Fk @ Bt).float().flatten(-2)  # S x 2 x K x n*n
            q_data = M.flatten(-2)  # S x 2 x n*n
        else:
            q_samples = _q(Fk.float(), z.unsqueeze(1))  # S x 2 x K x n
            q_data = _q(Fo.float(), z)  # S x 2 x n
        return losses.conservative_penalty(q_samples, q_data).sum(1)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def act(self, obs, task, eval: bool = True) -> torch.Tensor:
        o = self.tensor(obs, self.obs_dim, "obs")
        mu = self.actor(o, self.task_tensor(task, o.shape[1]))
        if eval:
            return mu
        return noisy_action(mu, self.randn(*mu.shape[1:]), self.cfg.policy_noise_std, self.cfg.policy_noise_clip)

    @torch.no_grad()
    def infer_task(self, obs, rewards) -> torch.Tensor:
        """``z = sqrt(d) normalise(E[r B(s)])`` from reward-labelled states (Chapter 3
        preliminaries); ``obs`` ``n x obs_dim`` (or per seed), ``rewards`` ``n``."""
        o = self.tensor(obs, self.obs_dim, "obs")
        r = torch.as_tensor(rewards, dtype=torch.float32, device=self.device).reshape(-1, o.shape[1])
        return losses.fb_task(self.B(o), r.expand(self.S, -1))

    @torch.no_grad()
    def infer_task_from_goal(self, goal_obs) -> torch.Tensor:
        """``z = B(g)`` for a goal state (the maze protocol of the reference code)."""
        return self.B(self.goal_tensor(goal_obs))[:, 0]

    @torch.no_grad()
    def q_value(self, obs, action, task) -> torch.Tensor:
        """Predicted ``Q = min(F_1, F_2)^T z`` (``S x n``): the overestimation figure's y-axis."""
        o = self.tensor(obs, self.obs_dim, "obs")
        a = self.tensor(action, self.action_dim, "action")
        z = self.task_tensor(task, o.shape[1])
        return torch.minimum(*_q(self.F(o, a, z), z).unbind(1))
