"""Run sizes: the ``smoke``, ``default`` and ``full`` presets.

One preset fixes how large every experiment of every chapter is.

* ``smoke``   exists so that the test suite exercises every code path in minutes.
* ``default`` is the largest size at which each chapter notebook finishes within about an
  hour on a 2-core CPU. At this size Chapters 3 and 4's agents do not yet learn enough to
  decide the thesis's claims there (docs/learning_budget.md); the notebooks say so.
* ``full``    carries the thesis's own hyperparameters (Appendix C tables) and is meant
  for GPUs, spread over many machines with :mod:`thesislib.sweep`.

Presets are frozen dataclasses. Ask for one with :func:`get_preset`; derive a variant
with :func:`dataclasses.replace` (configs are hashed for the results cache, so a changed
field always means a new run).
"""

from __future__ import annotations

import calendar
import dataclasses
from dataclasses import dataclass, field
from typing import Literal


class UnknownPresetError(ValueError):
    """Raised for a preset name that does not exist."""


# --------------------------------------------------------------------------------------
# Chapter 2: background demonstrations (sizes of the small didactic experiments)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BackgroundConfig:
    """Sizes of the Chapter 2 demos (``notebooks/ch02_background.py``)."""

    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Independent runs per stochastic experiment."""
    gamma: float = 0.95
    """Discount of the tabular gridworld demos."""
    # (a) model-free control in the gridworld
    control_steps: int = 20_000
    """Environment steps given to Q-learning and to REINFORCE."""
    # (b) overestimation: single critic vs TD3's clipped double-Q
    td3_steps: int = 6_000
    """Online environment steps (= critic updates) per overestimation run."""
    td3_hidden: int = 64
    """Width of the two hidden layers of the TD3 actor and critics in the demo."""
    # (c) successor representations, successor features and FB from data
    sr_transitions: int = 20_000
    """Reward-free transitions collected by a uniform policy for learned SFs/FB."""
    fb_steps: int = 3_000
    """Gradient steps of the discrete-action FB model."""
    fb_dim: int = 32
    """Representation dimension d of the demo FB model."""
    fb_hidden: int = 128
    """Width of the demo F and B networks."""
    # (d) offline RL: the behaviour-cloning <-> RL continuum
    offline_transitions: int = 5_000
    """Size of the offline dataset of the continuum demo."""
    offline_steps: int = 3_000
    """Gradient steps per offline method."""
    td3bc_lambdas: tuple[float, ...] = (0.0, 0.1, 1.0, 10.0, 100.0)
    """TD3-BC lambda sweep (0 is pure behaviour cloning)."""
    # (e) one-step model-based control
    planner_budgets: tuple[int, ...] = (16, 64, 256)
    """Action sequences evaluated per planning step (summed over iterations)."""
    planner_episodes: int = 4
    """Evaluation episodes per planner and budget."""
    model_transitions: int = 4_000
    """Random transitions used to fit the dynamics model."""
    # (f) memory
    memory_updates: int = 400
    """Policy-gradient updates of the memory demo."""
    memory_delay: int = 8
    """Steps between the cue and the decision in the recall task."""


# --------------------------------------------------------------------------------------
# Chapters 3-4: forward-backward representations and offline baselines
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FBConfig:
    """FB / USF hyperparameters, Table "Hyperparameters for FB and USF" (Appendix C).

    Conservative FB (VC-FB, MC-FB, DVC-FB) adds ``conservative_budget`` and
    ``ood_action_samples``; FB-M adds the memory fields.
    """

    d: int = 50
    """Latent dimension d (100 for the point-mass maze)."""
    d_maze: int = 100
    forward_hidden: tuple[int, ...] = (1024, 1024)
    backward_hidden: tuple[int, ...] = (256, 256, 256)
    preprocessor_hidden: tuple[int, ...] = (1024, 1024)
    preprocessor_out: int = 512
    actor_hidden: tuple[int, ...] = (1024,)
    """Hidden layers of the actor's head after its two preprocessors (reference code: one)."""
    policy_noise_std: float = 0.2
    policy_noise_clip: float = 0.3
    learning_steps: int = 1_000_000
    batch_size: int = 512
    lr: float = 1e-4
    actor_lr_conservative: float = 3e-5
    """Actor learning rate of the conservative variants in the reference code (SPEC)."""
    discount: float = 0.98
    discount_maze: float = 0.99
    polyak: float = 0.01
    """Target network Polyak coefficient (target <- (1-polyak) target + polyak online)."""
    orthonormality_coef: float = 1.0
    z_inference_labels: int = 10_000
    z_mix_ratio: float = 0.5
    conservative_budget: float = 50.0
    conservative_budget_d4rl: float = 45.0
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
    grad_clip: float | None = 1.0
    """Element-wise clamp of F's, B's and the actor's gradients (Appendix G; the reference
    clamps the actor's too); None disables it."""
    amp: bool = False
    """bf16 autocast of the matmuls (CPU and CUDA); the losses stay in fp32."""
    engine: str = "eager"
    """How the FB family trains: "compiled" (one ``torch.compile``d pure-function update,
    :mod:`thesislib.agents.engine`; the `default` and `full` presets) or "eager" (autograd
    and ``torch.optim``: the reference, the fallback, and `smoke`, whose 40-update runs
    would spend more time compiling than training). FB-M and FB-stack train eagerly."""
    memory_embed: int = 512
    """Width of the linear embedding through which every memory model (GRU, transformer,
    S4d) reads its (observation, action) inputs."""
    gru_hidden: int = 512
    """Hidden units of FB-M's GRU (the thesis: 512); ``memory_state_size`` overrides it in
    the memory-model comparison."""
    context_length: int = 32
    """L of F and π (the thesis: 32, Chapter 4 "Implementation" and Table "Hyperparameters")."""
    context_length_backward: int = 32
    """L of B: the thesis's L = 32 for every memory model (its text and table; the
    reference's README suggests 8 for B). Smaller presets shrink both, with the reason stated."""
    transformer_heads: int = 4
    transformer_dim: int = 32
    # ---- FB with memory (Chapter 4; Appendix C "FB With Memory", "Context Lengths")
    memory: str = "gru"
    """FB-M's memory model: "gru", "transformer" or "s4d". Only agent ``fbm`` reads it:
    ``fb`` is always memory-free and ``fb_stack`` always stacks frames."""
    memory_route: str = "all"
    """Which networks get memory: "all", "b_only" or "f_pi_only" (Fig. chapter4/memory-models)."""
    memory_layers: int = 1
    """Layers of the GRU / transformer / S4d memory core."""
    s4d_dim: int = 32
    """S4d model dimension (Table "Hyperparameters for FB and USF": 32)."""
    s4d_state: int = 32
    """S4d states per channel (32 x 32 = 1024 numbers of hidden state)."""
    memory_state_size: int | None = None
    """Equal hidden-state size for the memory-model comparison (the thesis: 32**2 = 1024):
    the GRU's width and S4d's dim x states; None: ``gru_hidden`` and ``s4d_state``."""
    stack_frames: int = 4
    """FB-stack: the most recent (observation, action) pairs stacked (Mnih et al. 2015)."""
    eval_window: int | None = None
    """None: the actor's hidden state is carried through the episode from zeros (the
    thesis); an int w: the last w steps are re-encoded from zeros at every step."""
    eval_every: int = 20_000
    eval_episodes: int = 10
    dataset_transitions: int | None = None
    """None: the whole dataset; an int sub-samples uniformly (the thesis's 100k sets)."""
    # ---- USF baselines (SF-LAP, HILP, VC-SF; Appendix C "Universal Successor Features")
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
    hilp_expectile: float = 0.5
    hilp_polyak: float = 0.005
    """EMA coefficient of HILP's target φ networks (SPEC)."""
    hilp_goal_future: float = 0.99
    """HILP's goals: a Geometric(1 - 0.99) future state of the same episode ..."""
    hilp_random_goal: float = 0.375
    """... replaced by a random dataset state with this probability (SPEC)."""
    hilp_mean_momentum: float = 0.005
    """Momentum of the running mean subtracted from φ ("centred" features, SPEC)."""


