"""The offline baselines of Chapters 3-4: CQL, offline TD3 and GC-IQL (Appendix C).

=========  ====================================================================  =========
class      method                                                                 trained on
=========  ====================================================================  =========
``CQL``    CQL(H) on a SAC agent (Kumar et al. 2020; ExORL's implementation)     one task
``TD3``    offline TD3 without a BC term (Fujimoto et al. 2018; ExORL's)         one task
``GCIQL``  goal-conditioned IQL (Park et al. 2023, HIQL code)                    goals
=========  ====================================================================  =========

CQL and TD3 see reward-labelled batches (``batch.reward``) of ONE task: the thesis
trains one agent per task. Their ``infer_task`` / ``infer_task_from_goal`` return the
stored task id (``S x 1``) and ``act`` ignores its task argument. GC-IQL is
goal-conditioned: its task is a goal observation (``S x obs_dim``); for dense tasks the
goal is the highest-reward state among the labelled samples (the thesis's protocol).

Networks follow ExORL (which the thesis adopts for CQL and TD3): every MLP's first
layer is Linear -> LayerNorm -> Tanh, ReLU after ("as is usual with TD3, layer
normalisation is applied to the inputs of all networks"), widths ``critic_hidden`` /
``actor_hidden``; twin critics in one :class:`~.networks.TwinHeads`; Polyak targets
(``polyak`` = 0.01, the thesis's table, for all three; HIQL uses 0.005).

Choices where the sources differ (the thesis says "we adopt the same implementation and
hyperparameters as is used on the ExORL benchmark" for CQL and TD3):

* TD3: the target action comes from the online actor and the actor is updated every
  step, as in ExORL's TD3 (``td3_target_actor`` / ``td3_actor_delay`` give Fujimoto et
  al.'s target actor and delayed updates); the actor loss is evaluated at smoothed
  policy actions (noise 0.2 clipped at 0.3, as ExORL).
* CQL: N = ``cql_action_samples`` uniform actions, N policy actions at s and N at s',
  all evaluated at s, and the dataset action join the logsumexp (ExORL's code; no
  importance weights), fixed α = ``cql_alpha`` (``cql_lagrange=False``, the thesis's
  table). As the reference's ``agents/cql``: the critic's backup is SAC's soft value
  ``min Q'(s', a') - T log π(a'|s')`` (``cql_entropy_backup``), the target critic moves
  with Polyak 0.005 (``cql_polyak``) and the temperature T starts at 0.1
  (``cql_init_temperature``). The actor is SAC's tanh-squashed Gaussian with a learned
  entropy temperature (target entropy -|A|).
* GC-IQL: value-only, as HIQL's GC-IQL: twin V(s, g) trained by expectile regression
  (``iql_expectile``) on ``r + γ m min V̄(s', g)`` with r = 0, m = 0 when s = g and
  r = -1, m = 1 otherwise; the actor maximises ``min(exp(β A), 100) log π(a|s, g)`` with
  HIQL's advantage ``A = V(s', g) - V(s, g)`` (mean of the two heads, online networks
  before their step; no reward term, as HIQL's code). Goals: the current state (0.2), a
  Geometric(1 - 0.99) future state of the episode (0.5; ``batch.future_obs``, so
  :attr:`GCIQL.future_gamma` is set) or a random batch state (0.3). The actor is a
  Gaussian with tanh'd mean and state-dependent log std in [-5, 2]; evaluation uses the
  mean.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from ..nets import soft_update
from . import losses
from .base import AgentConfigError, Nets, StackedAgent, mean_metrics, noisy_action
from .networks import StackedMLP, TwinHeads


@dataclass(frozen=True)
class OfflineModelConfig:
    """The critics and actor of CQL, offline TD3 and GC-IQL (Table "Hyperparameters for CQL, Offline TD3, and GC-IQL")."""

    critic_hidden: tuple[int, ...] = (1024, 1024)
    """Hidden layers of each critic."""
    actor_hidden: tuple[int, ...] = (1024, 1024)
    """Hidden layers of the actor."""


@dataclass(frozen=True)
class OfflineTrainConfig:
    """How the offline baselines train (same table)."""

    learning_steps: int = 1_000_000
    """Gradient steps per run (the thesis: 1M)."""
    batch_size: int = 1024
    """Transitions per seed and step."""
    lr: float = 1e-4
    """Adam step size of the critics and the actor."""
    discount: float = 0.98
    """γ."""
    discount_maze: float = 0.99
    """γ on the point-mass maze."""
    polyak: float = 0.01
    """Target-critic Polyak coefficient of TD3 and GC-IQL."""
    engine: str = "eager"
    """How the baselines train: "compiled" (one ``torch.compile``d pure-function update,
    :mod:`thesislib.agents.engine`) or "eager" (autograd and ``torch.optim``: the reference
    and the fallback), for CQL, TD3 and GC-IQL."""


@dataclass(frozen=True)
class CQLConfig:
    """CQL (Kumar et al. 2020) as the reference's ``agents/cql``: SAC with a conservative term."""

    cql_action_samples: int = 3
    """Actions sampled per source in CQL's logsumexp."""
    cql_alpha: float = 0.01
    """Weight of CQL's conservative term."""
    cql_lagrange: bool = False
    """The thesis's table: "CQL Lagrange: False" (the reference's command line defaults to
    a Lagrangian CQL with τ = 50; ``True`` gives that form)."""
    cql_lagrange_budget: float = 50.0
    """Budget τ of CQL's Lagrangian α, the reference code's command-line default (only used
    when ``cql_lagrange``: the thesis's table says "CQL Lagrange: False", which every preset follows)."""
    cql_polyak: float = 0.005
    """CQL's target-critic Polyak coefficient (the reference's ``agents/cql``: 0.005)."""
    cql_init_temperature: float = 0.1
    """SAC's entropy temperature at the start (the reference's ``agents/cql``: 0.1)."""
    cql_entropy_backup: bool = True
    """SAC's soft backup ``r + γ (min Q'(s', a') - T log π(a'|s'))``, as the reference's
    ``agents/cql``; False: the plain clipped double-Q backup."""


