"""Universal successor features (USF) with learned features, and VC-SF (Chapters 3-4).

One agent, :class:`SF`, with the feature map and the conservative penalty as options:

===========  ================  ==========================================================
name         ``features``      ``conservative``
===========  ================  ==========================================================
``sf_lap``   ``"laplacian"``   ``"none"``: USF with Laplacian-eigenfunction features
``vcsf``     ``"laplacian"``   ``"value"``: value-conservative USF (Appendix C, "Value
                               Conservative Universal Successor Features")
``hilp``     ``"hilp"``        ``"none"``: USF with Hilbert (HILP) features (Park et al. 2024)
===========  ================  ==========================================================

What follows Appendix C "Universal Successor Features" and the reference code (SPEC
"Baselines"):

* ψ(s, a, z) has FB's F architecture (:class:`~.fb.ForwardNet`: (s, a) and (s, z)
  preprocessors, twin heads) and the actor is FB's (:class:`~.fb.Actor`), with
  target-policy smoothing. ψ is trained on Eq. (USF loss) in its Q form,
  ``(ψ(s,a,z)^T z - φ(s')^T z - γ min_k ψ̄_k(s', π_z(s'), z)^T z)^2`` summed over the two
  heads (clipped double-Q as the reference SF agent of controllable_agent and zero-shot-rl
  does), with a Polyak target ψ̄ (no target actor); ψ's and φ's gradients are clamped
  element-wise like FB's (zero-shot-rl clamps both).
* z is drawn from FB's mixture (Appendix C, "Task sampling distribution") with B(s)
  replaced by the features: uniform on the √d sphere, each replaced with probability
  ``z_mix_ratio`` by √d-normalised φ(s') of a shuffled batch state (``sf_z_whiten``: the
  reference code's φ(s')Σ⁻¹ instead).
* Task inference, Eq. (USF task inference): least squares of the rewards on φ
  (:func:`~.losses.sf_task`), scaled to norm √d as the policies were trained on that
  sphere (as the reference does); from a goal, z = √d-normalised φ(g).
* ``"laplacian"`` (SF-LAP): φ: obs -> ``backward_hidden`` -> d, normalised to norm √d,
  trained with Appendix C's Laplacian loss (:func:`~.losses.laplacian_loss` plus
  :func:`~.losses.orthonormality_loss` of φ(s)) by its own Adam (``sf_feature_lr`` =
  5e-4, SPEC). The thesis writes the smoothness term with a squared norm; the reference
  code averages over the d coordinates too (a factor d smaller).
* ``"hilp"``: two φ networks (obs -> 512 LayerNorm+Tanh -> 512 ReLU -> d, evaluated as one
  twin-head module) with EMA targets (0.005); V_k(s, g) = -||φ_k(s) - φ_k(g)||, reward
  -1 until s = g, IQL's expectile loss (0.5) with HIQL's clipped double-V target; goals
  a Geometric(1 - 0.99) future state of the episode (``batch.future_obs``, so the agent's
  :attr:`future_gamma` is set) replaced by a random batch state with probability 0.375.
  The successor features use the first network's φ minus its running mean ("centred",
  momentum 0.005), a checkpointed tensor.
* ``"value"`` (VC-SF): the VC-FB penalty with ``F^T z`` replaced by ``ψ^T z``: the
  logsumexp over the maximum-value approximator's action samples
  (:func:`~.fb.action_samples`) minus Q at the dataset actions
  (:func:`~.losses.conservative_penalty`), α by Lagrangian dual descent against
  ``conservative_budget`` (:func:`~.losses.alpha_loss`), and the conservative actor
  learning rate.

Every network carries a leading seed dimension (:mod:`.networks`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from ..nets import soft_update
from . import losses
from .base import AgentConfigError, Nets, StackedAgent, mean_metrics, noisy_action
from .fb import Actor, BackwardNet, ForwardNet, _q, action_samples, penalty_draws
from .networks import TwinHeads, normalise_rows


@dataclass(frozen=True)
class USFConfig:
    """The universal-successor-feature baselines SF-LAP and VC-SF (Appendix C "Universal Successor Features")."""

    laplacian_reduction: str = "mean"
    """SF-LAP's smoothness term averaged over the d features ("mean", the reference code's)
    or summed ("sum", the norm as the thesis writes it); see :func:`~thesislib.agents.losses.laplacian_loss`."""
    sf_feature_lr: float = 5e-4
    """Adam learning rate of the feature map φ (SF-LAP and HILP): 5 x lr in the reference code (SPEC)."""
    sf_z_whiten: bool = False
    """False: z of the task-sampling mixture is √d-normalised φ(s') of a shuffled batch
    state, as FB's B(s) (the thesis: "identical to FB's"); True: φ(s')Σ⁻¹ with Σ the
    batch covariance of φ, as the reference SF code does."""
    sf_goal_z: str = "relative"
    """How SF-LAP and HILP are told a goal (the maze): "relative", z = √d normalise(φ(g) -
    φ(s)) recomputed at every step (the reference code, which made the thesis's numbers), or
    "goal", z = √d normalise(φ(g)) once per episode, as FB's z = B(g)."""


@dataclass(frozen=True)
class HILPConfig:
    """HILP's features and value (Park et al. 2024; Appendix C, SPEC)."""

    hilp_hidden: tuple[int, ...] = (512, 512)
    """HILP's φ networks: obs -> 512 (LayerNorm + Tanh) -> 512 ReLU -> d (SPEC)."""
    hilp_discount: float = 0.98
    """Discount of HILP's goal-conditioned value V(s, g) = -||φ(s) - φ(g)|| (reference: 0.98)."""
    hilp_sf_loss: str = "scalar"
    """HILP's successor-feature TD loss: "scalar" (ψ^T z, the thesis's Eq. (USF loss)) or
    "vector" (ψ itself, :func:`~thesislib.agents.losses.sf_vector_loss`)."""
    hilp_reference_domains: tuple[str, ...] = ("walker", "cheetah")
    """Domains where HILP takes the reference code's settings, which made the thesis's HILP
    numbers there: value discount ``hilp_discount_reference`` and the "vector" loss."""
    hilp_discount_reference: float = 0.96
    """HILP's value discount on ``hilp_reference_domains``."""
    hilp_expectile: float = 0.5
    """Expectile of HILP's value regression."""
    hilp_polyak: float = 0.005
    """EMA coefficient of HILP's target φ networks (SPEC)."""
    hilp_goal_future: float = 0.99
    """HILP's goals: a Geometric(1 - 0.99) future state of the same episode ..."""
    hilp_random_goal: float = 0.375
    """... replaced by a random dataset state with this probability (SPEC)."""
    hilp_mean_momentum: float = 0.005
    """Momentum of the running mean subtracted from φ ("centred" features, SPEC)."""

Features = Literal["laplacian", "hilp"]
FEATURES = ("laplacian", "hilp")
SF_CONSERVATIVE = ("none", "value")


class HilbertFeatures(nn.Module):
    """HILP's two feature networks φ_1, φ_2 (obs -> ``hilp_hidden`` -> d, first layer
    LayerNorm + Tanh) as one twin-head module: ``S x n x obs`` -> ``S x 2 x n x d``."""

    def __init__(self, obs_dim: int, d: int, cfg, gens, device):
        super().__init__()
        self.net = TwinHeads(obs_dim, cfg.hilp_hidden, d, gens, input_norm=True, device=device)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


def _gather_rows(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``x[k, index[k]]`` for every seed k (``x`` is ``S x n x dim``, ``index`` ``S x m``)."""
    return torch.gather(x, 1, index.unsqueeze(-1).expand(*index.shape, x.shape[-1]))


class SF(StackedAgent):
    """SF-LAP, HILP or VC-SF (``features``, ``conservative``) for ``len(seeds)`` seeds.

    ``cfg`` is a :class:`thesislib.agents.FBConfig` resolved for the domain
    (:func:`thesislib.agents.for_domain`). With HILP features the training batches must
    carry ``future_obs`` drawn with ``future_gamma``.
    """

    #: evaluated on every task at once (:func:`thesislib.evaluation.rollout_tasks`)
    batched_tasks = True

    _compiled_step = "compiled_sf_step"

    def __init__(self, obs_dim: int, action_dim: int, cfg, *, features: Features = "laplacian",
                 conservative: str = "none", seeds: Sequence[int] = (0,), device="cpu"):
        super().__init__(obs_dim, action_dim, seeds=seeds, device=device)
        if features not in FEATURES:
            raise AgentConfigError(f"features must be one of {FEATURES}, not {features!r}")
        if conservative not in SF_CONSERVATIVE:
            raise AgentConfigError(f"successor features support conservative in {SF_CONSERVATIVE} "
                                   f"(no measure-conservative USF exists, Appendix C), not {conservative!r}")
        if getattr(cfg, "sf_goal_z", "relative") not in ("relative", "goal"):
            raise AgentConfigError(f"sf_goal_z must be 'relative' or 'goal', not {cfg.sf_goal_z!r}")
        if getattr(cfg, "hilp_sf_loss", "scalar") not in ("scalar", "vector"):
            raise AgentConfigError(f"hilp_sf_loss must be 'scalar' or 'vector', not {cfg.hilp_sf_loss!r}")
        if cfg.penalty_samples not in ("thesis", "reference"):
            raise AgentConfigError(f"penalty_samples must be 'thesis' or 'reference', not {cfg.penalty_samples!r}")
        self.cfg, self.features_kind, self.conservative, self.d = cfg, features, conservative, int(cfg.d)
        #: γ of the geometric future observations the batches must carry (None: not needed)
        self.future_gamma: float | None = float(cfg.hilp_goal_future) if features == "hilp" else None
        g, dev = self.generators, self.device
        self.psi = ForwardNet(obs_dim, action_dim, self.d, cfg, g, dev)
        self.actor = Actor(obs_dim, action_dim, self.d, cfg, g, dev)
        self.psi_target = ForwardNet(obs_dim, action_dim, self.d, cfg, g, dev)
        self.psi_target.load_state_dict(self.psi.state_dict())
        modules, tensors = ["psi", "actor", "psi_target", "phi"], []
        if features == "laplacian":
            self.phi: nn.Module = BackwardNet(obs_dim, self.d, cfg, g, dev)  # √d-normalised
        else:
            self.phi = HilbertFeatures(obs_dim, self.d, cfg, g, dev)
            self.phi_target = HilbertFeatures(obs_dim, self.d, cfg, g, dev)
            self.phi_target.load_state_dict(self.phi.state_dict())
            self.phi_mean = torch.zeros(self.S, 1, self.d, device=dev)
            modules.append("phi_target")
            tensors.append("phi_mean")
        for p in [*self.psi_target.parameters(), *(self.phi_target.parameters() if features == "hilp" else ())]:
            p.requires_grad_(False)
        opt = self.adam_kind()
        self.psi_opt = torch.optim.Adam(self.psi.parameters(), lr=cfg.lr, **opt)
        self.phi_opt = torch.optim.Adam(self.phi.parameters(), lr=cfg.sf_feature_lr, **opt)
        actor_lr = cfg.lr if conservative == "none" else cfg.actor_lr_conservative
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=actor_lr, **opt)
        optimisers = ["psi_opt", "phi_opt", "actor_opt"]
        if conservative != "none":
            self.log_alpha = torch.zeros(self.S, device=dev, requires_grad=True)
            self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.alpha_lr, **self.adam_kind(scalar=True))
            optimisers.append("alpha_opt")
            tensors.append("log_alpha")
        self._modules, self._optimisers, self._tensors = tuple(modules), tuple(optimisers), tuple(tensors)
        self._init_engine(cfg)
        self.nets = Nets(**{k: getattr(self, k) for k in modules})

    # ------------------------------------------------------------------ features
    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """φ(s) as the successor features see it (``S x n x d``): √d-normalised Laplacian
        features, or HILP's first network minus its running mean."""
        if self.features_kind == "laplacian":
            return self.phi(obs)
        return self.phi(obs)[:, 0] - self.phi_mean

    def _feature_loss(self, obs, next_obs, future_obs, r, phi_mean):
        """The feature map's loss (``S``), φ(s') for ψ's TD target (no gradient), metrics and
        HILP's running mean after this batch (None for SF-LAP); ``phi_mean`` is the mean
        before it and ``r`` the update's :meth:`draw`."""
        S, n, _ = obs.shape
        if self.features_kind == "laplacian":
            both = self.phi(torch.cat([obs, next_obs], 1))
            phi, phi_next = both[:, :n], both[:, n:]
            lap = losses.laplacian_loss(phi, phi_next, self.cfg.laplacian_reduction)
            orth = losses.orthonormality_loss(phi)
            return lap + self.cfg.orthonormality_coef * orth, phi_next.detach(), {"lap_loss": lap.detach(),
                                                                                 "orth_loss": orth.detach()}, None
        cfg = self.cfg
        if future_obs is None:
            raise AgentConfigError("SF(features='hilp').update: the batch needs 'future_obs' (sample it with "
                                   f"future_gamma={self.future_gamma})")
        # goals: geometric future states, each replaced by a random batch state w.p. hilp_random_goal
        random_goal = r["goal_mix"] < cfg.hilp_random_goal
        goals = torch.where(random_goal.unsqueeze(-1), _gather_rows(obs, r["goal_perm"]), future_obs)
        reward, mask = losses.goal_reward(obs, goals)
        with torch.no_grad():
            t = self.phi_target(torch.cat([obs, next_obs, goals], 1))  # S x 2 x 3n x d
            ts, tn, tg = t[:, :, :n], t[:, :, n:2 * n], t[:, :, 2 * n:]
            next_v = losses.hilbert_value(tn, tg)  # S x 2 x n
            v_t = losses.hilbert_value(ts, tg).mean(1)
            gamma = cfg.hilp_discount * mask
            q = reward.unsqueeze(1) + gamma.unsqueeze(1) * next_v  # per head
            adv = reward + gamma * next_v.min(1).values - v_t
            phi_next = self.phi(next_obs)[:, 0] - phi_mean
        online = self.phi(torch.cat([obs, goals], 1))
        v = losses.hilbert_value(online[:, :, :n], online[:, :, n:])  # S x 2 x n
        loss = losses.expectile_loss_by_advantage(adv.unsqueeze(1), q - v, cfg.hilp_expectile).sum(1)
        # running mean of φ_1 (centred features)
        mean = torch.lerp(phi_mean, online[:, 0, :n].detach().mean(1, keepdim=True), cfg.hilp_mean_momentum)
        return loss, phi_next, {"hilp_value_loss": loss.detach(), "hilp_v": v.detach().mean((1, 2))}, mean

    # ------------------------------------------------------------------ z sampling
    def sample_z(self, phi_next: torch.Tensor, r: dict[str, torch.Tensor]) -> torch.Tensor:
        """FB's mixture (Appendix C) with B(s) replaced by φ(s') of a shuffled batch state."""
        S, n, _ = phi_next.shape
        z = normalise_rows(r["z"], math.sqrt(self.d))
        mix = r["mix"] < self.cfg.z_mix_ratio
        zf = _gather_rows(phi_next, r["perm"])
        if self.cfg.sf_z_whiten:  # the reference code: z = φ Σ⁻¹, Σ = E[φ φ^T] over the batch
            cov = zf.transpose(1, 2) @ zf / n
            zf = zf @ torch.linalg.pinv(cov)
        zf = normalise_rows(zf, math.sqrt(self.d))
        return torch.where(mix.unsqueeze(-1), zf, z)

    # ------------------------------------------------------------------ update
    def draw(self, n: int) -> dict[str, torch.Tensor]:
        """Every random number of one update on a batch of ``n``, from each seed's generator
        in the order the update uses them: HILP's goal coin and shuffle, the task mixture's
        sphere draw, coin and shuffle, the smoothing noise, and VC-SF's action samples
        (:func:`~.fb.penalty_draws`). Both engines take them as inputs."""
        r = {}
        if self.features_kind == "hilp":
            r |= {"goal_mix": self.rand(n), "goal_perm": self.randperm(n)}
        r |= {"z": self.randn(n, self.d), "mix": self.rand(n), "perm": self.randperm(n),
              "noise": self.randn(2, n, self.action_dim)}  # target-policy and actor smoothing noise
        if self.conservative != "none":
            r |= penalty_draws(self, n)
        return r

    def update(self, batch, step: int = 0) -> dict[str, float]:
        """One gradient step of φ, ψ (+ α) and the actor on a ``S x n`` batch."""
        return mean_metrics(self.update_tensors(batch, step))

    def update_tensors(self, batch, step: int = 0) -> dict[str, torch.Tensor]:
        """:meth:`update` with its metrics left on the device (0-d means over seeds)."""
        b = self.batch_tensors(batch)
        return self._train_step(b["obs"], b["action"], b["next_obs"], b["discount"], b.get("future_obs"),
                                self.draw(b["obs"].shape[1]))

    def sf_objective(self, obs, action, next_obs, discount, future_obs, r, alpha_of, phi_mean):
        """φ's and ψ's loss, Eq. (USF loss) + the feature loss (+ α x Eq. (VC-SF loss)'s
        penalty with ``alpha_of(penalty)`` the α after its dual step), summed over seeds.
        Returns ``(loss, (context, metrics, HILP's new running mean or None))``; the context
        is what the actor's step reads."""
        cfg = self.cfg
        phi_loss, phi_next, out, mean = self._feature_loss(obs, next_obs, future_obs, r, phi_mean)
        z = self.sample_z(phi_next, r)
        noise = r["noise"]
        # ---- ψ update, Eq. (USF loss) with clipped double-Q targets
        with torch.no_grad():
            next_a = noisy_action(self.actor(next_obs, z), noise[:, 0], cfg.policy_noise_std, cfg.policy_noise_clip)
            next_P = self.psi_target(next_obs, next_a, z)  # S x 2 x n x d
            next_q = _q(next_P, z)  # S x 2 x n
            target = (phi_next * z).sum(-1) + cfg.discount * discount * next_q.min(1).values
        h_sz = self.psi.embed_sz(obs, z)
        P = self.psi.from_sz(obs, action, h_sz)  # S x 2 x n x d
        Q = _q(P, z)  # S x 2 x n
        if self.features_kind == "hilp" and cfg.hilp_sf_loss == "vector":
            sf = losses.sf_vector_loss(P, next_P, z, phi_next, cfg.discount * discount)
        else:
            sf = losses.td_loss(Q, target.unsqueeze(1)).sum(1)  # S
        loss = sf + phi_loss
        out |= {"sf_loss": sf.detach()}
        # ---- VC-SF: Eq. (VC-SF loss) with α from Eq. (α Lagrangian)
        if self.conservative == "value":
            penalty = self._penalty(obs, next_obs, z, P, h_sz, Q, r)
            alpha = alpha_of(penalty)
            loss = loss + alpha * penalty
            out |= {"penalty": penalty.detach(), "alpha": alpha}
        out["q"] = Q.detach().min(1).values.mean(-1)
        return loss.sum(), ({"obs": obs, "z": z, "h_sz": h_sz.detach()}, out, mean)

    def actor_objective(self, context, noise):
        """The actor's loss: maximise ``min(ψ_1^T z, ψ_2^T z)`` at smoothed policy actions,
        per seed, with ψ read (not trained) after its step."""
        cfg = self.cfg
        obs, z = context["obs"], context["z"]
        a = noisy_action(self.actor(obs, z), noise[:, 1], cfg.policy_noise_std, cfg.policy_noise_clip)
        Qa = _q(self.psi.from_sz(obs, a, context["h_sz"]), z)
        return losses.actor_loss(Qa[:, 0], Qa[:, 1])

    def _update(self, obs, action, next_obs, discount, future_obs, r) -> dict[str, torch.Tensor]:
        """The eager engine: the objectives through autograd and ``torch.optim``."""
        cfg = self.cfg
        phi_mean = self.phi_mean if self.features_kind == "hilp" else None
        loss, (context, out, mean) = self.sf_objective(
            obs, action, next_obs, discount, future_obs, r,
            lambda penalty: self.tune_alpha(penalty, cfg.conservative_budget), phi_mean)
        if mean is not None:
            self.phi_mean.copy_(mean)
        self.psi_opt.zero_grad(set_to_none=True)
        self.phi_opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip is not None:  # element-wise clamp of ψ's and φ's gradients
            grads = [p.grad for opt in (self.psi_opt, self.phi_opt) for p in opt.param_groups[0]["params"]
                     if p.grad is not None]
            torch._foreach_clamp_min_(grads, -cfg.grad_clip)
            torch._foreach_clamp_max_(grads, cfg.grad_clip)
        self.psi_opt.step()
        self.phi_opt.step()

        # ---- actor: maximise min(ψ_1^T z, ψ_2^T z) at smoothed policy actions
        pi_loss = self.actor_objective(context, r["noise"])
        params = list(self.actor.parameters())
        for p, gr in zip(params, torch.autograd.grad(pi_loss.sum(), params)):  # no gradient into ψ
            p.grad = gr
        self.actor_opt.step()

        # ---- Polyak / EMA targets
        soft_update(self.psi_target, self.psi, cfg.polyak)
        if self.features_kind == "hilp":
            soft_update(self.phi_target, self.phi, cfg.hilp_polyak)
        return out | {"actor_loss": pi_loss.detach()}

    def _penalty(self, obs, next_obs, z, P, h_sz, Q, r) -> torch.Tensor:
        """VC-SF's penalty: Eq. (logsumexp) with ``ψ^T z`` for ``F^T z``, summed over heads (``S``)."""
        S, n, _ = obs.shape
        states, actions = action_samples(self, obs, next_obs, z, r)
        K = actions.shape[1]
        flat_states = states.reshape(S, K * n, -1)
        if self.cfg.penalty_samples == "reference":
            h = self.psi.embed_sz(flat_states, z.repeat(1, K, 1))
        else:
            h = h_sz.repeat(1, K, 1)
        Pk = self.psi.from_sz(flat_states, actions.reshape(S, K * n, -1), h).reshape(S, 2, K, n, self.d)
        q_samples = _q(Pk, z.unsqueeze(1))  # S x 2 x K x n
        if self.cfg.penalty_samples == "reference":  # the data actions join the logsumexp
            q_samples = torch.cat([q_samples, Q.unsqueeze(2).expand(S, 2, self.cfg.ood_action_samples, n)], 2)
        return losses.conservative_penalty(q_samples, Q).sum(1)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def act(self, obs, task, eval: bool = True) -> torch.Tensor:
        """π(s, z) for ``S x n`` observations (``eval=False`` adds the smoothing noise)."""
        o = self.tensor(obs, self.obs_dim, "obs")
        mu = self.actor(o, self.task_tensor(task, o.shape[1]))
        if eval:
            return mu
        return noisy_action(mu, self.randn(*mu.shape[1:]), self.cfg.policy_noise_std, self.cfg.policy_noise_clip)

    @torch.no_grad()
    def infer_task(self, obs, rewards) -> torch.Tensor:
        """Eq. (USF task inference): ``z = argmin_z E[(r(s) - φ(s)^T z)^2]``, scaled to norm
        √d (``S x d``); ``obs`` ``n x obs_dim`` (or per seed), ``rewards`` ``n``."""
        o = self.tensor(obs, self.obs_dim, "obs")
        r = torch.as_tensor(rewards, dtype=torch.float32, device=self.device).reshape(-1, o.shape[1])
        z = losses.sf_task(self.features(o), r.expand(self.S, -1))
        return normalise_rows(z, math.sqrt(self.d))

    @torch.no_grad()
    def infer_task_from_goal(self, goal_obs) -> torch.Tensor:
        """``z = √d normalise(φ(g))`` for a goal state (``S x d``)."""
        return normalise_rows(self.features(self.goal_tensor(goal_obs))[:, 0], math.sqrt(self.d))

    @property
    def goal_relative(self) -> bool:
        """Whether goal tasks take z from the current state too (``cfg.sf_goal_z``)."""
        return self.cfg.sf_goal_z == "relative"

    @torch.no_grad()
    def infer_task_towards_goal(self, obs, goal_obs) -> torch.Tensor:
        """``z = √d normalise(φ(g) - φ(s))`` for ``S x n`` observations (``S x n x d``): the
        reference code's goal reaching, recomputed at every step of a rollout."""
        o = self.tensor(obs, self.obs_dim, "obs")
        return normalise_rows(self.features(self.goal_tensor(goal_obs)) - self.features(o), math.sqrt(self.d))

    @torch.no_grad()
    def q_value(self, obs, action, task) -> torch.Tensor:
        """Predicted ``Q = min(ψ_1, ψ_2)^T z`` (``S x n``)."""
        o = self.tensor(obs, self.obs_dim, "obs")
        a = self.tensor(action, self.action_dim, "action")
        z = self.task_tensor(task, o.shape[1])
        return _q(self.psi(o, a, z), z).min(1).values