@dataclass(frozen=True)
class OfflineBaselineConfig:
    """CQL / offline TD3 / GC-IQL, Table "Hyperparameters for CQL, Offline TD3, and GC-IQL"."""

    critic_hidden: tuple[int, ...] = (1024, 1024)
    actor_hidden: tuple[int, ...] = (1024, 1024)
    learning_steps: int = 1_000_000
    batch_size: int = 1024
    lr: float = 1e-4
    discount: float = 0.98
    discount_maze: float = 0.99
    polyak: float = 0.01
    cql_action_samples: int = 3
    cql_alpha: float = 0.01
    cql_lagrange: bool = False
    """The thesis's table: "CQL Lagrange: False" (the reference's command line defaults to
    a Lagrangian CQL with τ = 50; ``True`` gives that form)."""
    cql_polyak: float = 0.005
    """CQL's target-critic Polyak coefficient (the reference's ``agents/cql``: 0.005)."""
    cql_init_temperature: float = 0.1
    """SAC's entropy temperature at the start (the reference's ``agents/cql``: 0.1)."""
    cql_entropy_backup: bool = True
    """SAC's soft backup ``r + γ (min Q'(s', a') - T log π(a'|s'))``, as the reference's
    ``agents/cql``; False: the plain clipped double-Q backup."""
    td3_policy_noise_std: float = 0.2
    td3_policy_noise_clip: float = 0.3
    iql_temperature: float = 1.0
    """β of GC-IQL's advantage weight exp(β A) (HIQL multiplies by it; 1 in the thesis)."""
    iql_expectile: float = 0.7
    iql_weight_clip: float = 100.0
    """GC-IQL's advantage weights are clipped at 100 (SPEC)."""
    gciql_goal_probs: tuple[float, float, float] = (0.2, 0.5, 0.3)
    """GC-IQL goal prior (Appendix C): P(current state), P(future state), P(random state)."""
    gciql_goal_future: float = 0.99
    """Future goals are Geometric(1 - 0.99) steps ahead in the same episode (HIQL, SPEC)."""
    cql_lagrange_budget: float = 50.0
    """Budget τ of CQL's Lagrangian α, the reference code's command-line default (only used
    when ``cql_lagrange``: the thesis's table says "CQL Lagrange: False", which every preset follows)."""
    td3_actor_delay: int = 1
    """Actor (and target-actor) update every k critic steps: 1 as in ExORL's TD3, which the
    thesis adopts (Appendix C); Fujimoto et al.'s TD3 uses 2."""
    td3_target_actor: bool = False
    """False: the target action comes from the online actor (ExORL); True: from a Polyak
    target actor (Fujimoto et al. 2018)."""


@dataclass(frozen=True)
class DatasetsConfig:
    """Datasets collected here when no ExORL download is available (Appendix B)."""

    episodes: int = 100
    """Episodes per domain and agent (1,000 steps each; jaco 250): 100 = the thesis's 100k sets."""
    agents: tuple[str, ...] = ("random", "diayn", "rnd")
    domains: tuple[str, ...] = ("walker", "quadruped", "point_mass_maze", "jaco", "cheetah")
    explore_hidden: int = 256
    """Width of the RND/DIAYN actor-critic (URLB: 1024)."""
    explore_batch: int = 256
    """RND/DIAYN batch size (URLB: 1024)."""
    explore_lr: float = 1e-4
    """Adam step size of the RND/DIAYN networks (URLB: 1e-4)."""
    explore_envs: int = 8
    """Environments the RND/DIAYN collector steps in lock-step (one batched actor call per step)."""
    explore_update_every: int = 8
    """One RND/DIAYN update every this many environment steps, all environments counted
    (URLB: 2 with one environment; 8 with 8 environments = one update per lock-step)."""

    def explore_fields(self) -> dict:
        """The explorer's ``explore_*`` fields, as a cached collection's config
        (:class:`~thesislib.data.base_collection.BaseCollection`, Chapter 4's
        ``DynamicsCollection``) takes them."""
        return {"explore_hidden": self.explore_hidden, "explore_batch": self.explore_batch,
                "explore_lr": self.explore_lr, "explore_envs": self.explore_envs,
                "explore_update_every": self.explore_update_every}