@dataclass(frozen=True)
class TD3Config:
    """Offline TD3 (ExORL's, which the thesis adopts)."""

    td3_policy_noise_std: float = 0.2
    """σ of TD3's target-policy smoothing noise."""
    td3_policy_noise_clip: float = 0.3
    """That noise is clipped to ±this."""
    td3_actor_delay: int = 1
    """Actor (and target-actor) update every k critic steps: 1 as in ExORL's TD3, which the
    thesis adopts (Appendix C); Fujimoto et al.'s TD3 uses 2."""
    td3_target_actor: bool = False
    """False: the target action comes from the online actor (ExORL); True: from a Polyak
    target actor (Fujimoto et al. 2018)."""


@dataclass(frozen=True)
class GCIQLConfig:
    """Goal-conditioned IQL (HIQL's, Park et al. 2023; SPEC)."""

    iql_temperature: float = 1.0
    """β of GC-IQL's advantage weight exp(β A) (HIQL multiplies by it; 1 in the thesis)."""
    iql_expectile: float = 0.7
    """Expectile of GC-IQL's value regression."""
    iql_weight_clip: float = 100.0
    """GC-IQL's advantage weights are clipped at 100 (SPEC)."""
    gciql_goal_probs: tuple[float, float, float] = (0.2, 0.5, 0.3)
    """GC-IQL goal prior (Appendix C): P(current state), P(future state), P(random state)."""
    gciql_goal_future: float = 0.99
    """Future goals are Geometric(1 - 0.99) steps ahead in the same episode (HIQL, SPEC)."""


@dataclass(frozen=True)
class OfflineBaselineConfig(OfflineModelConfig, OfflineTrainConfig, CQLConfig, TD3Config, GCIQLConfig):
    """Everything one offline-baseline run reads: the union of its parts, one flat value
    (a run's cache key hashes it; :func:`dataclasses.replace` changes any field)."""

CQL_LOG_STD = (-10.0, 2.0)  # ExORL's CQL actor
GCIQL_LOG_STD = (-5.0, 2.0)  # HIQL's policy (log_std_min = -5)


