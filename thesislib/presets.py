"""Run sizes: the ``smoke``, ``default``, ``long`` and ``full`` presets.

One preset fixes how large every experiment of every chapter is.

* ``smoke``   exists so that the test suite exercises every code path in minutes.
* ``default`` is the largest size at which each chapter notebook finishes within about an
  hour on a 2-core CPU. At this size Chapters 3 and 4's agents do not yet learn enough to
  decide the thesis's claims there (docs/learning_budget.md); the notebooks say so.
* ``long``    is ``default`` with the updates walker needs to learn (Chapters 3-4) and
  Chapter 5's 10 days and 72-hour system-ID curve: overnight on a 2-core CPU (README,
  "Presets").
* ``full``    carries the thesis's own hyperparameters (Appendix C tables) and is meant
  for GPUs, spread over many machines with :mod:`thesislib.sweep`.

Presets are frozen dataclasses. Ask for one with :func:`get_preset`; derive a variant
with :func:`dataclasses.replace` (configs are hashed for the results cache, so a changed
field always means a new run).
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, field

#: Every config is declared beside the code that reads it; this module only assembles the
#: sizes from them. It re-exports them (``thesislib.presets.FBConfig`` works), importing
#: their modules on first use, so that ``import thesislib.presets`` (and the CLI's
#: ``--help``) stays light: those modules import torch.
CONFIG_HOMES = {
    "FBConfig": "thesislib.agents", "OfflineBaselineConfig": "thesislib.agents",
    "PPOConfig": "thesislib.agents.model_free", "SACConfig": "thesislib.agents.model_free",
    "PEARLConfig": "thesislib.agents.pearl", "BackgroundConfig": "thesislib.background.experiments",
    "DatasetsConfig": "thesislib.data.explore", "ConservativeConfig": "thesislib.experiments.ch03",
    "PartialObservabilityConfig": "thesislib.experiments.ch04", "BuildingsConfig": "thesislib.experiments.ch05",
}

__all__ = ["Preset", "get_preset", "check_preset", "as_dict", "PRESET_NAMES", "UnknownPresetError", *CONFIG_HOMES]


def _load_configs() -> None:
    """Import the config classes into this module's namespace (once)."""
    names = globals()
    for name, module in CONFIG_HOMES.items():
        if name not in names:
            names[name] = getattr(importlib.import_module(module), name)


def __getattr__(name: str):
    if name in CONFIG_HOMES:
        _load_configs()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _default_of(name: str):
    """A ``default_factory`` building config class ``name`` once it is first needed."""
    return lambda: __getattr__(name)()


class UnknownPresetError(ValueError):
    """Raised for a preset name that does not exist."""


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
    datasets: DatasetsConfig = field(default_factory=_default_of("DatasetsConfig"))
    conservative: ConservativeConfig = field(default_factory=_default_of("ConservativeConfig"))
    """Chapter 3's experiment grid."""
    partial: PartialObservabilityConfig = field(default_factory=_default_of("PartialObservabilityConfig"))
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
            actor_hidden=(1024,),  # one hidden layer: the size the unit tests were written at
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
            frontier_setpoints=(-0.5, 0.0, 0.5),
            frontier_flows=(0.0, 1.0),
            frontier_supply=(0.0,),
            pearl=PEARLConfig(horizon_minutes=60, epochs=2, candidates=8, particles=2, mppi_iterations=2,
                              layers=2, width=32, ensemble=2, system_id_minutes=30),
        ),
        seeds=(0,),
    )


#: PEARL's trajectory-sampling particles at `default`: one per ensemble member, half of
#: Appendix C's 10, which nearly halves the planning cost (0.19 -> 0.11 s an action on one thread,
#: docs/ch05.md "Cost"); `long` and `full` plan with the thesis's 10
DEFAULT_PEARL_PARTICLES = 5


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
            actor_hidden=(1024,),  # one hidden layer: what benchmarks/bench_agents.py measured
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
            hilp_hidden=(256, 256),
        ),
        offline=OfflineBaselineConfig(
            critic_hidden=(256, 256), actor_hidden=(256, 256), learning_steps=20_000, batch_size=512,
            engine="compiled",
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
                                          batch_size=128, lr=3e-4, engine="compiled"),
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
        # the thesis's three Energym buildings, 5 runs of every stochastic controller (the
        # deterministic RBC and Constant once), 4 January days, the thesis's planner sizes
        # but M = 5 particles (one per ensemble member; Appendix C: 10, kept at `long` and
        # `full`), which halves PEARL's planning so that the chapter fits 90 minutes here, on
        # the compiled planning engine (docs/ch05.md, "Cost"); the decomposition's 3 runs
        # per cell in Mixed-Use (the thesis's building for it) fit the 4 days;
        # the system-ID model refit after every commissioning step, as PEARL's, so its curve
        # stops at 24 h here (72 h at `long`/`full`); the Sinergym offices only at `full`
        buildings=BuildingsConfig(simulated_days=4, runs=5, climates=(), decomposition_runs=3,
                                  system_id_hours=(0, 3, 6, 12, 24), system_id_runs=3, system_id_refit_every=1,
                                  pearl=PEARLConfig(engine="compiled", particles=DEFAULT_PEARL_PARTICLES)),
        # a narrower, faster-learning RND/DIAYN explorer on 16 lock-step environments, one
        # update every 4 environment steps (URLB: 1024 wide, lr 1e-4, one environment, one
        # update every 2); why: docs/agents.md "Datasets" and docs/ch03.md
        datasets=DatasetsConfig(explore_hidden=128, explore_lr=1e-3, explore_envs=16, explore_update_every=4),
        seeds=(0, 1, 2),
    )