# --------------------------------------------------------------------------------------
# Chapter 3: conservative zero-shot RL from low-quality data
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ConservativeConfig:
    """What the Chapter 3 notebook trains, on which data, at a preset's size.

    The thesis's protocol (Chapter 3, "Experiments"): 4 domains x 3 ExORL datasets, each
    sub-sampled to 100k transitions and in full, 5 seeds, 1M learning steps, every method.
    Without an ExORL download the package collects one *base* collection per (domain,
    dataset) and sub-samples the 100k sets from it, as the thesis's 100k sets are uniform
    sub-samples of ExORL's long collections.
    """

    settings: tuple[tuple[str, str, tuple[str, ...]], ...] = tuple(
        (d, a, ("fb", "vcfb", "mcfb", "dvcfb", "vcsf", "sf_lap", "gciql", "cql", "td3"))
        for d in ("walker", "quadruped", "point_mass_maze", "jaco") for a in ("rnd", "diayn", "random"))
    """(domain, dataset, methods) trained on the ``transitions``-sized sub-samples: the main results."""
    transitions: int = 100_000
    """Size of the sub-sampled sets (the thesis's 100k; seed 42, SPEC)."""
    base_episodes: tuple[tuple[str, str, int], ...] = ()
    """(domain, dataset, episodes) of the base collections the package collects when no
    ExORL download is found; unlisted pairs get ``default_base_episodes``."""
    default_base_episodes: int = 10_000
    full_methods: tuple[str, ...] = ("fb", "vcfb", "mcfb")
    """Methods trained on the whole base collections (Table chapter3/full-dataset-summary)."""
    full_settings: tuple[tuple[str, str], ...] | None = None
    """(domain, dataset) pairs trained in full; None: every pair of ``settings``."""
    sizes: tuple[int, ...] = (100_000, 1_000_000, 10_000_000)
    """RND sizes of Fig. "dataset size performance" (sub-samples of the same base set; a size
    at or above the base collection's means the whole collection)."""
    size_domains: tuple[str, ...] = ("walker", "quadruped", "point_mass_maze", "jaco")
    size_methods: tuple[str, ...] = ("fb", "vcfb", "mcfb")
    overestimate_sizes: tuple[int, ...] = (10_000, 100_000, 1_000_000, 10_000_000)
    """Dataset sizes of Fig. chapter3/overestimate (FB on the maze, RND and RANDOM)."""
    tau_sweep: tuple[float, ...] = (1.0, 5.0, 10.0, 50.0, 100.0)
    """Conservative budgets τ of the appendix sensitivity figure (VC-FB, MC-FB; maze RND, 100k);
    empty: not run."""
    samples_sweep: tuple[int, ...] = (1, 3, 10)
    """Action samples N per source of the penalty (appendix sensitivity figure); empty: not run."""
    sweep_methods: tuple[str, ...] = ("vcfb", "mcfb")
    sweep_settings: tuple[tuple[str, str], ...] = (("walker", "rnd"), ("walker", "random"),
                                                   ("point_mass_maze", "rnd"), ("point_mass_maze", "random"))
    """(domain, dataset) pairs of the τ and N sweeps, one panel each (the thesis's appendix
    figures: walker and the maze x RND and RANDOM, 3 seeds), on ``transitions``-sized sets."""
    didactic_methods: tuple[str, ...] = ("fb", "vcfb")
    didactic_tasks: tuple[str, ...] = ("point_mass_maze_reach_top_left", "point_mass_maze_reach_top_right")
    """The didactic example's two goals, the thesis's figure's (SPEC): the top-left room's
    goal (-0.15, 0.15), near the start and reachable without a left action, and the
    top-right room's (0.15, 0.15). The start is in the top-left room; no action moves left."""
    d4rl: tuple[tuple[str, str], ...] = tuple((e, k) for e in ("walker2d", "halfcheetah")
                                              for k in ("medium", "medium-replay", "medium-expert"))
    """(environment, dataset kind) pairs of the D4RL experiment (Q4, Fig. chapter3/d4rl-performance);
    empty: not run."""
    d4rl_methods: tuple[str, ...] = ("fb", "vcfb", "mcfb", "sf_lap", "cql")
    d4rl_seeds: tuple[int, ...] = (0, 1, 2)
    """Seeds of the D4RL runs (the thesis's D4RL table: 3; ExORL: 5)."""
    d4rl_source: str = "minari"
    """``minari``: the local Minari store (nothing is downloaded); ``generated``: datasets
    made here by stable-baselines3 SAC (:func:`thesislib.data.d4rl.generate`) at ``d4rl_generate``."""
    d4rl_generate: tuple[int, ...] = ()
    """(medium_train_steps, expert_train_steps, transitions) of the generated D4RL sets."""
    d4rl_tau_sweep: tuple[float, ...] = (1.0, 5.0, 10.0, 45.0, 100.0)
    """Budgets τ of the appendix's D4RL sensitivity figure (VC-FB on ``d4rl_sweep_data``); empty: not run."""
    d4rl_sweep_data: tuple[str, str] = ("walker2d", "medium-expert")
    finetune_methods: tuple[str, ...] = ("fb", "vcfb", "mcfb")
    """Methods of the offline-finetuning experiment (pre-trained on RANDOM-``transitions``,
    finetuned on RND-``transitions`` and full RND; Appendix "Downstream Finetuning"); empty: not run."""
    finetune_domain: str = "walker"
    finetune_steps: int | None = 250_000
    """Finetuning steps (the thesis: 250k); None: the config's learning steps."""
    online_steps: int = 500_000
    """Environment steps of online finetuning (the thesis's text: 500k; its figure's caption
    says 250k); 0: not run. One update per environment step."""
    online_eval_every: int = 20_000
    online_task: str = "walker_run"
    """The task the deployed agent acts for (the thesis does not name it)."""
    fb: FBConfig | None = None
    """FB-family config of every Chapter 3 run; None: the preset's ``fb``."""
    offline: OfflineBaselineConfig | None = None
    """CQL / TD3 / GC-IQL config; None: the preset's ``offline``."""
    max_episode_steps: int | None = None
    """Cut evaluation episodes short (smoke only: the tasks' own time limits otherwise)."""
    workers: int = 2
    """Runs trained at once by the local executor (one thread each)."""

    def __post_init__(self):
        for domain, algo, methods in self.settings:
            if not methods:
                raise ValueError(f"setting ({domain}, {algo}) lists no methods")
        if self.transitions <= 0 or any(n <= 0 for n in (*self.sizes, *self.overestimate_sizes)):
            raise ValueError("dataset sizes must be positive")
        if self.finetune_methods and self.online_steps and not self.online_task.startswith(f"{self.finetune_domain}_"):
            raise ValueError(f"online_task {self.online_task!r} is not a task of the finetuning domain "
                             f"{self.finetune_domain!r}")
        if self.d4rl_source not in ("minari", "generated"):
            raise ValueError(f"unknown d4rl_source {self.d4rl_source!r}; use 'minari' or 'generated'")
        if self.d4rl and self.d4rl_source == "generated" and (len(self.d4rl_generate) != 3
                                                              or min(self.d4rl_generate) <= 0):
            raise ValueError("generated D4RL data need d4rl_generate = (medium_train_steps, "
                             "expert_train_steps, transitions), all positive")