def _rep(x: torch.Tensor, k: int) -> torch.Tensor:
    """``S x n x .`` -> ``S x k x n x .`` (k copies)."""
    return x.unsqueeze(1).expand(x.shape[0], k, *x.shape[1:])


def _frozen_copy(online: nn.Module, make) -> nn.Module:
    target = make()
    target.load_state_dict(online.state_dict())
    for p in target.parameters():
        p.requires_grad_(False)
    return target


def _step_actor(params: list[nn.Parameter], loss: torch.Tensor, opt: torch.optim.Optimizer) -> None:
    """Gradient of ``loss`` into ``params`` only (no gradient reaches the critics)."""
    for p, g in zip(params, torch.autograd.grad(loss.sum(), params)):
        p.grad = g
    opt.step()


# ======================================================================================
# Single-task critics: CQL and TD3
# ======================================================================================
class _SingleTask(StackedAgent):
    """Twin Q critics on reward-labelled batches of one task (CQL, TD3)."""

    #: single-task agents need no future observations
    future_gamma: float | None = None

    def __init__(self, obs_dim: int, action_dim: int, cfg, *, seeds: Sequence[int] = (0,), device="cpu"):
        super().__init__(obs_dim, action_dim, seeds=seeds, device=device)
        self.cfg = cfg
        #: the task this agent is trained for (returned by infer_task; set by the caller)
        self.task_id = 0
        g, dev = self.generators, self.device
        make_critic = lambda: TwinHeads(obs_dim + action_dim, cfg.critic_hidden, 1, g,  # noqa: E731
                                        input_norm=True, device=dev)
        self.critic = make_critic()
        self.critic_target = _frozen_copy(self.critic, make_critic)

    def _batch(self, batch) -> dict[str, torch.Tensor]:
        b = self.batch_tensors(batch)
        if "reward" not in b:
            raise AgentConfigError(f"{type(self).__name__}.update: the batch has no 'reward' (single-task "
                                   "baselines train on reward-relabelled data)")
        b["gamma"] = self.cfg.discount * b["discount"]
        return b

    def q(self, obs: torch.Tensor, action: torch.Tensor, target: bool = False) -> torch.Tensor:
        """Both critics' ``Q(s, a)``: ``S x 2 x ...``."""
        net = self.critic_target if target else self.critic
        return net(torch.cat([obs, action], -1)).squeeze(-1)

    def _task(self) -> torch.Tensor:
        return torch.full((self.S, 1), float(self.task_id), device=self.device)

    @torch.no_grad()
    def infer_task(self, obs=None, rewards=None) -> torch.Tensor:
        """The stored task id (``S x 1``): a single-task agent has nothing to infer."""
        return self._task()

    @torch.no_grad()
    def infer_task_from_goal(self, goal_obs=None) -> torch.Tensor:
        """The stored task id (``S x 1``)."""
        return self._task()

    @torch.no_grad()
    def q_value(self, obs, action, task=None) -> torch.Tensor:
        """``min(Q_1, Q_2)(s, a)`` (``S x n``)."""
        o = self.tensor(obs, self.obs_dim, "obs")
        a = self.tensor(action, self.action_dim, "action")
        return self.q(o, a).min(1).values