#: (learning steps, evaluate every) of every walker run at `long` (docs/learning_budget.md)
WALKER_STEPS_LONG = (30_000, 3_000)


def _long() -> Preset:
    """`default`'s grids with the updates walker needs to learn: overnight on 2 cores.

    The learning-budget study (docs/learning_budget.md) measured FB at `default`'s
    configuration first beating uniform-random and zero actions on walker at 30k updates
    (not at 10k or 20k), so every walker run of Chapters 3 and 4 trains 30k updates,
    evaluated every 3k. A rerun on the same data did not repeat FB's pass and saw VC-FB and
    MC-FB beat random actions at no budget to 30k: 30k is the largest walker budget
    measured, not one known to decide the walker claims. The maze keeps `default`'s 8k:
    there the small configuration peaks at 10-20k updates and then loses its goal, and no
    budget this CPU affords reached a far goal (the best evaluation step is what a run
    reports). Chapter 5 runs 10 days instead of 4 (the agent decomposition too, 3 runs
    per cell as at `default`), the system-ID curve's 48 and 72 hours (the thesis's seven
    durations), 5 system-ID runs and PEARL's 10 particles (Appendix C; `default`: 5)."""
    d = _default()
    steps, every = WALKER_STEPS_LONG
    conservative = dataclasses.replace(d.conservative, domain_budgets=(("walker", steps, every),))
    partial = dataclasses.replace(d.partial, fb=dataclasses.replace(d.partial.fb, learning_steps=steps,
                                                                     eval_every=every))
    buildings = dataclasses.replace(d.buildings, simulated_days=10, system_id_runs=5,
                                    system_id_hours=(0, 3, 6, 12, 24, 48, 72),
                                    pearl=dataclasses.replace(d.buildings.pearl, particles=PEARLConfig().particles))
    return dataclasses.replace(d, name="long", description="overnight on a 2-core CPU: default's grids, walker trained "
                               "30k updates, Chapter 5 over 10 days with the 72-hour "
                               "system-ID curve", conservative=conservative, partial=partial,
                               buildings=buildings)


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
        offline=OfflineBaselineConfig(engine="compiled"),
        partial=PartialObservabilityConfig(),
        buildings=BuildingsConfig(pearl=PEARLConfig(engine="compiled")),
        # URLB's explorer: 1024 wide, batch 1024, one update every 2 environment steps
        datasets=DatasetsConfig(episodes=5_000, explore_hidden=1024, explore_batch=1024, explore_update_every=2),
        seeds=(0, 1, 2, 3, 4),
    )


_FACTORIES = {"smoke": _smoke, "default": _default, "long": _long, "full": _full}
PRESET_NAMES: tuple[str, ...] = tuple(_FACTORIES)


def check_preset(name) -> None:
    """Raise :class:`UnknownPresetError`, listing the valid names, unless ``name`` is a
    preset or the name of one; builds nothing (so imports none of the configs' modules)."""
    if not isinstance(name, Preset) and name not in _FACTORIES:
        raise UnknownPresetError(f"unknown preset {name!r}; valid presets are: {', '.join(PRESET_NAMES)}")


def get_preset(name: str) -> Preset:
    """Return the preset called ``name`` (one of :data:`PRESET_NAMES`)."""
    check_preset(name)
    if isinstance(name, Preset):
        return name
    _load_configs()
    return _FACTORIES[name]()


def as_dict(config) -> dict:
    """A dataclass config as a plain nested dict (for hashing and display)."""
    return dataclasses.asdict(config)
