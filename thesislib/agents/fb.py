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
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from ..nets import soft_update
from . import losses
from .base import AgentConfigError, Nets, StackedAgent, mean_metrics, noisy_action
from .memory import MEMORY_MODELS, State, encoder_for
from .networks import StackedMLP, TwinHeads, normalise_rows


@dataclass(frozen=True)
class FBModelConfig:
    """F, B and the actor of the FB family (Table "Hyperparameters for FB and USF", Appendix C)."""

    d: int = 50
    """Latent dimension d (100 for the point-mass maze)."""
    d_maze: int = 100
    """d on the point-mass maze (:func:`~thesislib.agents.for_domain`)."""
    forward_hidden: tuple[int, ...] = (1024, 1024)
    """Hidden layers of F after its two preprocessors."""
    backward_hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden layers of B (its first block Linear -> LayerNorm -> Tanh; see ``input_norm``)."""
    preprocessor_hidden: tuple[int, ...] = (1024, 1024)
    """Hidden layers of the (s, a) and (s, z) preprocessors of F and the actor."""
    preprocessor_out: int = 512
    """Output width of each preprocessor."""
    actor_hidden: tuple[int, ...] = (1024, 1024)
    """Hidden layers of the actor's head after its two preprocessors. The thesis gives no
    depth ("a third feedforward MLP"); its code uses two hidden layers of 1024
    (``actor_hidden_layers: 2``), which the defaults (and `full`) take. The `default`
    grids' small configurations keep one (docs/thesis_settings.md)."""
    input_norm: str = "thesis"
    """Where Linear -> LayerNorm -> Tanh stands. ``"thesis"`` (Appendix C, "Misc.": "in
    the first layer of all MLPs to standardise the inputs"): the first block of every
    network that reads raw inputs, i.e. F's and the actor's preprocessors and B.
    ``"reference"``: as the thesis's code (``zero-shot-rl``), those are plain ReLU
    networks and only the actor's head, which reads the preprocessors' features, starts
    with LayerNorm -> Tanh (docs/learning_budget.md, "Parity"). Memory encoders (FB-M)
    and HILP's features keep their own LayerNorm -> Tanh either way (SPEC). A head with
    no hidden layer has no first block, so no norm."""


@dataclass(frozen=True)
class FBTrainConfig:
    """How FB-family agents train: the losses' coefficients, the optimiser and the engine (Appendix C)."""

    learning_steps: int = 1_000_000
    """Gradient steps per run (the thesis: 1M)."""
    batch_size: int = 512
    """Transitions per seed and step."""
    lr: float = 1e-4
    """Adam step size of F, B and the actor."""
    discount: float = 0.98
    """γ of the FB and USF losses."""
    discount_maze: float = 0.99
    """γ on the point-mass maze."""
    polyak: float = 0.01
    """Target network Polyak coefficient (target <- (1-polyak) target + polyak online)."""
    policy_noise_std: float = 0.2
    """σ of the Gaussian noise on the actor's action in the TD target and the actor loss."""
    policy_noise_clip: float = 0.3
    """That noise is clipped to ±this."""
    orthonormality_coef: float = 1.0
    """Weight of B's orthonormality regulariser (Eq. (FB orthonormality))."""
    z_mix_ratio: float = 0.5
    """Share of the batch whose z is B(s') of a shuffled state rather than a Gaussian draw."""
    grad_clip: float | None = 1.0
    """Element-wise clamp of F's, B's and the actor's gradients (Appendix G; the reference
    clamps the actor's too); None disables it."""
    amp: bool = False
    """bf16 autocast of the matmuls (CPU and CUDA); the losses stay in fp32."""
    engine: str = "eager"
    """How the FB family trains: "compiled" (one ``torch.compile``d pure-function update,
    :mod:`thesislib.agents.engine`; the `default` and `full` presets) or "eager" (autograd
    and ``torch.optim``: the reference, the fallback, and `smoke`, whose 40-update runs
    would spend more time compiling than training). FB-M and FB-stack compile too: their
    GRU is traced in its unrolled form (:meth:`~.memory.StackedGRU.unrolled`)."""


@dataclass(frozen=True)
class FBConservatismConfig:
    """The conservative penalty of VC-FB, MC-FB, DVC-FB and VC-SF (Chapter 3, Eqs. (VC-FB), (MC-FB); Appendix C)."""

    conservative_budget: float = 50.0
    """τ of the Lagrangian α (VC-FB, MC-FB, DVC-FB, VC-SF; Appendix C: 50)."""
    conservative_budget_d4rl: float = 45.0
    """τ on the D4RL data (Appendix C: 45)."""
    ood_action_samples: int = 2
    """N of the penalty's action samples (Eq. logsumexp); see ``penalty_samples``."""
    penalty_samples: str = "reference"
    """"reference" (every preset): the thesis's own code listing (Appendix G) and the
    zero-shot-rl code, on which τ = 50 was calibrated: 3N uniform actions at s, N policy
    actions at s, N at s' scored at s', and N copies of the dataset action; with N = 2,
    12 samples per state (SPEC). "thesis": the equation's N uniform, N at s and N at s',
    all scored at s (9 with N = 3), an option."""
    alpha_lr: float = 1e-4
    """Adam learning rate of log α (Lagrangian dual descent, Appendix C; SPEC)."""
    actor_lr_conservative: float = 3e-5
    """Actor learning rate of the conservative variants in the reference code (SPEC)."""