class TD3(_SingleTask):
    """Offline TD3 without a behaviour-cloning term (Appendix C "TD3"; ExORL's agent)."""

    _compiled_step = "compiled_td3_step"

    def __init__(self, obs_dim: int, action_dim: int, cfg, *, seeds: Sequence[int] = (0,), device="cpu"):
        super().__init__(obs_dim, action_dim, cfg, seeds=seeds, device=device)
        if int(cfg.td3_actor_delay) < 1:
            raise AgentConfigError(f"td3_actor_delay must be >= 1, got {cfg.td3_actor_delay}")
        make_actor = lambda: StackedMLP(obs_dim, cfg.actor_hidden, action_dim, self.generators,  # noqa: E731
                                        input_norm=True, output_activation="tanh", device=self.device)
        self.actor = make_actor()
        modules = ["critic", "critic_target", "actor"]
        if cfg.td3_target_actor:
            self.actor_target = _frozen_copy(self.actor, make_actor)
            modules.append("actor_target")
        opt = self.adam_kind()
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr, **opt)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, **opt)
        self._modules, self._optimisers = tuple(modules), ("critic_opt", "actor_opt")
        self._init_engine(cfg)
        self.nets = Nets(**{k: getattr(self, k) for k in modules})

    def draw(self, n: int) -> dict[str, torch.Tensor]:
        """The update's random numbers: the target-policy and actor smoothing noise, drawn
        every step whatever the actor's delay."""
        return {"noise": self.randn(2, n, self.action_dim)}

    def critic_objective(self, obs, action, next_obs, reward, gamma, r):
        """The twin critics' TD loss against the clipped double-Q target, per seed."""
        cfg = self.cfg
        std, clip = cfg.td3_policy_noise_std, cfg.td3_policy_noise_clip
        with torch.no_grad():
            target_actor = self.actor_target if cfg.td3_target_actor else self.actor
            next_a = noisy_action(target_actor(next_obs), r["noise"][:, 0], std, clip)
            tq = self.q(next_obs, next_a, target=True)
            target = losses.clipped_double_q_target(reward, gamma, tq[:, 0], tq[:, 1])
        Q = self.q(obs, action)  # S x 2 x n
        loss = losses.td_loss(Q, target.unsqueeze(1)).sum(1)
        return loss, {"critic_loss": loss.detach(), "q": Q.detach().min(1).values.mean(-1)}

    def actor_objective(self, obs, r):
        """The actor's loss at smoothed policy actions, per seed (the critics read, not trained)."""
        cfg = self.cfg
        a = noisy_action(self.actor(obs), r["noise"][:, 1], cfg.td3_policy_noise_std, cfg.td3_policy_noise_clip)
        Qa = self.q(obs, a)
        return losses.actor_loss(Qa[:, 0], Qa[:, 1])

    def update(self, batch, step: int = 0) -> dict[str, float]:
        """One critic step and (every ``td3_actor_delay`` steps) one actor step."""
        return mean_metrics(self.update_tensors(batch, step))

    def update_tensors(self, batch, step: int = 0) -> dict[str, torch.Tensor]:
        """:meth:`update` with its metrics left on the device (0-d means over seeds)."""
        b = self._batch(batch)
        args = (b["obs"], b["action"], b["next_obs"], b["reward"], b["gamma"], self.draw(b["obs"].shape[1]),
                int(step) % int(self.cfg.td3_actor_delay) == 0)
        return self._train_step(*args)

    def _update(self, obs, action, next_obs, reward, gamma, r, actor_step: bool) -> dict[str, torch.Tensor]:
        """The eager engine: the objectives through autograd and ``torch.optim``."""
        cfg = self.cfg
        critic_loss, out = self.critic_objective(obs, action, next_obs, reward, gamma, r)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.sum().backward()
        self.critic_opt.step()
        if actor_step:
            pi_loss = self.actor_objective(obs, r)
            _step_actor(list(self.actor.parameters()), pi_loss, self.actor_opt)
            if cfg.td3_target_actor:
                soft_update(self.actor_target, self.actor, cfg.polyak)
            out["actor_loss"] = pi_loss.detach()
        soft_update(self.critic_target, self.critic, cfg.polyak)
        return out

    @torch.no_grad()
    def act(self, obs, task=None, eval: bool = True) -> torch.Tensor:
        """π(s) (``S x n x action_dim``); the task is ignored (one agent per task)."""
        o = self.tensor(obs, self.obs_dim, "obs")
        mu = self.actor(o)
        if eval:
            return mu
        return noisy_action(mu, self.randn(*mu.shape[1:]), self.cfg.td3_policy_noise_std,
                            self.cfg.td3_policy_noise_clip)


