"""The Chapter 2 experiments at a preset's size, as tidy DataFrames.

Each function builds the grid of runs for one demo from a
:class:`BackgroundConfig`, asks :func:`thesislib.sweep.run_grid` for
the results (cached; computed on the chosen executor) and returns a DataFrame that the
notebook plots and tabulates. The experiments with neural networks take ``device`` (a
resolved torch device name, "cpu" or "cuda": it becomes part of each run's config and key).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..stats import interval_estimate
from ..sweep import RunSpec, grid, run_grid
from . import mdp as M
from . import offline as O
from . import successor as SU
from .memory import MemoryConfig, run_memory
from .overestimation import OverestimationConfig, run_overestimation
from .planning import PLANNERS, PlanningConfig, run_planning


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


def seed_mean_ci(values, seed: int = 0) -> tuple[float, float, float]:
    """Mean over seeds with a 95% bootstrap CI, as ``(mean, low, high)``: one task, so the
    stratified bootstrap resamples seeds."""
    return interval_estimate(np.asarray(values, float)[:, None], np.mean, reps=2000, rng=seed)


# ----------------------------------------------------------------------------- (a) MDPs
def value_iteration_demo(bg: BackgroundConfig) -> dict:
    """Value iteration on the gridworld: V*, the greedy policy, the contraction of the
    Bellman optimality operator and the residual of the fixed point."""
    mdp = M.gridworld(gamma=bg.gamma)
    V, Q, residuals = M.value_iteration(mdp)
    return {"mdp": mdp, "V": V, "Q": Q, "policy": M.greedy(Q), "residuals": residuals,
            "iterations": len(residuals), "bellman_residual": M.bellman_optimality_residual(mdp, Q),
            "optimal_return": float(mdp.rho0 @ V)}


def control_curves(bg: BackgroundConfig, **sweep_kw) -> pd.DataFrame:
    """Q-learning vs REINFORCE: J(pi) against environment steps, one row per point."""
    base = M.ControlConfig(steps=bg.control_steps, gamma=bg.gamma,
                           eval_every=max(1, bg.control_steps // 40))
    specs = grid(M.run_control, base, method=["q_learning", "reinforce"], seed=bg.seeds)
    rows = []
    for spec, res in zip(specs, run_grid(specs, **sweep_kw)):
        for step, ret in res["curve"]:
            rows.append({"method": {"q_learning": "Q-learning", "reinforce": "REINFORCE"}[spec.config.method],
                         "seed": spec.config.seed, "step": step, "return": ret,
                         "optimal": res["optimal_return"]})
    return pd.DataFrame(rows)


def steps_to_fraction(curves: pd.DataFrame, fraction: float = 0.9) -> pd.DataFrame:
    """Per method and seed: the first evaluated step with J >= fraction * J* (NaN: never)."""
    out = []
    for (method, seed), g in curves.groupby(["method", "seed"]):
        hit = g[g["return"] >= fraction * g["optimal"]]
        out.append({"method": method, "seed": seed,
                    "steps": float(hit["step"].min()) if len(hit) else np.nan})
    return pd.DataFrame(out)


# ------------------------------------------------------------------- (b) overestimation
def overestimation_curves(bg: BackgroundConfig, *, device: str = "cpu", **sweep_kw) -> pd.DataFrame:
    base = OverestimationConfig(steps=bg.td3_steps, hidden=bg.td3_hidden,
                                start_steps=min(500, bg.td3_steps // 4),
                                eval_every=max(50, bg.td3_steps // 12), device=device)
    specs = grid(run_overestimation, base, twin=[False, True], seed=bg.seeds)
    rows = []
    for spec, res in zip(specs, run_grid(specs, **sweep_kw)):
        for c in res["curve"]:
            rows.append({"critic": "clipped double-Q (TD3)" if spec.config.twin else "single critic",
                         "seed": spec.config.seed, **c})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------- (c) successor
def successor_demo(bg: BackgroundConfig, rng_seed: int = 0) -> dict:
    """Exact SR -> Q for several rewards; SFs learned by TD from data -> Q."""
    mdp = M.gridworld(gamma=bg.gamma)
    S = mdp.n_states
    uniform = np.full((S, mdp.n_actions), 1.0 / mdp.n_actions)
    M_sr = SU.successor_representation(mdp, uniform)
    rng = np.random.default_rng(rng_seed)
    rewards = {"goal (G)": mdp.R,
               "dense: column index": mdp.coords[:, 1] / mdp.coords[:, 1].max(),
               "random": rng.random(S)}
    data = SU.collect_uniform(mdp, bg.sr_transitions, rng)
    phi = np.eye(S)  # one-hot features: psi is then the SR itself, learned from samples
    psi = SU.td_successor_features(mdp, data, phi, uniform)
    rows = []
    for name, R in rewards.items():
        Q_true = M.evaluate_policy(mdp.with_reward(R), uniform)[1]
        Q_sr = SU.q_from_sr(M_sr, R)
        # task inference from reward-labelled states, then Q = psi w
        labelled = data.s2[: min(len(data.s2), 5_000)]
        w = SU.infer_reward_weights(phi[labelled], R[labelled])
        Q_sf = psi @ w
        scale = np.abs(Q_true).max()
        rows.append({"reward": name, "SR max error": np.abs(Q_sr - Q_true).max() / scale,
                     "SF max error": np.abs(Q_sf - Q_true).max() / scale,
                     "SF mean error": np.abs(Q_sf - Q_true).mean() / scale})
    return {"mdp": mdp, "M": M_sr, "psi": psi, "table": pd.DataFrame(rows).set_index("reward")}


def fb_zero_shot(bg: BackgroundConfig, *, device: str = "cpu", **sweep_kw) -> pd.DataFrame:
    base = SU.DiscreteFBConfig(transitions=bg.sr_transitions, d=bg.fb_dim, hidden=bg.fb_hidden,
                               steps=bg.fb_steps, device=device)
    specs = grid(SU.run_discrete_fb, base, seed=bg.seeds)
    rows = []
    for spec, res in zip(specs, run_grid(specs, **sweep_kw)):
        for t in res["tasks"]:
            rows.append({"seed": spec.config.seed, **{k: v for k, v in t.items() if k != "policy"}})
    return pd.DataFrame(rows)


# -------------------------------------------------------------------- (d) offline RL
def stitching_demo() -> dict:
    tr = O.dataset_transitions(O.STITCH_DATASET)
    Q = O.offline_q_learning_graph(tr, O.STITCH_GOAL)
    path = O.greedy_path(Q, O.STITCH_START, O.STITCH_GOAL)
    p_bc, steps_bc = O.bc_success_probability(tr, O.STITCH_START, O.STITCH_GOAL)
    return {"path": path, "q_steps": len(path) - 1, "bc_success": p_bc, "bc_steps": steps_bc,
            "shortest": O.shortest_path_length(O.STITCH_NODES, O.STITCH_START, O.STITCH_GOAL),
            "dataset": O.STITCH_DATASET}


def continuum_results(bg: BackgroundConfig, *, device: str = "cpu", **sweep_kw) -> pd.DataFrame:
    base = O.ContinuumConfig(transitions=bg.offline_transitions, steps=bg.offline_steps, device=device)
    specs = grid(O.run_continuum, base, lam=bg.td3bc_lambdas, seed=bg.seeds)
    specs += grid(O.run_continuum, base, method=["cql", "naive"], seed=bg.seeds)
    rows = []
    for spec, res in zip(specs, run_grid(specs, **sweep_kw)):
        rows.append({"method": O.continuum_label(spec.config), "seed": spec.config.seed, **res})
    df = pd.DataFrame(rows)
    order = {m: k for k, m in enumerate(dict.fromkeys(df["method"]))}
    return df.assign(order=df["method"].map(order))


# ------------------------------------------------------------------- (e) planning
def planning_results(bg: BackgroundConfig, *, device: str = "cpu", **sweep_kw) -> pd.DataFrame:
    base = PlanningConfig(episodes=bg.planner_episodes, model_transitions=bg.model_transitions, device=device)
    specs = grid(run_planning, base, planner=list(PLANNERS), budget=bg.planner_budgets, seed=bg.seeds[:2])
    specs += [RunSpec(run_planning, PlanningConfig(seed=s, planner="mppi", budget=max(bg.planner_budgets),
                                                   episodes=bg.planner_episodes, true_model=True, device=device))
              for s in bg.seeds[:2]]
    rows = []
    for spec, res in zip(specs, run_grid(specs, **sweep_kw)):
        c = spec.config
        rows.append({"planner": ("MPPI, true model" if c.true_model else
                                 {"random_shooting": "random shooting", "cem": "CEM", "mppi": "MPPI"}[c.planner]),
                     "budget": c.budget, "seed": c.seed, "return": res["return"], "model_mse": res["model_mse"]})
    return pd.DataFrame(rows)


# -------------------------------------------------------------------- (f) memory
def memory_curves(bg: BackgroundConfig, *, device: str = "cpu", **sweep_kw) -> pd.DataFrame:
    base = MemoryConfig(updates=bg.memory_updates, delay=bg.memory_delay,
                        eval_every=max(1, bg.memory_updates // 20), device=device)
    specs = grid(run_memory, base, memory=[True, False], seed=bg.seeds)
    rows = []
    for spec, res in zip(specs, run_grid(specs, **sweep_kw)):
        for k, success in res["curve"]:
            rows.append({"policy": "GRU (memory)" if spec.config.memory else "MLP (memoryless)",
                         "seed": spec.config.seed, "update": k, "success": success})
    return pd.DataFrame(rows)