# --------------------------------------------------------------------------------------
# Chapter 4: zero-shot RL under partial observability
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PartialObservabilityConfig:
    """What the Chapter 4 notebook trains, at a preset's size (Chapter 4 "Experiments";
    Appendix A "POMDPs"; Appendix C "FB with memory", "Context Lengths").

    The thesis's protocol: RND datasets of walker, cheetah and quadruped; noisy (σ = 0.2)
    and flickering (p = 0.2) observations; FB, HILP, FB-stack, FB-M (GRU) and the oracle
    (FB on the fully observed MDP); changed dynamics trained at mass/damping x{0.5, 1.5}
    and tested at x{1.0, 2.0}; 5 seeds, 1M learning steps, evaluation every 20k steps.
    """

    domains: tuple[str, ...] = ("walker", "cheetah", "quadruped")
    """Domains of Fig. chapter4/pomdp-states."""
    observations: tuple[str, ...] = ("noisy", "flickering")
    methods: tuple[str, ...] = ("fb", "hilp", "fb_stack", "fbm")
    """Trained on the partially observed data; ``oracle`` is added on the fully observed MDP."""
    algo: str = "rnd"
    transitions: int | None = None
    """None: the whole RND dataset (the thesis takes ExORL's); an int sub-samples it (seed 42)."""
    noise_std: float = 0.2
    """σ of the noisy observations (a standard deviation, SPEC)."""
    flicker_prob: float = 0.2
    dynamics_domains: tuple[str, ...] = ("walker", "cheetah", "quadruped")
    """Domains of Fig. chapter4/generalisation (changed dynamics)."""
    dynamics_train: tuple[float, ...] = (0.5, 1.5)
    """Mass and damping scales the RND datasets are collected at (by the package)."""
    dynamics_test: tuple[float, ...] = (1.0, 2.0)
    """Test scales: 1.0 interpolates, 2.0 extrapolates."""
    dynamics_episodes: int = 2_500
    """RND episodes collected per training scale (counted in the chapter's time budget): the
    reference code's 5,000 in all, 2,500 per scale, the data the thesis's numbers came from."""
    failure_domain: str = "walker"
    failure_observation: str = "noisy"
    """Fig. chapter4/bfm-failure-mode: the thesis's caption, "observations are created by
    adding Gaussian noise"; its memory-model section calls the same three views
    "flickering", which ``memory_observation`` keeps."""
    memory_models: tuple[str, ...] = ("gru", "transformer", "s4d")
    memory_routes: tuple[str, ...] = ("b_only", "f_pi_only", "all")
    memory_observation: str = "flickering"
    """Fig. chapter4/memory-models: walker flickering, memory in B only / F and π only / all."""
    memory_state_size: int | None = 32 ** 2
    """Equal hidden-state size of the memory-model comparison (the thesis: 32² = 1024)."""
    memory_gru_state_size: bool = False
    """False: the comparison's GRU is the main FB-M's (``gru_hidden``, 512 in the
    thesis's table and the reference code, which made the figure), so those runs are shared;
    True: the GRU too is ``memory_state_size`` wide (the thesis's text, 32² = 1024)."""
    context_sweep: tuple[int, ...] = (2, 4, 8, 16, 32)
    """Appendix Fig. context sweep: L for F/π (B memory-free on states) and for B (F/π on
    states); empty: not run."""
    context_observations: tuple[str, ...] = ("noisy", "flickering")
    """Walker views of the context sweep (the thesis's figure: noisy (a, c), flickering (b, d))."""
    pomdp_sweep: tuple[float, ...] = (0.05, 0.1, 0.2)
    """Appendix Fig. POMDP hyperparameters: σ and p swept for FB on walker; empty: not run."""
    fb: FBConfig | None = None
    """FB-family config of every Chapter 4 run; None: the preset's ``fb``."""
    max_episode_steps: int | None = None
    """Cut evaluation episodes short (smoke only)."""
    workers: int = 2
    """Training runs computed at once by the notebook's local executor."""

    def __post_init__(self):
        if not self.domains or not self.observations or not self.methods:
            raise ValueError("Chapter 4 needs at least one domain, observation kind and method")
        if self.noise_std < 0 or not 0 <= self.flicker_prob <= 1:
            raise ValueError("noise_std must be >= 0 and flicker_prob in [0, 1]")
        if any(L < 1 for L in self.context_sweep):
            raise ValueError("context lengths must be >= 1")


# --------------------------------------------------------------------------------------
# Chapter 5: building control
# --------------------------------------------------------------------------------------
Activation = Literal["tanh", "relu"]
#: the torch.nn class of each activation name (looked up there, so this module needs no torch)
ACTIVATION_CLASSES: dict[str, str] = {"tanh": "Tanh", "relu": "ReLU"}
Planner = Literal["mppi", "random_shooting"]
SystemID = Literal["max_variance", "random_walk"]
#: the controllers of :mod:`thesislib.experiments.ch05_runs` (a test keeps the two equal)
BUILDING_CONTROLLERS = ("rbc", "constant", "random", "blind_planner", "pearl", "mpc_dnn", "det_mppi", "prob_rs",
                        "sac", "ppo", "oracle")
#: climates of the default building, :data:`thesislib.envs.buildings.office.CLIMATES`
OFFICE_CLIMATES = ("mediterranean", "cold")