Conservative = Literal["none", "value", "measure", "directed"]
CONSERVATIVE = ("none", "value", "measure", "directed")
#: FB-M's memory models (Chapter 4); "none" is memory-free FB, "stack" is FB-stack
MEMORY = ("none", *MEMORY_MODELS)
#: which networks get a memory model (Chapter 4 failure-mode / memory-model figures)
MEMORY_ROUTES = ("all", "b_only", "f_pi_only")


@dataclass
class Prefix:
    """F's memory after the window's first ``L - 1`` (observation, action) tokens, and the
    latest observation: F's memory reads the last token ``(o_t, a)`` for any action ``a``
    from here, so the data action and the actor's action share the prefix (Eq. FB with
    memory: ``F(f_F(tau_t^L), z)``)."""

    state: State
    obs: torch.Tensor

    def detach(self) -> "Prefix":
        return Prefix(tuple(t.detach() for t in self.state), self.obs.detach())


@dataclass
class EpisodeMemory:
    """The actor's carried memory during a rollout (Appendix C, "Context Lengths": the
    hidden state is carried through the whole episode from zeros): the core's state, the
    previous action (zero at the first step) and, with ``eval_window``, the recent tokens."""

    state: State | None
    prev_action: torch.Tensor
    window: torch.Tensor | None = None


INPUT_NORMS = ("thesis", "reference")


def _norms(cfg) -> tuple[bool, bool]:
    """(input networks start with LayerNorm -> Tanh, the actor's head does), from
    ``cfg.input_norm`` (:class:`FBModelConfig`)."""
    where = getattr(cfg, "input_norm", "thesis")
    if where not in INPUT_NORMS:
        raise AgentConfigError(f"input_norm must be one of {INPUT_NORMS}, not {where!r}")
    return where == "thesis", where == "reference"