class CQL(_SingleTask):
    """CQL(H) on SAC (Eq. CQL update; Appendix C "CQL"; ExORL's agent)."""

    _compiled_step = "compiled_cql_step"

    def __init__(self, obs_dim: int, action_dim: int, cfg, *, seeds: Sequence[int] = (0,), device="cpu"):
        super().__init__(obs_dim, action_dim, cfg, seeds=seeds, device=device)
        if int(cfg.cql_action_samples) < 1:
            raise AgentConfigError(f"cql_action_samples must be >= 1, got {cfg.cql_action_samples}")
        self.actor = StackedMLP(obs_dim, cfg.actor_hidden, 2 * action_dim, self.generators, input_norm=True,
                                device=self.device)
        if float(cfg.cql_init_temperature) <= 0:
            raise AgentConfigError(f"cql_init_temperature must be positive, got {cfg.cql_init_temperature}")
        self.log_temperature = torch.full((self.S,), math.log(float(cfg.cql_init_temperature)),
                                          device=self.device, requires_grad=True)
        self.target_entropy = -float(action_dim)
        opt = self.adam_kind()
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr, **opt)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, **opt)
        self.temperature_opt = torch.optim.Adam([self.log_temperature], lr=cfg.lr, **self.adam_kind(scalar=True))
        optimisers, tensors = ["critic_opt", "actor_opt", "temperature_opt"], ["log_temperature"]
        if cfg.cql_lagrange:
            self.log_alpha = torch.zeros(self.S, device=self.device, requires_grad=True)
            self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr, **self.adam_kind(scalar=True))
            optimisers.append("alpha_opt")
            tensors.append("log_alpha")
        self._modules = ("critic", "critic_target", "actor")
        self._optimisers, self._tensors = tuple(optimisers), tuple(tensors)
        self._init_engine(cfg)
        self.nets = Nets(critic=self.critic, critic_target=self.critic_target, actor=self.actor)

    def policy(self, obs: torch.Tensor, eps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised tanh-Gaussian action for standard-normal ``eps`` and its log-probability."""
        mean, log_std = self.actor(obs).chunk(2, dim=-1)
        log_std = torch.clamp(log_std, *CQL_LOG_STD)
        u = mean + torch.exp(log_std) * eps
        return torch.tanh(u), losses.tanh_gaussian_log_prob(u, mean, log_std)

    def draw(self, n: int) -> dict[str, torch.Tensor]:
        """Every random number of one update on a batch of ``n``, per seed: the policy's
        standard normals (``eps``: the target action, the actor's action, N at s, N at s')
        and the N uniform actions. Both engines take them as inputs."""
        N, A = int(self.cfg.cql_action_samples), self.action_dim
        eps = self.randn(2 + 2 * N, n, A)
        return {"eps": eps, "uniform": self.rand(N, n, A) * 2 - 1}

    def critic_objective(self, obs, action, next_obs, reward, gamma, r, alpha_of, log_temperature):
        """The critics' loss, TD + α x Eq. (CQL logsumexp) penalty, per seed, with
        ``alpha_of(penalty)`` the α to weigh the penalty with (fixed, or after its dual step
        when ``cql_lagrange``) and ``log_temperature`` SAC's (the soft backup's). Returns
        ``(loss, metrics)``."""
        cfg = self.cfg
        S, n, _ = obs.shape
        N, A = int(cfg.cql_action_samples), self.action_dim
        eps = r["eps"]
        with torch.no_grad():
            next_a, next_logp = self.policy(next_obs, eps[:, 0])
            tq = self.q(next_obs, next_a, target=True)
            if cfg.cql_entropy_backup:  # SAC's soft value of s' (the reference's agents/cql)
                tq = tq - log_temperature.detach().exp()[:, None, None] * next_logp.unsqueeze(1)
            target = losses.clipped_double_q_target(reward, gamma, tq[:, 0], tq[:, 1])
            a_s, _ = self.policy(_rep(obs, N), eps[:, 2:2 + N])
            a_next, _ = self.policy(_rep(next_obs, N), eps[:, 2 + N:])
        # one critic pass over [dataset action, N uniform, N π(.|s), N π(.|s')], all at s
        actions = torch.cat([action.unsqueeze(1), r["uniform"], a_s, a_next], 1)  # S x (1+3N) x n x A
        K = actions.shape[1]
        Qall = self.q(_rep(obs, K).reshape(S, K * n, -1), actions.reshape(S, K * n, A)).reshape(S, 2, K, n)
        Q = Qall[:, :, 0]  # S x 2 x n
        td = losses.td_loss(Q, target.unsqueeze(1)).sum(1)
        penalty = losses.conservative_penalty(Qall, Q).sum(1)  # the data action is in the logsumexp (ExORL)
        alpha = alpha_of(penalty)
        loss = td + alpha * penalty
        return loss, {"critic_loss": loss.detach(), "td_loss": td.detach(), "penalty": penalty.detach(),
                      "alpha": alpha, "q": Q.detach().min(1).values.mean(-1)}

    def actor_objective(self, obs, r, temperature_of):
        """SAC's actor loss at reparameterised actions, per seed, with
        ``temperature_of(log_pi)`` the entropy temperature after its own step. Returns
        ``(loss, metrics)``."""
        a, log_pi = self.policy(obs, r["eps"][:, 1])
        temperature = temperature_of(log_pi.detach())
        Qa = self.q(obs, a).min(1).values
        pi_loss = losses.sac_actor_loss(Qa, log_pi, temperature)
        return pi_loss, {"actor_loss": pi_loss.detach(), "temperature": temperature,
                         "entropy": -log_pi.detach().mean(-1)}

    def update(self, batch, step: int = 0) -> dict[str, float]:
        """One critic step (TD + α x CQL penalty), one temperature step and one actor step."""
        return mean_metrics(self.update_tensors(batch, step))

    def update_tensors(self, batch, step: int = 0) -> dict[str, torch.Tensor]:
        """:meth:`update` with its metrics left on the device (0-d means over seeds)."""
        b = self._batch(batch)
        return self._train_step(b["obs"], b["action"], b["next_obs"], b["reward"], b["gamma"],
                                self.draw(b["obs"].shape[1]))

    def _update(self, obs, action, next_obs, reward, gamma, r) -> dict[str, torch.Tensor]:
        """The eager engine: the objectives through autograd and ``torch.optim``."""
        cfg = self.cfg
        S = obs.shape[0]

        def alpha_of(penalty):
            if not cfg.cql_lagrange:
                return torch.full((S,), float(cfg.cql_alpha), device=self.device)
            a_loss = losses.alpha_loss(self.log_alpha, penalty, cfg.cql_lagrange_budget).sum()
            self.alpha_opt.zero_grad(set_to_none=True)
            a_loss.backward(inputs=[self.log_alpha])
            self.alpha_opt.step()
            return losses.alpha(self.log_alpha).detach()

        critic_loss, out = self.critic_objective(obs, action, next_obs, reward, gamma, r, alpha_of,
                                                 self.log_temperature)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.sum().backward()
        self.critic_opt.step()

        # ---- SAC actor and entropy temperature
        def temperature_of(log_pi):
            t_loss = losses.temperature_loss(self.log_temperature, log_pi, self.target_entropy)
            self.temperature_opt.zero_grad(set_to_none=True)
            t_loss.sum().backward(inputs=[self.log_temperature])
            self.temperature_opt.step()
            return self.log_temperature.detach().exp()

        pi_loss, actor_out = self.actor_objective(obs, r, temperature_of)
        _step_actor(list(self.actor.parameters()), pi_loss, self.actor_opt)
        soft_update(self.critic_target, self.critic, cfg.cql_polyak)
        return out | actor_out

    @torch.no_grad()
    def act(self, obs, task=None, eval: bool = True) -> torch.Tensor:
        """tanh(mean) at evaluation, a sample otherwise; the task is ignored."""
        o = self.tensor(obs, self.obs_dim, "obs")
        if eval:
            return torch.tanh(self.actor(o).chunk(2, dim=-1)[0])
        return self.policy(o, self.randn(o.shape[1], self.action_dim))[0]


# ======================================================================================
# Goal-conditioned IQL
# ======================================================================================
class GCIQL(StackedAgent):
    """Goal-conditioned IQL (Appendix C "GC-IQL"; Park et al. 2023) for ``len(seeds)`` seeds.

    Batches must carry ``future_obs`` drawn with :attr:`future_gamma`; rewards are not
    used (the goal-reaching reward comes from the sampled goals).
    """

    _compiled_step = "compiled_gciql_step"

    def __init__(self, obs_dim: int, action_dim: int, cfg, *, seeds: Sequence[int] = (0,), device="cpu"):
        super().__init__(obs_dim, action_dim, seeds=seeds, device=device)
        probs = tuple(float(p) for p in cfg.gciql_goal_probs)
        if len(probs) != 3 or min(probs) < 0 or abs(sum(probs) - 1) > 1e-6:
            raise AgentConfigError(f"gciql_goal_probs must be three probabilities (current, future, random) "
                                   f"summing to 1, got {cfg.gciql_goal_probs}")
        self.cfg, self.goal_probs = cfg, probs
        #: γ of the geometric future observations the batches must carry
        self.future_gamma: float | None = float(cfg.gciql_goal_future)
        g, dev = self.generators, self.device
        make_value = lambda: TwinHeads(2 * obs_dim, cfg.critic_hidden, 1, g, input_norm=True,  # noqa: E731
                                       device=dev)
        self.value = make_value()
        self.value_target = _frozen_copy(self.value, make_value)
        self.actor = StackedMLP(2 * obs_dim, cfg.actor_hidden, 2 * action_dim, g, input_norm=True, device=dev)
        opt = self.adam_kind()
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=cfg.lr, **opt)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, **opt)
        self._modules = ("value", "value_target", "actor")
        self._optimisers = ("value_opt", "actor_opt")
        self._init_engine(cfg)
        self.nets = Nets(value=self.value, value_target=self.value_target, actor=self.actor)

    def v(self, obs: torch.Tensor, goal: torch.Tensor, target: bool = False) -> torch.Tensor:
        """Both heads' ``V(s, g)``: ``S x 2 x n``."""
        return (self.value_target if target else self.value)(torch.cat([obs, goal], -1)).squeeze(-1)

    def distribution(self, obs: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's Gaussian: tanh'd mean and log std clamped to [-5, 2]."""
        mean, log_std = self.actor(torch.cat([obs, goal], -1)).chunk(2, dim=-1)
        return torch.tanh(mean), torch.clamp(log_std, *GCIQL_LOG_STD)

    def draw(self, n: int) -> dict[str, torch.Tensor]:
        """The update's random numbers: the goal prior's coin and the random goals' shuffle."""
        return {"goal_mix": self.rand(n), "goal_perm": self.randperm(n)}

    def sample_goals(self, obs, next_obs, future_obs, r) -> torch.Tensor:
        """Appendix C's goal prior: current state, geometric future state or random state."""
        p_cur, p_fut, _ = self.goal_probs
        u = r["goal_mix"].unsqueeze(-1)
        random = torch.gather(next_obs, 1, r["goal_perm"].unsqueeze(-1).expand_as(next_obs))
        return torch.where(u < p_cur, obs, torch.where(u < p_cur + p_fut, future_obs, random))

    def value_objective(self, obs, next_obs, discount, future_obs, r):
        """The twin V(s, g)'s expectile loss, per seed, and what the actor's step reads: the
        goals and HIQL's advantage ``A = V(s', g) - V(s, g)`` of the networks before the step."""
        cfg = self.cfg
        n = obs.shape[1]
        goal = self.sample_goals(obs, next_obs, future_obs, r)
        reward, mask = losses.goal_reward(obs, goal)
        gamma = cfg.discount * mask * discount
        with torch.no_grad():
            t = self.v(torch.cat([next_obs, obs], 1), torch.cat([goal, goal], 1), target=True)
            next_v, v_t = t[:, :, :n], t[:, :, n:].mean(1)  # S x 2 x n, S x n
            q = reward.unsqueeze(1) + gamma.unsqueeze(1) * next_v
            adv_v = reward + gamma * next_v.min(1).values - v_t
            next_v_online = self.v(next_obs, goal).mean(1)  # the actor's advantage, before the step
        V = self.v(obs, goal)  # S x 2 x n
        v_loss = losses.expectile_loss_by_advantage(adv_v.unsqueeze(1), q - V, cfg.iql_expectile).sum(1)
        adv = next_v_online - V.detach().mean(1)  # HIQL's A = V(s', g) - V(s, g)
        return v_loss, ({"goal": goal, "adv": adv}, {"value_loss": v_loss.detach(), "v": V.detach().mean((1, 2)),
                                                     "adv": adv.mean(-1)})

    def actor_objective(self, obs, action, context):
        """AWR's actor loss, ``min(exp(β A), 100) log π(a|s, g)`` (HIQL), per seed."""
        mean, log_std = self.distribution(obs, context["goal"])
        log_prob = losses.gaussian_log_prob(action, mean, log_std)
        return losses.awr_actor_loss(context["adv"], log_prob, self.cfg.iql_temperature, self.cfg.iql_weight_clip)

    def update(self, batch, step: int = 0) -> dict[str, float]:
        """One expectile step of the twin V(s, g) and one AWR step of the actor."""
        return mean_metrics(self.update_tensors(batch, step))

    def update_tensors(self, batch, step: int = 0) -> dict[str, torch.Tensor]:
        """:meth:`update` with its metrics left on the device (0-d means over seeds)."""
        b = self.batch_tensors(batch)
        if "future_obs" not in b:
            raise AgentConfigError(f"GCIQL.update: the batch needs 'future_obs' (sample it with "
                                   f"future_gamma={self.future_gamma})")
        return self._train_step(b["obs"], b["action"], b["next_obs"], b["discount"], b["future_obs"],
                                self.draw(b["obs"].shape[1]))

    def _update(self, obs, action, next_obs, discount, future_obs, r) -> dict[str, torch.Tensor]:
        """The eager engine: the objectives through autograd and ``torch.optim``."""
        v_loss, (context, out) = self.value_objective(obs, next_obs, discount, future_obs, r)
        self.value_opt.zero_grad(set_to_none=True)
        v_loss.sum().backward()
        self.value_opt.step()
        pi_loss = self.actor_objective(obs, action, context)
        self.actor_opt.zero_grad(set_to_none=True)
        pi_loss.sum().backward()
        self.actor_opt.step()
        soft_update(self.value_target, self.value, self.cfg.polyak)
        return out | {"actor_loss": pi_loss.detach()}

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def act(self, obs, task, eval: bool = True) -> torch.Tensor:
        """π(s, g): the Gaussian's mean clipped to [-1, 1] at evaluation, a clipped sample otherwise."""
        o = self.tensor(obs, self.obs_dim, "obs")
        mean, log_std = self.distribution(o, self.task_tensor(task, o.shape[1], self.obs_dim, "goal observation"))
        if not eval:
            mean = mean + torch.exp(log_std) * self.randn(*mean.shape[1:])
        return torch.clamp(mean, -1.0, 1.0)

    @torch.no_grad()
    def infer_task(self, obs, rewards) -> torch.Tensor:
        """The highest-reward state among the labelled samples (``S x obs_dim``): the goal
        GC-IQL is conditioned on for dense tasks (Chapter 3, Q2)."""
        o = self.tensor(obs, self.obs_dim, "obs")
        r = torch.as_tensor(rewards, dtype=torch.float32, device=self.device).reshape(-1, o.shape[1])
        best = r.expand(self.S, -1).argmax(-1)  # S
        return o[torch.arange(self.S, device=self.device), best]

    @torch.no_grad()
    def infer_task_from_goal(self, goal_obs) -> torch.Tensor:
        """The goal observation itself (``S x obs_dim``)."""
        return self.goal_tensor(goal_obs)[:, 0].clone()

    @torch.no_grad()
    def value_of(self, obs, goal) -> torch.Tensor:
        """``min(V_1, V_2)(s, g)`` (``S x n``)."""
        o = self.tensor(obs, self.obs_dim, "obs")
        return self.v(o, self.task_tensor(goal, o.shape[1], self.obs_dim, "goal observation")).min(1).values