def _check_choice(owner: str, name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{owner}.{name} must be one of {tuple(choices)}, not {value!r}")


def _check_positive(owner: str, **values) -> None:
    for name, value in values.items():
        if not value > 0:
            raise ValueError(f"{owner}.{name} must be positive, not {value!r}")


def _check_unit_interval(owner: str, **values) -> None:
    for name, value in values.items():
        if not 0 < value <= 1:
            raise ValueError(f"{owner}.{name} must lie in (0, 1], not {value!r}")


@dataclass(frozen=True)
class PEARLConfig:
    """PEARL and MPC-DNN, Table "PEARL and MPC-DNN hyperparameters" (Appendix C).

    The reward's emissions weight phi is not a field: it belongs to the reward the building
    scores, :data:`thesislib.envs.buildings.reward.PHI`, which the agent plans with too."""

    horizon_minutes: int = 300
    """Planning horizon H in minutes (Appendix C: 300, i.e. 30 control steps)."""
    history: int = 2
    """h: previous observations the model sees beside the current one."""
    lr: float = 3e-4
    """Adam step size of the model."""
    epochs: int = 25
    """Passes over the collected transitions per model update."""
    minibatch: int = 32
    """Minibatch size of the model updates."""
    candidates: int = 25
    """U: action sequences per planning iteration (random shooting draws this many once)."""
    particles: int = 10
    """M: trajectory-sampling particles per sequence (a multiple of ``ensemble``)."""
    mppi_iterations: int = 5
    """N: MPPI iterations per control step."""
    temperature: float = 2.0
    """tau of the elite weights exp(tau z), z an elite's return standardised over the elites
    (Eq. "mppi update"; the thesis gives no value and cites Hansen et al. 2022, whose
    temperature is 0.5 on unscaled returns). tau = 2 with U = 25 did no worse than tau = 0.5
    with U = 100 at `default` (the measurement: docs/ch05.md)."""
    warm_start: bool = False
    """Whether each control step's MPPI search starts from the last plan shifted by one step
    (True, Hansen et al. 2022) or from the thesis's initial Gaussian, mean mu^0 = 0 (the
    mid-range setpoints) and spread 0.25, every step (False; Chapter 5: "sampled from an
    initially arbitrary multivariate Gaussian"; the thesis's code starts every call at its
    zero ``cem_init_mean``). Warm-starting was this package's earlier choice and it made PEARL
    execute noise: wherever the model is indifferent to a setpoint, each step adds its 5
    iterations of elite noise to the plan the next step starts from, so the executed setpoints
    random-walk towards their bounds (``tests/test_pearl.py``; a flat objective: mean |a| 0.44
    warm-started, 0.14 restarted). Measured at `default` (10 days, U = 25, tau 2,
    seeds 0 / 1): cold office -42.0k / -41.8k restarted (warm-started: -60.8k over both
    seeds; Random -54.3k), Mediterranean office -6.05k / -5.94k (warm: -9.07k; Random
    -9.93k); mean step-to-step change of the executed setpoints 0.25-0.26 (warm: 0.57)."""
    layers: int = 5
    """Fully connected layers of each network."""
    width: int = 200
    """Width of each hidden layer."""
    activation: Activation = "tanh"
    """Activation of the hidden layers (Appendix C: Tanh)."""
    ensemble: int = 5
    """K: members of the probabilistic ensemble (a deterministic network is one)."""
    system_id_minutes: int = 180
    """C: length of the commissioning period (max-variance or random-walk exploration)."""
    predict_delta: bool = False
    """False (the thesis's code, SPEC): networks predict the next normalised observation
    o_{t+1}, with a bounded mean. True: its change o_{t+1} - o_t (Chua et al. 2018), bounded
    to half the observation's range per step. Measured : in the cold office the
    change model follows EnergyPlus's 1-hour response to the highest vs the lowest
    setpoints far better (``tests/test_pearl.py``; the next-state model put the zones
    0.7-2.0 C too warm under the lowest setpoints and gave them more gas than the highest),
    but the whole `default` Chapter 5 regeneration with it held fewer of Issue 11's checks:
    PEARL vs Random in Mixed-Use -8.73k [-10.8, -6.66] (overlaps Random's -9.31k; next
    state: -8.28k [-8.93, -7.63], beats it), office Mediterranean -8.32k [-8.38, -8.26] (next
    state -9.07k), cold office -54.0k [-56.4, -51.5] vs Random -54.3k (next state -60.8k,
    both fail); the system-ID error no longer falls with data (3 h 1.66, 72 h 1.89 C) and
    MPPI no longer beats random shooting in the decomposition. So the thesis's target is
    kept. Mixed-Use, earlier (72 h of random-walk commissioning, open-loop 5-h error,
    "no change" 0.45 C): next state 3.81 / 1.46 / 1.48 / 1.54 / 1.27 C after
    0 / 3 / 12 / 24 / 72 h, change 3.75 / 1.96 / 1.04 / 1.79 / 2.29 C."""
    probabilistic: bool = True
    """Gaussian-NLL ensemble (PEARL); False: one deterministic MSE network (MPC-DNN)."""
    planner: Planner = "mppi"
    """"mppi" (PEARL) or "random_shooting" (MPC-DNN: ``candidates`` uniform sequences,
    the best one's first action; the thesis's agents plan with the same number of
    candidates)."""
    system_id: SystemID = "max_variance"
    """Commissioning policy: "max_variance" (PEARL) or "random_walk" (Appendix C)."""
    random_walk_delta: float = 0.1
    """Largest step of the random walk per control step, in the [-1, 1] action scale."""
    discount: float = 1.0
    """gamma of the planned return sum_t gamma^t r_t over the horizon (Appendix C: 1)."""

    def __post_init__(self) -> None:
        owner = "PEARLConfig"
        _check_choice(owner, "activation", self.activation, ACTIVATION_CLASSES)
        _check_choice(owner, "planner", self.planner, ("mppi", "random_shooting"))
        _check_choice(owner, "system_id", self.system_id, ("max_variance", "random_walk"))
        _check_positive(owner, horizon_minutes=self.horizon_minutes, lr=self.lr, epochs=self.epochs,
                        minibatch=self.minibatch, candidates=self.candidates, particles=self.particles,
                        mppi_iterations=self.mppi_iterations, layers=self.layers, width=self.width,
                        ensemble=self.ensemble, random_walk_delta=self.random_walk_delta)
        _check_unit_interval(owner, discount=self.discount)
        if self.history < 0 or self.system_id_minutes < 0:
            raise ValueError(f"{owner}.history and system_id_minutes must be >= 0, not {self.history}, "
                             f"{self.system_id_minutes}")
        if not self.temperature >= 0:
            raise ValueError(f"{owner}.temperature must be >= 0 (0 weights the elites equally), not {self.temperature}")
        if self.system_id == "max_variance" and not self.probabilistic:
            raise ValueError("max-variance system identification needs the probabilistic ensemble's variance; "
                             "use system_id='random_walk' with a deterministic network (probabilistic=False)")


@dataclass(frozen=True)
class PPOConfig:
    """Table "PPO hyperparameters" (Appendix C), through stable-baselines3's PPO."""

    batch_size: int = 32
    """Minibatch size of the policy updates."""
    history: int = 2
    """Previous observations stacked beside the current one."""
    lr: float = 3e-4
    """Adam step size."""
    epochs: int = 50
    """Passes over each day's rollout per update."""
    discount: float = 0.99
    """gamma."""
    gae_lambda: float = 0.95
    """lambda of generalised advantage estimation."""
    clip: float = 0.2
    """PPO's ratio clipping range."""
    layers: int = 5
    """Fully connected layers of the actor and the critic (hidden layers: one fewer)."""
    width: int = 200
    """Width of each hidden layer."""
    activation: Activation = "tanh"
    """Activation of the actor's and critic's hidden layers (Appendix C: Tanh)."""

    def __post_init__(self) -> None:
        owner = "PPOConfig"
        _check_choice(owner, "activation", self.activation, ACTIVATION_CLASSES)
        _check_positive(owner, batch_size=self.batch_size, lr=self.lr, epochs=self.epochs, clip=self.clip,
                        layers=self.layers, width=self.width)
        _check_unit_interval(owner, discount=self.discount, gae_lambda=self.gae_lambda)
        if self.history < 0:
            raise ValueError(f"{owner}.history must be >= 0, not {self.history}")


@dataclass(frozen=True)
class SACConfig:
    """Table "SAC hyperparameters" (Appendix C), through stable-baselines3's SAC.

    The table's "reward emissions parameter 1" is not a field: SAC is scored and trained on
    the same reward as PEARL (phi = :data:`thesislib.envs.buildings.reward.PHI`); in this
    package's units (kWh x gCO2/kWh) phi = 1 would weight emissions 1000 times more than
    the scored reward does (:mod:`thesislib.agents.model_free`)."""

    batch_size: int = 256
    """Minibatch size of the gradient steps."""
    history: int = 2
    """Previous observations stacked beside the current one."""
    lr: float = 3e-4
    """Adam step size."""
    epochs: int = 20
    """Passes over the replay buffer after each simulated day."""
    discount: float = 0.99
    """gamma."""
    polyak: float = 0.005
    """tau of the target networks' Polyak averaging."""
    layers: int = 2
    """Hidden layers of the actor and the critics."""
    width: int = 256
    """Width of each hidden layer."""
    activation: Activation = "relu"
    """Activation of the hidden layers (Appendix C: ReLU)."""
    reward_scale: float = 2.0
    """Factor on the reward SAC learns from (the scored reward is unscaled)."""

    def __post_init__(self) -> None:
        owner = "SACConfig"
        _check_choice(owner, "activation", self.activation, ACTIVATION_CLASSES)
        _check_positive(owner, batch_size=self.batch_size, lr=self.lr, epochs=self.epochs, layers=self.layers,
                        width=self.width, reward_scale=self.reward_scale)
        _check_unit_interval(owner, discount=self.discount, polyak=self.polyak)
        if self.history < 0:
            raise ValueError(f"{owner}.history must be >= 0, not {self.history}")


@dataclass(frozen=True)
class BuildingsConfig:
    """Size of the Chapter 5 experiments. The control step (10 minutes) is not a field: it
    is :data:`thesislib.envs.buildings.interface.CONTROL_STEP_MINUTES`, which every
    building's EnergyPlus time step follows."""

    simulated_days: int = 365
    """Length of each run's simulated period (thesis: a year)."""
    runs: int = 3
    """Seeds of every controller in ``controllers`` in every building."""
    buildings: tuple[str, ...] = ("mixed_use", "offices", "seminar_centre")
    """The thesis's Energym buildings (their files ship with the package; the notebook's
    ``BUILDINGS`` parameter overrides this list with its own)."""
    climates: tuple[str, ...] = ("mediterranean", "cold")
    """Climates of the default building (Sinergym's OfficeMedium), always run."""
    controllers: tuple[str, ...] = ("constant", "random", "blind_planner", "rbc", "ppo", "sac", "mpc_dnn", "pearl")
    """Run ``runs`` times in every building (the Oracle is run ``oracle_runs`` times);
    ``constant`` (every action at mid-range), ``random`` (uniform actions) and
    ``blind_planner`` (PEARL's MPPI search with scores that ignore the candidates: its
    search noise around mid-range) are the sanity baselines every learner must beat."""
    oracle_runs: int = 1
    """The thesis's Oracle "has converged on a policy prior to deployment with multiple
    runs showing the same performance"."""
    oracle_periods: int = 10
    """Passes over the simulated period the Oracle is pre-trained for (thesis: 10 years)."""
    decomposition_building: str = "mixed_use"
    """Where the agent-decomposition table and the system-ID curve are measured (when a
    notebook's ``BUILDINGS`` leaves it out, its first building is used)."""
    decomposition_runs: int = 3
    """Seeds of each agent-decomposition variant (PEARL[Deterministic,MPPI], PEARL[Probabilistic,RS])."""
    system_id_hours: tuple[int, ...] = (0, 3, 6, 12, 24, 48, 72)
    """Commissioning durations (hours) at which the system-ID curve evaluates the model."""
    system_id_runs: int = 3
    """Seeds of each system-ID strategy (max variance, random walk)."""
    system_id_refit_every: int = 1
    """Model updates every this many commissioning steps in the system-ID runs (1: after
    every step, as PEARL)."""
    start: tuple[int, int] = (1, 1)
    """(day, month) the simulated period starts."""
    pearl: PEARLConfig = field(default_factory=PEARLConfig)
    """PEARL's hyperparameters (MPC-DNN and the decomposition variants override a few)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO's hyperparameters."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC's hyperparameters (the Oracle uses its own tuned ones, Appendix C)."""

    def __post_init__(self) -> None:
        owner = "BuildingsConfig"
        _check_positive(owner, simulated_days=self.simulated_days, runs=self.runs, oracle_periods=self.oracle_periods,
                        decomposition_runs=self.decomposition_runs, system_id_runs=self.system_id_runs,
                        system_id_refit_every=self.system_id_refit_every)
        if self.oracle_runs < 0:
            raise ValueError(f"{owner}.oracle_runs must be >= 0, not {self.oracle_runs}")
        for c in self.controllers:
            _check_choice(owner, "controllers", c, BUILDING_CONTROLLERS)
        for c in self.climates:
            _check_choice(owner, "climates", c, OFFICE_CLIMATES)
        if not self.system_id_hours or min(self.system_id_hours) < 0 or max(self.system_id_hours) <= 0:
            raise ValueError(f"{owner}.system_id_hours must be hours >= 0 with at least one above 0, "
                             f"not {self.system_id_hours}")
        day, month = self.start
        if not (1 <= month <= 12 and 1 <= day <= calendar.monthrange(2017, month)[1]):
            raise ValueError(f"{owner}.start must be a (day, month) of 2017, not {self.start}")


# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Preset:
    """Everything that sets the size of a reproduction run."""

    name: str
    description: str
    background: BackgroundConfig
    fb: FBConfig
    offline: OfflineBaselineConfig
    buildings: BuildingsConfig
    datasets: DatasetsConfig = field(default_factory=DatasetsConfig)
    conservative: ConservativeConfig = field(default_factory=ConservativeConfig)
    """Chapter 3's experiment grid."""
    partial: PartialObservabilityConfig = field(default_factory=PartialObservabilityConfig)
    """Chapter 4's experiment grid."""
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Training seeds of the Chapter 3-4 experiments (the thesis uses 5)."""


def _smoke() -> Preset:
    return Preset(
        name="smoke",
        description="every code path, tiny sizes: the test suite (minutes on 2 CPU cores)",
        background=BackgroundConfig(
            seeds=(0, 1),
            control_steps=1_500,
            td3_steps=300,
            td3_hidden=32,
            sr_transitions=2_000,
            fb_steps=150,
            fb_dim=16,
            fb_hidden=64,
            offline_transitions=1_000,
            offline_steps=150,
            td3bc_lambdas=(0.0, 10.0),
            planner_budgets=(8, 32),
            planner_episodes=1,
            model_transitions=500,
            memory_updates=30,
            memory_delay=4,
        ),
        fb=FBConfig(
            d=8,
            d_maze=8,
            forward_hidden=(32, 32),
            backward_hidden=(32, 32),
            preprocessor_hidden=(32,),
            preprocessor_out=32,
            learning_steps=50,
            batch_size=64,
            z_inference_labels=256,
            memory_embed=32, gru_hidden=32,
            context_length=4,
            context_length_backward=2,
            eval_every=25,
            eval_episodes=1,
            dataset_transitions=5_000,
            hilp_hidden=(32, 32),
        ),
        offline=OfflineBaselineConfig(
            critic_hidden=(32, 32), actor_hidden=(32, 32), learning_steps=50, batch_size=64
        ),
        datasets=DatasetsConfig(episodes=2, explore_hidden=32, explore_batch=32),
        conservative=ConservativeConfig(
            settings=(("point_mass_maze", "rnd", ("fb", "vcfb", "mcfb", "dvcfb", "cql")),
                      ("point_mass_maze", "random", ("fb", "mcfb")),
                      ("walker", "rnd", ("fb", "vcfb"))),
            transitions=2_000,
            base_episodes=(("point_mass_maze", "rnd", 3), ("point_mass_maze", "random", 3), ("walker", "rnd", 3)),
            default_base_episodes=3,
            full_settings=(("point_mass_maze", "rnd"),),
            sizes=(1_000, 2_000),
            size_domains=("point_mass_maze",),
            overestimate_sizes=(1_000, 2_000),
            tau_sweep=(5.0,),
            samples_sweep=(2,),
            sweep_methods=("vcfb",),
            sweep_settings=(("point_mass_maze", "rnd"), ("walker", "rnd")),
            # a D4RL-style replay set made here by a few hundred steps of SAC: the code path only
            d4rl=(("walker2d", "medium-replay"),),
            d4rl_methods=("fb", "vcfb", "mcfb", "cql"),
            d4rl_seeds=(0,),
            d4rl_source="generated",
            d4rl_generate=(400, 400, 400),
            d4rl_tau_sweep=(5.0,),
            d4rl_sweep_data=("walker2d", "medium-replay"),
            finetune_methods=("vcfb",),
            finetune_steps=None,
            online_steps=150,
            online_eval_every=75,
            fb=FBConfig(d=8, d_maze=8, forward_hidden=(32, 32), backward_hidden=(32, 32),
                        preprocessor_hidden=(32,), preprocessor_out=32, actor_hidden=(32,),
                        learning_steps=40, batch_size=64, z_inference_labels=256, eval_every=20,
                        eval_episodes=1),
            offline=OfflineBaselineConfig(critic_hidden=(32, 32), actor_hidden=(32, 32), learning_steps=40,
                                          batch_size=64),
            max_episode_steps=60,
        ),
        partial=PartialObservabilityConfig(
            domains=("walker",),
            observations=("noisy", "flickering"),
            transitions=2_000,
            dynamics_domains=("walker",),
            dynamics_train=(0.5,),
            dynamics_test=(1.0,),
            dynamics_episodes=2,
            memory_models=("gru", "s4d"),
            memory_routes=("all",),
            memory_state_size=8 ** 2,  # equal hidden state, 64 numbers (thesis 32**2)
            context_sweep=(2,),
            pomdp_sweep=(0.2,),
            fb=FBConfig(d=8, forward_hidden=(32, 32), backward_hidden=(32, 32), preprocessor_hidden=(32,),
                        preprocessor_out=32, actor_hidden=(32,), memory_embed=16, gru_hidden=16, context_length=4,
                        context_length_backward=2, learning_steps=20, batch_size=64, z_inference_labels=256,
                        eval_every=10, eval_episodes=1, hilp_hidden=(32, 32)),
            max_episode_steps=50,
        ),
        buildings=BuildingsConfig(
            simulated_days=2,
            runs=1,
            buildings=("mixed_use",),
            climates=("mediterranean",),
            decomposition_runs=1,
            oracle_periods=2,
            system_id_hours=(0, 1, 2),
            system_id_runs=1,
            system_id_refit_every=3,
            pearl=PEARLConfig(horizon_minutes=60, epochs=2, candidates=8, particles=2, mppi_iterations=2,
                              layers=2, width=32, ensemble=2, system_id_minutes=30),
        ),
        seeds=(0,),
    )


def _default() -> Preset:
    ch3_steps = 8_000  # Chapter 3's learning steps (FB family and offline baselines)
    ch4_steps = 8_000  # Chapter 4's (every method)
    # the small FB networks and protocol Chapters 3 and 4 share at `default`
    small_fb = dict(d=32, forward_hidden=(64, 64), backward_hidden=(64, 64), preprocessor_hidden=(64,),
                    preprocessor_out=64, actor_hidden=(64,), batch_size=128, lr=3e-4, z_inference_labels=5_000,
                    eval_every=2_000, eval_episodes=3, engine="compiled")
    return Preset(
        name="default",
        description="about an hour per chapter on a 2-core CPU",
        background=BackgroundConfig(),
        fb=FBConfig(
            engine="compiled",
            forward_hidden=(256, 256),
            backward_hidden=(256, 256),
            preprocessor_hidden=(256,),
            preprocessor_out=256,
            learning_steps=20_000,
            batch_size=512,
            z_inference_labels=5_000,
            memory_embed=128, gru_hidden=128,
            eval_every=5_000,
            eval_episodes=5,
            dataset_transitions=100_000,
            hilp_hidden=(256, 256),
        ),
        offline=OfflineBaselineConfig(
            critic_hidden=(256, 256), actor_hidden=(256, 256), learning_steps=20_000, batch_size=512
        ),
        conservative=ConservativeConfig(
            settings=(("point_mass_maze", "rnd", ("fb", "vcfb", "mcfb", "dvcfb", "cql")),
                      ("point_mass_maze", "random", ("fb", "vcfb", "mcfb", "dvcfb", "cql")),
                      ("walker", "rnd", ("fb", "vcfb", "mcfb", "cql"))),
            transitions=100_000,
            base_episodes=(("point_mass_maze", "rnd", 300), ("point_mass_maze", "random", 300),
                           ("walker", "rnd", 100)),
            default_base_episodes=100,
            full_settings=(("point_mass_maze", "rnd"),),
            sizes=(10_000, 100_000, 300_000),
            size_domains=("point_mass_maze",),
            overestimate_sizes=(10_000, 100_000, 300_000),
            # the appendix τ sweep on the maze's RND 100k set (VC-FB, MC-FB; τ = 50 is the
            # main grid's run): 4 more runs. At this size the penalty never reaches the
            # thesis's τ = 50 (docs/ch03.md), so the sweep shows what a budget
            # that binds does; the action-samples sweep is left to `full`
            tau_sweep=(1.0, 5.0, 50.0),
            samples_sweep=(),
            sweep_settings=(("point_mass_maze", "rnd"),),  # walker and RANDOM: left to `full`
            # D4RL needs Minari's datasets (or SAC trained here to make them): left to `full`
            d4rl=(),
            d4rl_tau_sweep=(),
            finetune_methods=(),  # a walker RANDOM collection and 2x the updates per run: left to `full`
            online_steps=0,
            # narrower networks (64 wide), a smaller batch, 8,000 steps and N = 1 penalty
            # samples per source instead of the thesis's (Appendix C): what fits the grid in
            # about an hour on 2 cores (measurements: docs/ch03.md, docs/learning_budget.md)
            fb=FBConfig(**small_fb, d_maze=32, learning_steps=ch3_steps, actor_lr_conservative=1e-4,
                        ood_action_samples=1,  # Appendix G's scheme at N = 1: 6 samples per state
                        # α's step size scaled to the run's length, so that log α can move as
                        # far as the thesis's 1e-4 x 1M updates allow (docs/ch03.md)
                        alpha_lr=1e-4 * 1_000_000 / ch3_steps),
            offline=OfflineBaselineConfig(critic_hidden=(64, 64), actor_hidden=(64, 64), learning_steps=ch3_steps,
                                          batch_size=128, lr=3e-4),
        ),
        partial=PartialObservabilityConfig(
            # noisy and flickering walker, the failure modes, one changed-dynamics setting,
            # the three memory models and the POMDP sweep: what fits about an hour (run
            # times: docs/ch04.md). Left to `full`: cheetah, quadruped and the context sweep
            domains=("walker",),
            transitions=100_000,
            dynamics_domains=("walker",),
            dynamics_episodes=100,
            memory_models=("gru", "transformer", "s4d"),
            memory_routes=("b_only", "f_pi_only", "all"),
            # equal hidden state for the comparison: 64 numbers, the default GRU's width
            # (thesis 32 x 32); S4d gets 32 channels x 2 states, the transformer's key cache
            # is L x 32 (128 for F and π at L = 4, 64 for B at L = 2)
            memory_state_size=64,
            context_sweep=(),
            pomdp_sweep=(0.05, 0.1, 0.2),
            # Chapter 3's `default` networks, a 64-wide GRU and L = 4 / 2 for F/π and B
            # (thesis: GRU 512, L = 32 / 32) to fit the hour (update costs: docs/ch04.md); a
            # flicker gap longer than 3 steps has probability 0.2^4 = 0.0016, so L = 4
            # bridges almost every one
            fb=FBConfig(**small_fb, memory_embed=64, gru_hidden=64, context_length=4, context_length_backward=2,
                        learning_steps=ch4_steps, hilp_hidden=(64, 64)),
        ),
        buildings=BuildingsConfig(simulated_days=10, runs=2, buildings=("mixed_use",), decomposition_runs=1,
                                  system_id_runs=2, system_id_refit_every=6),
        # a narrower, faster-learning RND/DIAYN explorer on 16 lock-step environments, one
        # update every 4 environment steps (URLB: 1024 wide, lr 1e-4, one environment, one
        # update every 2); why: docs/agents.md "Datasets" and docs/ch03.md
        datasets=DatasetsConfig(explore_hidden=128, explore_lr=1e-3, explore_envs=16, explore_update_every=4),
        seeds=(0, 1, 2),
    )


def _full() -> Preset:
    return Preset(
        name="full",
        description="the thesis's own hyperparameters (Appendix C); GPUs, many machines",
        background=BackgroundConfig(
            seeds=tuple(range(20)),
            control_steps=50_000,
            td3_steps=20_000,
            sr_transitions=100_000,
            fb_steps=20_000,
            offline_transitions=20_000,
            offline_steps=20_000,
            planner_budgets=(16, 64, 256, 1024),
            planner_episodes=10,
            memory_updates=1_000,
        ),
        fb=FBConfig(engine="compiled"),
        offline=OfflineBaselineConfig(),
        partial=PartialObservabilityConfig(),
        buildings=BuildingsConfig(),
        # URLB's explorer: 1024 wide, batch 1024, one update every 2 environment steps
        datasets=DatasetsConfig(episodes=5_000, explore_hidden=1024, explore_batch=1024, explore_update_every=2),
        seeds=(0, 1, 2, 3, 4),
    )


_FACTORIES = {"smoke": _smoke, "default": _default, "full": _full}
PRESET_NAMES: tuple[str, ...] = tuple(_FACTORIES)


def get_preset(name: str) -> Preset:
    """Return the preset called ``name`` (one of :data:`PRESET_NAMES`)."""
    if isinstance(name, Preset):
        return name
    try:
        return _FACTORIES[name]()
    except KeyError:
        raise UnknownPresetError(
            f"unknown preset {name!r}; valid presets are: {', '.join(PRESET_NAMES)}"
        ) from None


def as_dict(config) -> dict:
    """A dataclass config as a plain nested dict (for hashing and display)."""
    return dataclasses.asdict(config)