class ForwardNet(nn.Module):
    """``F(s, a, z)``: preprocessors of ``(s, a)`` and ``(s, z)`` -> twin heads -> ``S x 2 x n x d``.

    With ``memory`` (FB-M, Eq. FB with memory) the ``(s, a)`` preprocessor is a memory
    encoder over the window of ``(o, a)`` tokens; the ``(s, z)`` branch reads the latest
    observation (SPEC, FB-M).
    """

    def __init__(self, obs_dim: int, action_dim: int, d: int, cfg, gens, device, *, memory: str | None = None,
                 context: int = 1):
        super().__init__()
        pre = dict(input_norm=_norms(cfg)[0], output_activation="relu", device=device)
        self.memory = memory
        if memory is None:
            self.sa = StackedMLP(obs_dim + action_dim, cfg.preprocessor_hidden, cfg.preprocessor_out, gens, **pre)
        else:
            self.sa = encoder_for(memory, obs_dim + action_dim, cfg, gens, device, context=context)
        self.sz = StackedMLP(obs_dim + d, cfg.preprocessor_hidden, cfg.preprocessor_out, gens, **pre)
        self.heads = TwinHeads(2 * cfg.preprocessor_out, cfg.forward_hidden, d, gens, device=device)

    def embed_sz(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.sz(torch.cat([obs, z], -1))

    def prefix(self, tokens: torch.Tensor, obs: torch.Tensor) -> Prefix:
        """Run F's memory over ``tokens`` (``S x n x (L-1) x (obs+action)``) from zeros."""
        _, state = self.sa(tokens, last=0)
        return Prefix(state, obs)

    def embed_sa(self, x, action: torch.Tensor) -> torch.Tensor:
        """The ``(s, a)`` embedding: ``x`` is the observation (memory-free) or a :class:`Prefix`."""
        if self.memory is None:
            return self.sa(torch.cat([x, action], -1))
        y, _ = self.sa(torch.cat([x.obs, action], -1).unsqueeze(2), x.state, need_state=False)
        return y[:, :, 0]

    def from_sz(self, x, action: torch.Tensor, h_sz: torch.Tensor) -> torch.Tensor:
        """F with a precomputed ``(s, z)`` embedding (broadcast over action samples)."""
        h_sa = self.embed_sa(x, action)
        return self.heads(torch.cat([h_sa, h_sz.expand_as(h_sa)], -1))

    def forward(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.from_sz(obs, action, self.embed_sz(obs, z))


class BackwardNet(nn.Module):
    """``B(s)``, scaled to norm sqrt(d) (Appendix C); with ``memory``, ``B(f_B(tau^L))``
    over a window of ``(o, previous action)`` tokens ending at the state (Eq. FB with memory)."""

    def __init__(self, obs_dim: int, d: int, cfg, gens, device, *, memory: str | None = None,
                 action_dim: int = 0, context: int = 1):
        super().__init__()
        self.memory = None
        in_dim = obs_dim
        if memory is not None:
            self.memory = encoder_for(memory, obs_dim + action_dim, cfg, gens, device, context=context)
            in_dim = cfg.preprocessor_out
        self.net = StackedMLP(in_dim, cfg.backward_hidden, d, gens, input_norm=_norms(cfg)[0], device=device)
        self.radius = math.sqrt(d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: observations ``S x n x obs_dim``, or (memory) tokens ``S x n x L x (obs+action)``."""
        if self.memory is not None:
            y, _ = self.memory(x, need_state=False, last=1)
            x = y[:, :, -1]
        return normalise_rows(self.net(x), self.radius)


class Actor(nn.Module):
    """``π(s, z)``: preprocessors of ``s`` and ``(s, z)`` -> MLP -> tanh (Appendix C); with
    ``memory`` the ``s`` preprocessor is a memory encoder over ``(o, previous action)``
    tokens, ``π(f_π(tau^L), z)`` (Eq. FB with memory)."""

    def __init__(self, obs_dim: int, action_dim: int, d: int, cfg, gens, device, *, memory: str | None = None,
                 context: int = 1):
        super().__init__()
        inputs, head = _norms(cfg)
        pre = dict(input_norm=inputs, output_activation="relu", device=device)
        self.memory = memory
        if memory is None:
            self.s = StackedMLP(obs_dim, cfg.preprocessor_hidden, cfg.preprocessor_out, gens, **pre)
        else:
            self.s = encoder_for(memory, obs_dim + action_dim, cfg, gens, device, context=context)
        self.sz = StackedMLP(obs_dim + d, cfg.preprocessor_hidden, cfg.preprocessor_out, gens, **pre)
        self.head = StackedMLP(2 * cfg.preprocessor_out, cfg.actor_hidden, action_dim, gens,
                               input_norm=head, output_activation="tanh", device=device)

    def from_embedding(self, h_s: torch.Tensor, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """π from a precomputed ``s`` (or memory) embedding and the latest observation."""
        return self.head(torch.cat([h_s, self.sz(torch.cat([obs, z], -1))], -1))

    def forward(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.from_embedding(self.s(obs), obs, z)


def _q(F: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """``F^T z`` per head: ``S x 2 x ... x d`` with ``z`` ``S x ... x d`` -> ``S x 2 x ...``."""
    return (F * z.unsqueeze(1)).sum(-1)


def action_samples(agent, obs, next_obs, z, draws: dict | None = None, actor=None) -> tuple[torch.Tensor, torch.Tensor]:
    """The maximum-value approximator's action samples, Eq. (logsumexp Q).

    Returns ``(states, actions)`` of shape ``S x K x n x .``: ``thesis`` draws N
    uniform actions, N policy actions at s and N policy actions at s' (all
    evaluated at s, as the thesis's equation and CQL's code do); ``reference``
    draws 3N uniform, N at s, N at s' evaluated at s' (as the zero-shot-rl code).
    ``agent`` needs ``cfg``, ``actor``, ``rand``/``randn`` and ``action_dim`` (FB and USF have them).
    ``draws`` (``unif``, ``policy_noise``) are the random numbers if already drawn
    (:meth:`FB.draw`); ``actor`` the policy network to call (default ``agent.actor``).
    """
    cfg, N = agent.cfg, agent.cfg.ood_action_samples
    S, n, _ = obs.shape
    ref = cfg.penalty_samples == "reference"
    n_unif = 3 * N if ref else N
    draws = draws if draws is not None else penalty_draws(agent, n)
    actor = agent.actor if actor is None else actor
    unif = draws["unif"] * 2 - 1  # S x N x n x a
    rep = lambda x, k: x.unsqueeze(1).expand(S, k, *x.shape[1:])  # noqa: E731
    with torch.no_grad():
        noise = draws["policy_noise"]
        a_s = noisy_action(actor(rep(obs, N), rep(z, N)), noise[:, :N], cfg.policy_noise_std,
                           cfg.policy_noise_clip)
        a_next = noisy_action(actor(rep(next_obs, N), rep(z, N)), noise[:, N:], cfg.policy_noise_std,
                              cfg.policy_noise_clip)
    actions = torch.cat([unif, a_s, a_next], 1)
    states = torch.cat([rep(obs, n_unif + N), rep(next_obs if ref else obs, N)], 1)
    return states, actions


def penalty_draws(agent, n: int) -> dict[str, torch.Tensor]:
    """The random numbers of :func:`action_samples` for a batch of ``n``: uniform actions
    on [0, 1) (``S x K_u x n x a``) and the policy samples' smoothing noise (``S x 2N x n x a``)."""
    N = agent.cfg.ood_action_samples
    n_unif = 3 * N if agent.cfg.penalty_samples == "reference" else N
    return {"unif": agent.rand(n_unif, n, agent.action_dim), "policy_noise": agent.randn(2 * N, n, agent.action_dim)}


class FB(StackedAgent):
    """FB, VC-FB, MC-FB or DVC-FB (``conservative``), for ``len(seeds)`` seeds at once;
    with ``memory`` FB with memory (FB-M, Chapter 4) or FB-stack.

    ``cfg`` is a :class:`thesislib.agents.FBConfig` already resolved for the domain
    (``cfg.d``, ``cfg.discount``; see :func:`thesislib.agents.for_domain`).

    ``memory``: ``"none"`` (memory-free), one of :data:`~.memory.MEMORY_MODELS` or
    ``"auto"`` (``cfg.memory``, a GRU if that is ``"none"``). ``cfg.memory_route`` says
    which networks get a memory model (``all``, ``b_only``, ``f_pi_only``); F and π read
    ``cfg.context_length`` steps, B ``cfg.context_length_backward`` (FB-stack: both
    ``cfg.stack_frames``). A memory agent trains on window batches
    (:mod:`thesislib.data.sequences`, ``sequence_length`` steps), acts through
    :meth:`start_episode` / :meth:`act_step` when π has memory (``recurrent``) and infers
    tasks from reward-labelled trajectories when B has memory (``needs_trajectories``).
    """

    #: evaluated on every task at once (:func:`thesislib.evaluation.rollout_tasks`), with memory too
    batched_tasks = True

    _modules = ("F", "B", "actor", "F_target", "B_target")
    _optimisers = ("fb_opt", "actor_opt")

    _compiled_step = "compiled_fb_step"

    def __init__(self, obs_dim: int, action_dim: int, cfg, *, conservative: Conservative = "none",
                 memory: str = "none", seeds: Sequence[int] = (0,), device="cpu"):
        super().__init__(obs_dim, action_dim, seeds=seeds, device=device)
        if conservative not in CONSERVATIVE:
            raise AgentConfigError(f"conservative must be one of {CONSERVATIVE}, not {conservative!r}")
        if cfg.penalty_samples not in ("thesis", "reference"):
            raise AgentConfigError(f"penalty_samples must be 'thesis' or 'reference', not {cfg.penalty_samples!r}")
        _norms(cfg)
        self.cfg, self.conservative, self.d = cfg, conservative, int(cfg.d)
        self._setup_memory(memory)
        g, dev = self.generators, self.device
        fm, bm = dict(memory=self._f_mem, context=self.context_forward), \
            dict(memory=self._b_mem, action_dim=action_dim, context=self.context_backward)
        self.F = ForwardNet(obs_dim, action_dim, self.d, cfg, g, dev, **fm)
        self.B = BackwardNet(obs_dim, self.d, cfg, g, dev, **bm)
        self.actor = Actor(obs_dim, action_dim, self.d, cfg, g, dev, **fm)
        self.F_target = ForwardNet(obs_dim, action_dim, self.d, cfg, g, dev, **fm)
        self.B_target = BackwardNet(obs_dim, self.d, cfg, g, dev, **bm)
        self.nets = Nets(F=self.F, B=self.B, actor=self.actor, F_target=self.F_target, B_target=self.B_target)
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
            self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.alpha_lr, **fused)
            self._optimisers = (*self._optimisers, "alpha_opt")
            self._tensors = ("log_alpha",)
        self._amp = bool(cfg.amp)
        self._init_engine(cfg)

    def _setup_memory(self, memory: str) -> None:
        """Which networks get which memory model, their context lengths and the window
        length of the batches (Chapter 4, "Zero-Shot RL Methods with Memory")."""
        cfg = self.cfg
        kind = memory
        if memory == "auto":
            kind = getattr(cfg, "memory", "gru")
            kind = "gru" if kind == "none" else kind  # configs from before "gru" was the default
        if kind not in MEMORY:
            raise AgentConfigError(f"memory must be one of {MEMORY} or 'auto', not {memory!r}")
        route = getattr(cfg, "memory_route", "all") if kind not in ("none", "stack") else "all"
        if route not in MEMORY_ROUTES:
            raise AgentConfigError(f"memory_route must be one of {MEMORY_ROUTES}, not {route!r}")
        if kind != "none" and self.conservative != "none":
            raise AgentConfigError("FB-M / FB-stack are unregularised FB (Chapter 4): conservative must be 'none'")
        self.memory = kind
        on = kind != "none"
        self._f_mem = kind if on and route in ("all", "f_pi_only") else None
        self._b_mem = kind if on and route in ("all", "b_only") else None
        if kind == "stack":
            self.context_forward = self.context_backward = int(cfg.stack_frames)
        else:
            self.context_forward, self.context_backward = int(cfg.context_length), int(cfg.context_length_backward)
        if on and min(self.context_forward, self.context_backward) < 1:
            raise AgentConfigError("context lengths must be >= 1")
        #: steps per training window (0: transition batches); the window covers t-W+2..t+1
        self.sequence_length = max(self.context_forward + 1, self.context_backward, 2) if on else 0
        #: π carries a hidden state through an episode (evaluate with start_episode/act_step)
        self.recurrent = self._f_mem is not None
        #: B reads trajectories: tasks are inferred from reward-labelled windows
        self.needs_trajectories = self._b_mem is not None
        #: window length of the reward-labelled trajectories task inference needs
        self.label_context = self.context_backward if self.needs_trajectories else 0

    # ------------------------------------------------------------------ random draws
    def draw(self, n: int) -> dict[str, torch.Tensor]:
        """Every random number of one update on a batch of ``n``, from each seed's generator
        in the order the update uses them: the task mixture's sphere draw, mixing coin and
        shuffle (``z``, ``mix``, ``perm``), the target-policy / actor smoothing noise
        (``noise``), DVC-FB's goal shuffle (``perm_goal``) and the penalty's action samples
        (:func:`penalty_draws`). Both engines take them as inputs, so the compiled step is a
        pure function of (state, batch, draws) and sees the eager step's numbers."""
        r = {"z": self.randn(n, self.d), "mix": self.rand(n), "perm": self.randperm(n),
             "noise": self.randn(2, n, self.action_dim)}
        if self.conservative == "directed":
            r["perm_goal"] = self.randperm(n)
        if self.conservative != "none":
            r |= penalty_draws(self, n)
        return r

    def sample_z(self, obs: torch.Tensor, b_batch: torch.Tensor | None = None) -> torch.Tensor:
        """Appendix C, task sampling distribution: uniform on the sqrt(d) sphere, each
        replaced with probability ``z_mix_ratio`` by B(s) of a shuffled batch state
        (``b_batch``: B of the batch already computed, ``S x n x d``, as FB-M passes)."""
        n = obs.shape[1]
        r = {"z": self.randn(n, self.d), "mix": self.rand(n), "perm": self.randperm(n)}
        return self._task_mixture(self.nets, obs, r, b_batch)

    def _task_mixture(self, nets, obs, r, b_batch=None) -> torch.Tensor:
        S, n = obs.shape[:2]
        z = normalise_rows(r["z"], math.sqrt(self.d))
        mix = r["mix"] < self.cfg.z_mix_ratio
        perm = r["perm"]
        with torch.no_grad():
            if b_batch is None:
                zb = nets.B(torch.gather(obs, 1, perm.unsqueeze(-1).expand_as(obs))).detach()
            else:
                zb = torch.gather(b_batch.detach().float(), 1, perm.unsqueeze(-1).expand(S, n, self.d))
        return torch.where(mix.unsqueeze(-1), zb, z)

    # ------------------------------------------------------------------ update
    def update(self, batch, step: int = 0) -> dict[str, float]:
        """One gradient step of F, B (+ α) and the actor on a ``S x n`` batch (Algorithm VC-FB).

        A batch with windows (``seq_obs``, ``seq_action``, ``seq_prev_action`` and
        optionally B's own view ``seq_obs_backward``, :mod:`thesislib.data.sequences`)
        trains the memory networks; a memory agent needs one. Returns the metrics as
        floats (means over seeds); :meth:`update_tensors` leaves them on the device."""
        return {k: float(v) for k, v in self.update_tensors(batch, step).items()}

    def update_tensors(self, batch, step: int = 0) -> dict[str, torch.Tensor]:
        """:meth:`update` without reading its metrics back: 0-d tensors (means over seeds),
        so a training loop synchronises with the device only when it logs them."""
        b = self.batch_tensors(batch)
        seq = self._sequence_tensors(batch)
        if seq is None and self.memory != "none":
            raise AgentConfigError(f"FB with memory {self.memory!r} trains on windows of {self.sequence_length} "
                                   "steps: sample them with thesislib.data.sequences.sample_stacked_sequences")
        r = self.draw(b["obs"].shape[1])
        if self._engine() is not None:
            return self._compiled(b["obs"], b["action"], b["next_obs"], b["discount"], r, seq)
        metrics = self._update(b["obs"], b["action"], b["next_obs"], b["discount"], seq, r)
        return {k: v.detach().float().mean() for k, v in metrics.items()}

    def _sequence_tensors(self, batch) -> dict[str, torch.Tensor] | None:
        get = batch.get if isinstance(batch, dict) else lambda k, d=None: getattr(batch, k, d)
        if get("seq_obs") is None:
            return None
        out = {}
        for key, dim in (("seq_obs", self.obs_dim), ("seq_action", self.action_dim),
                         ("seq_prev_action", self.action_dim), ("seq_obs_backward", self.obs_dim)):
            value = get(key)
            if value is None:
                if key == "seq_obs_backward":
                    continue
                raise AgentConfigError(f"a window batch needs {key!r}")
            t = torch.as_tensor(value, dtype=torch.float32, device=self.device)
            if t.dim() == 3:
                t = t.unsqueeze(0).expand(self.S, *t.shape)
            if t.dim() != 4 or t.shape[0] != self.S or t.shape[-1] != dim:
                raise AgentConfigError(f"{key} must be S x n x W x {dim}, got {tuple(t.shape)}")
            out[key] = t
        if self.memory != "none" and out["seq_obs"].shape[2] < self.sequence_length:
            raise AgentConfigError(f"windows of {out['seq_obs'].shape[2]} steps are shorter than the "
                                   f"{self.sequence_length} this agent needs")
        return out

    def _inputs(self, nets, seq: dict[str, torch.Tensor]):
        """What each network reads from a window batch: F's memory prefix (online and
        target), π's embeddings at t and t+1, B's tokens (or latest observations for the
        memory-free networks). Window position ``W-2`` is t, ``W-1`` is t+1."""
        o_f = seq["seq_obs"]
        o_b = seq.get("seq_obs_backward", o_f)
        W = o_f.shape[2]
        t, Lf, Lb = W - 2, self.context_forward, self.context_backward
        obs, next_obs = o_f[:, :, t], o_f[:, :, t + 1]
        if self._b_mem is not None:  # B(f_B(tau_+)): (o, previous action) tokens ending at t+1
            b_in = torch.cat([o_b, seq["seq_prev_action"]], -1)[:, :, W - Lb:]
        else:
            b_in = o_b[:, :, t + 1]
        if self._f_mem is None:
            return obs, next_obs, obs, next_obs, None, None, b_in
        tok_f = torch.cat([o_f, seq["seq_action"]], -1)  # (o_tau, a_tau) tokens
        f_now = nets.F.prefix(tok_f[:, :, t - Lf + 1:t], obs)  # first L-1 tokens, from zeros
        with torch.no_grad():  # target window: t-L+2 .. t, then (o_{t+1}, a') at the end
            f_next = nets.F_target.prefix(tok_f[:, :, t - Lf + 2:t + 1], next_obs)
        h_pi = self._pi_embeddings(nets, seq)
        return obs, next_obs, f_now, f_next, h_pi[:, :, -2], h_pi[:, :, -1].detach(), b_in

    def _pi_embeddings(self, nets, seq: dict[str, torch.Tensor]) -> torch.Tensor:
        """π's memory embeddings at t and t+1 (``S x n x 2 x h``): π reads (o_tau, a_{tau-1})
        tokens from t-L+1, and one pass gives both."""
        o_f = seq["seq_obs"]
        t = o_f.shape[2] - 2
        h_pi, _ = nets.actor.s(torch.cat([o_f, seq["seq_prev_action"]], -1)[:, :, t - self.context_forward + 1:],
                               need_state=False, last=2)
        return h_pi

    def _pi(self, nets, h_s, obs, z):
        return nets.actor(obs, z) if h_s is None else nets.actor.from_embedding(h_s, obs, z)

    def _autocast(self):
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self._amp)

    def fb_objective(self, nets, obs, action, next_obs, discount, seq, r, alpha_of):
        """F's and B's loss on a batch, Eq. (FB loss) + the orthonormality regulariser, plus
        α times the conservative penalty, Eq. (VC-FB / MC-FB / DVC-FB loss), summed over seeds.

        ``nets`` are the networks to read (:class:`Nets`: the agent's own, or the compiled
        engine's swapped parameters), ``r`` the update's :meth:`draw`, ``alpha_of(penalty)``
        the α to weigh the penalty with after its dual step (Eq. α Lagrangian). Returns
        ``(loss, (context, metrics))``; the context is what the actor's step reads."""
        cfg = self.cfg
        Bn = None
        if seq is None:  # transitions: every network reads the observations
            f_now, f_next, pi_now, pi_next, b_in = obs, next_obs, None, None, next_obs
            z = self._task_mixture(nets, obs, r)
        else:  # windows (Eq. FB with memory); z's B(s) mixture reuses this batch's B
            with self._autocast():
                obs, next_obs, f_now, f_next, pi_now, pi_next, b_in = self._inputs(nets, seq)
                Bn = nets.B(b_in)
            z = self._task_mixture(nets, obs, r, Bn)
        noise = r["noise"]  # target-policy and actor smoothing noise
        with self._autocast():
            # ---- FB update, Eq. (FB loss)
            with torch.no_grad():
                next_a = noisy_action(self._pi(nets, pi_next, next_obs, z), noise[:, 0], cfg.policy_noise_std,
                                      cfg.policy_noise_clip)
                tF = nets.F_target.from_sz(f_next, next_a, nets.F_target.embed_sz(next_obs, z))  # S x 2 x n x d
                tB = nets.B_target(b_in)  # S x n x d
                tM = torch.minimum(*(tF @ tB.unsqueeze(1).transpose(-2, -1)).float().unbind(1)).detach()  # S x n x n
            h_sz = nets.F.embed_sz(obs, z)
            Fo = nets.F.from_sz(f_now, action, h_sz)  # S x 2 x n x d
            if Bn is None:
                Bn = nets.B(b_in)  # S x n x d
            M = (Fo @ Bn.unsqueeze(1).transpose(-2, -1)).float()  # S x 2 x n x n
            gamma = (cfg.discount * discount).unsqueeze(1)  # S x 1 x n
            fb = losses.fb_measure_loss(M, tM.unsqueeze(1), gamma).sum(1)  # S
            orth = losses.orthonormality_loss(Bn.float())  # S
            loss = fb + cfg.orthonormality_coef * orth
            out = {"fb_loss": fb.detach(), "orth_loss": orth.detach()}
            # ---- conservative update, Eq. (logsumexp), (α Lagrangian)
            if self.conservative != "none":
                penalty = self._penalty(nets, obs, action, next_obs, z, Fo, h_sz, Bn, M, r)
                alpha = alpha_of(penalty)
                loss = loss + alpha * penalty
                out |= {"penalty": penalty.detach(), "alpha": alpha}
        out["q"] = torch.minimum(*_q(Fo.detach().float(), z).unbind(1)).mean(-1)
        f_pi = f_now.detach() if isinstance(f_now, Prefix) else f_now
        context = {"obs": obs, "z": z, "f_pi": f_pi}
        if pi_now is not None:
            context["pi_now"] = pi_now
        return loss.sum(), (context, out)

    def actor_objective(self, nets, context, noise):
        """The actor's loss, maximise ``min(F_1^T z, F_2^T z)`` at ``π(s, z)`` plus smoothing
        noise (Appendix C "Actor"), per seed. F's weights are read, not trained, here: the
        F of after its own step, whole (its (s, z) embedding recomputed, as the reference
        code calls F afresh)."""
        cfg = self.cfg
        obs, z = context["obs"], context["z"]
        with self._autocast():
            a = noisy_action(self._pi(nets, context.get("pi_now"), obs, z), noise[:, 1], cfg.policy_noise_std,
                             cfg.policy_noise_clip)
            Q = _q(nets.F.from_sz(context["f_pi"], a, nets.F.embed_sz(obs, z)).float(), z)  # S x 2 x n
            return losses.actor_loss(Q[:, 0], Q[:, 1])  # S

    def _update(self, obs, action, next_obs, discount, seq=None, r=None) -> dict[str, torch.Tensor]:
        """The eager engine: :meth:`fb_objective` through autograd and ``torch.optim``."""
        cfg = self.cfg
        r = self.draw(obs.shape[1]) if r is None else r
        loss, (context, out) = self.fb_objective(
            self.nets, obs, action, next_obs, discount, seq, r,
            lambda penalty: self.tune_alpha(penalty, cfg.conservative_budget))
        self.fb_opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip is not None:  # element-wise clamp (Appendix G, VC-FB update step)
            grads = [p.grad for p in self.fb_opt.param_groups[0]["params"] if p.grad is not None]
            torch._foreach_clamp_min_(grads, -cfg.grad_clip)
            torch._foreach_clamp_max_(grads, cfg.grad_clip)
        self.fb_opt.step()

        # ---- actor update, after F's step (as the reference code orders them)
        pi_loss = self.actor_objective(self.nets, context, r["noise"])
        params = list(self.actor.parameters())
        grads = torch.autograd.grad(pi_loss.sum(), params)  # no gradient into F's weights
        for p, g in zip(params, grads):
            # autograd.grad keeps no layout contract (S4d's complex parameters get strided
            # views), and the fused Adam kernel reads a gradient as if laid out like its parameter
            p.grad = g.contiguous()
        if cfg.grad_clip is not None:  # the actor's gradients are clamped too (the reference's update_actor)
            actor_grads = [p.grad for p in params]
            torch._foreach_clamp_min_(actor_grads, -cfg.grad_clip)
            torch._foreach_clamp_max_(actor_grads, cfg.grad_clip)
        self.actor_opt.step()

        # ---- Polyak targets
        for tgt, src in ((self.F_target, self.F), (self.B_target, self.B)):
            soft_update(tgt, src, cfg.polyak)
        return out | {"actor_loss": pi_loss.detach()}

    def _penalty(self, nets, obs, action, next_obs, z, Fo, h_sz, Bn, M, r) -> torch.Tensor:
        """The conservative penalty of the chosen variant, summed over the two heads (``S``)."""
        S, n, _ = obs.shape
        if self.conservative == "directed":  # z = B(s_g), s_g ~ D (Eq. DVC-FB loss)
            with torch.no_grad():
                perm = r["perm_goal"]
                z = nets.B(torch.gather(next_obs, 1, perm.unsqueeze(-1).expand_as(next_obs))).detach()
            h_sz = nets.F.embed_sz(obs, z)
            Fo = nets.F.from_sz(obs, action, h_sz)
        states, actions = action_samples(self, obs, next_obs, z, r, actor=nets.actor)
        K = actions.shape[1]
        if self.cfg.penalty_samples == "reference":
            h = nets.F.embed_sz(states.reshape(S, K * n, -1), z.repeat(1, K, 1))
        else:
            h = h_sz.repeat(1, K, 1)
        Fk = nets.F.from_sz(states.reshape(S, K * n, -1), actions.reshape(S, K * n, -1), h)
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
        if self.recurrent:
            raise AgentConfigError("this agent's policy has memory: roll it out with start_episode() and act_step()")
        o = self.tensor(obs, self.obs_dim, "obs")
        mu = self.actor(o, self.task_tensor(task, o.shape[1]))
        if eval:
            return mu
        return noisy_action(mu, self.randn(*mu.shape[1:]), self.cfg.policy_noise_std, self.cfg.policy_noise_clip)

    @torch.no_grad()
    def infer_task(self, obs, rewards) -> torch.Tensor:
        """``z = sqrt(d) normalise(E[r B(s)])`` from reward-labelled states (Chapter 3
        preliminaries); ``obs`` ``n x obs_dim`` (or per seed), ``rewards`` ``n``."""
        if self.needs_trajectories:
            raise AgentConfigError("B has memory: infer tasks from reward-labelled trajectories "
                                   "(infer_task_from_trajectories)")
        o = self.tensor(obs, self.obs_dim, "obs")
        r = torch.as_tensor(rewards, dtype=torch.float32, device=self.device).reshape(-1, o.shape[1])
        return losses.fb_task(self.B(o), r.expand(self.S, -1))

    @torch.no_grad()
    def infer_task_from_trajectories(self, seq_obs, seq_prev_action, rewards, chunk: int = 2048) -> torch.Tensor:
        """Chapter 4's task inference, ``z = E[R(s) B(f_B(tau^L))]`` over reward-labelled
        trajectories, normalised to sqrt(d) like Eq. (z inference).

        ``seq_obs`` ``k x W x obs_dim`` and ``seq_prev_action`` ``k x W x action_dim``
        (or per seed) end at the labelled state (zero-padded before its episode's start,
        :func:`thesislib.data.sequences.windows`); B reads the last
        ``context_backward`` steps. A memory-free B reads the last observation."""
        o = torch.as_tensor(seq_obs, dtype=torch.float32, device=self.device)
        a = torch.as_tensor(seq_prev_action, dtype=torch.float32, device=self.device)
        if o.dim() == 3:
            o, a = o.unsqueeze(0).expand(self.S, *o.shape), a.unsqueeze(0).expand(self.S, *a.shape)
        if o.shape[-1] != self.obs_dim or a.shape[-1] != self.action_dim or o.shape[:3] != a.shape[:3]:
            raise AgentConfigError(f"trajectories must be k x W x {self.obs_dim} and k x W x {self.action_dim}, "
                                   f"got {tuple(o.shape)} and {tuple(a.shape)}")
        r = torch.as_tensor(rewards, dtype=torch.float32, device=self.device).reshape(-1, o.shape[1])
        if self._b_mem is not None and o.shape[2] < self.context_backward:
            raise AgentConfigError(f"B reads {self.context_backward} steps; the trajectories have {o.shape[2]}")
        parts = []
        for i in range(0, o.shape[1], chunk):
            if self._b_mem is None:
                parts.append(self.B(o[:, i:i + chunk, -1]))
            else:
                tokens = torch.cat([o[:, i:i + chunk], a[:, i:i + chunk]], -1)[:, :, -self.context_backward:]
                parts.append(self.B(tokens))
        return losses.fb_task(torch.cat(parts, 1), r.expand(self.S, -1))

    # ------------------------------------------------------------------ rollouts with memory
    def start_episode(self, n: int) -> EpisodeMemory:
        """Zero memory for ``n`` environments per seed at the start of an episode."""
        prev = torch.zeros(self.S, n, self.action_dim, device=self.device)
        if self._f_mem is None:
            return EpisodeMemory(None, prev)
        window = torch.zeros(self.S, n, 0, self.obs_dim + self.action_dim, device=self.device)
        return EpisodeMemory(self.actor.s.zero_state(self.S, n), prev, window)

    @torch.no_grad()
    def act_step(self, obs, task, memory: EpisodeMemory, eval: bool = True) -> torch.Tensor:
        """One rollout step of π with memory: reads the token ``(o_t, a_{t-1})``, carries the
        hidden state in ``memory`` (updated in place) and returns ``S x n x action_dim``.

        ``cfg.eval_window`` ``None``: the state is carried through the whole episode from
        zeros (the thesis's evaluation); an int ``w``: the last ``w`` tokens are
        re-encoded from zeros each step (the training windows' view)."""
        o = self.tensor(obs, self.obs_dim, "obs")
        if self._f_mem is None:
            mu = self.actor(o, self.task_tensor(task, o.shape[1]))
        else:
            token = torch.cat([o, memory.prev_action], -1).unsqueeze(2)
            w = getattr(self.cfg, "eval_window", None)
            if w:
                memory.window = torch.cat([memory.window, token], 2)[:, :, -int(w):]
                y, _ = self.actor.s(memory.window, need_state=False, last=1)
            else:
                y, memory.state = self.actor.s(token, memory.state)
            mu = self.actor.from_embedding(y[:, :, -1], o, self.task_tensor(task, o.shape[1]))
        a = mu if eval else noisy_action(mu, self.randn(*mu.shape[1:]), self.cfg.policy_noise_std,
                                         self.cfg.policy_noise_clip)
        memory.prev_action = a
        return a

    @torch.no_grad()
    def infer_task_from_goal(self, goal_obs) -> torch.Tensor:
        """``z = B(g)`` for a goal state (the maze protocol of the reference code)."""
        if self.needs_trajectories:
            raise AgentConfigError("B has memory: a goal needs a trajectory (infer_task_from_trajectories)")
        return self.B(self.goal_tensor(goal_obs))[:, 0]

    @torch.no_grad()
    def q_value(self, obs, action, task) -> torch.Tensor:
        """Predicted ``Q = min(F_1, F_2)^T z`` (``S x n``): the overestimation figure's y-axis."""
        if self._f_mem is not None:
            raise AgentConfigError("F has memory: its Q needs a trajectory, not a state")
        o = self.tensor(obs, self.obs_dim, "obs")
        a = self.tensor(action, self.action_dim, "action")
        z = self.task_tensor(task, o.shape[1])
        return torch.minimum(*_q(self.F(o, a, z), z).unbind(1))
