"""Offline RL (Chapter 2, "Offline Reinforcement Learning").

Two demonstrations:

* **Trajectory stitching** (Fig. "Trajectory stitching in offline RL"): in a graph MDP
  whose dataset holds no trajectory from start to goal along the shortest path, behaviour
  cloning copies the dataset's wandering while offline Q-learning combines
  sub-trajectories into the shortest path.
* **The behaviour-cloning <-> RL continuum** (Fig. "Behaviour cloning <-> reinforcement
  learning continuum"): on a continuous navigation task whose data goes *around* a pit,
  behaviour cloning, TD3-BC with a lambda sweep (Eq. "TD3-BC loss"), CQL (Eq. "CQL
  loss") and naive offline TD3 are trained on the same dataset. The naive learner
  queries its critic at actions the data never took, overestimates them, and walks into
  the pit; the constrained methods keep their values, and their policies, grounded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ..nets import mlp, soft_update, target_copy
from ..results import RunContext
from ..utils import run_device, seed_everything

# ======================================================================== stitching
#: 3 x 3 lattice (row, col); the task is the shortest path from START to GOAL.
STITCH_NODES = [(r, c) for r in range(3) for c in range(3)]
STITCH_START, STITCH_GOAL = (2, 0), (0, 2)
#: no trajectory is optimal; together they contain the shortest path
STITCH_DATASET = [
    [(2, 0), (1, 0), (1, 1), (2, 1), (2, 2)],
    [(2, 2), (1, 2), (1, 1), (0, 1), (0, 0)],
    [(0, 0), (0, 1), (0, 2)],
]


def lattice_edges(nodes) -> list[tuple]:
    ns = set(nodes)
    return [(u, (u[0] + dr, u[1] + dc)) for u in nodes for dr, dc in ((0, 1), (1, 0))
            if (u[0] + dr, u[1] + dc) in ns]


def dataset_transitions(trajectories) -> list[tuple]:
    """(s, s') pairs; in a graph MDP the action *is* the chosen neighbour s'."""
    return [(t[k], t[k + 1]) for t in trajectories for k in range(len(t) - 1)]


def offline_q_learning_graph(transitions, goal, *, gamma: float = 1.0, sweeps: int = 100):
    """Q-learning on the dataset only: reward -1 per step, 0 on reaching ``goal``.

    Q(s, s') <- -1 + gamma max_{s''} Q(s', s'')  (Q(s, goal) = -1), swept to convergence.
    Returns the dict Q[(s, s')].
    """
    Q = {tr: 0.0 for tr in transitions}
    out: dict = {}
    for s, s2 in transitions:
        out.setdefault(s, []).append(s2)
    for _ in range(sweeps):
        for s, s2 in Q:
            nxt = 0.0 if s2 == goal else max((Q[(s2, x)] for x in out.get(s2, [])), default=-1e3)
            Q[(s, s2)] = -1.0 + gamma * nxt
    return Q


def greedy_path(Q: dict, start, goal, max_len: int = 20) -> list:
    path, s = [start], start
    while s != goal and len(path) <= max_len:
        options = [(q, s2) for (s1, s2), q in Q.items() if s1 == s]
        if not options:
            break
        s = max(options)[1]
        path.append(s)
    return path


def bc_success_probability(transitions, start, goal, horizon: int = 20) -> tuple[float, float]:
    """Behaviour cloning takes each dataset action out of s with its empirical frequency.

    Returns ``(P(reach goal within horizon), E[steps | reached])`` computed exactly.
    """
    out: dict = {}
    for s, s2 in transitions:
        out.setdefault(s, []).append(s2)
    dist = {start: 1.0}
    reached, steps_weighted = 0.0, 0.0
    for t in range(1, horizon + 1):
        nxt: dict = {}
        for s, p in dist.items():
            succ = out.get(s, [])
            for s2 in succ:  # states with no dataset action are dead ends for BC
                nxt[s2] = nxt.get(s2, 0.0) + p / len(succ)
        if goal in nxt:
            reached += nxt[goal]
            steps_weighted += t * nxt.pop(goal)
        dist = nxt
    return reached, (steps_weighted / reached if reached else float("inf"))


def shortest_path_length(nodes, start, goal) -> int:
    import networkx as nx

    g = nx.Graph(lattice_edges(nodes))
    return nx.shortest_path_length(g, start, goal)


# ========================================================================= continuum
@dataclass(frozen=True)
class ContinuumConfig:
    seed: int = 0
    method: str = "td3bc"
    """``td3bc`` (with ``lam``; lam = 0 is behaviour cloning), ``cql`` or ``naive``."""
    lam: float = 1.0
    cql_alpha: float = 0.05
    cql_samples: int = 2
    transitions: int = 5_000
    steps: int = 3_000
    hidden: int = 64
    batch_size: int = 256
    lr: float = 1e-3
    gamma: float = 0.95
    polyak: float = 0.01
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    episode_steps: int = 60
    eval_starts: int = 8
    data_seed: int = 1234
    device: str = "cpu"
    """Torch device of the networks and batches ("cpu" or "cuda"; random draws are made on
    the CPU generator and moved, so the samples are the same on every device)."""
    """Seed of the dataset: the same dataset for every method and training seed."""


METHODS = ("td3bc", "cql", "naive")
GOAL = np.array([0.8, 0.8])
PIT_CENTRE, PIT_RADIUS = np.zeros(2), 0.35
STEP = 0.1


class PitWorld:
    """``s in [-1,1]^2``, ``s' = clip(s + 0.1 a)``; reward exp(-|s' - g|^2 / 0.5) per step;
    entering the pit (disc of radius 0.35 at the origin) ends the episode with no reward."""

    @staticmethod
    def step(s: np.ndarray, a: np.ndarray):
        s2 = np.clip(s + STEP * np.clip(a, -1, 1), -1, 1)
        pit = np.linalg.norm(s2 - PIT_CENTRE, axis=-1) < PIT_RADIUS
        r = np.where(pit, 0.0, np.exp(-np.sum((s2 - GOAL) ** 2, -1) / 0.5))
        return s2, r, pit

    @staticmethod
    def starts(n: int, rng: np.random.Generator) -> np.ndarray:
        return np.array([-0.8, -0.8]) + rng.uniform(-0.1, 0.1, (n, 2))


def behaviour_dataset(n: int, episode_steps: int, rng: np.random.Generator) -> dict:
    """A noisy, slow behaviour policy that goes around the pit via one of two corners."""
    S, A, R, S2, D = [], [], [], [], []
    while len(S) < n:
        s = PitWorld.starts(1, rng)[0]
        waypoint = np.array([0.8, -0.8]) if rng.random() < 0.5 else np.array([-0.8, 0.8])
        for _ in range(episode_steps):
            target = waypoint if np.linalg.norm(s - waypoint) > 0.15 else GOAL
            direction = (target - s) / (np.linalg.norm(target - s) + 1e-8)
            a = np.clip(0.8 * direction + 0.3 * rng.standard_normal(2), -1, 1)
            s2, r, pit = PitWorld.step(s, a)
            S.append(s), A.append(a), R.append(r), S2.append(s2), D.append(pit)
            if pit:
                break
            s = s2
    f = lambda x: np.asarray(x[:n], np.float32)  # noqa: E731
    return {"s": f(S), "a": f(A), "r": f(R), "s2": f(S2), "done": f(D)}


def evaluate_policy(actor: nn.Module, critic: nn.Module, cfg: ContinuumConfig,
                    rng: np.random.Generator) -> dict:
    """Roll the deterministic policy out from ``eval_starts`` start states."""
    s0 = PitWorld.starts(cfg.eval_starts, rng)
    s, alive = s0.copy(), np.ones(len(s0), bool)
    ret, disc = np.zeros(len(s0)), np.zeros(len(s0))
    dev = next(actor.parameters()).device

    def net(f, x):  # numpy in, numpy out, computed on the networks' device
        return f(torch.as_tensor(x, dtype=torch.float32, device=dev)).cpu().numpy()

    with torch.no_grad():
        q0 = net(critic, np.concatenate([s0, net(actor, s0)], -1)).squeeze(-1)
        for t in range(cfg.episode_steps):
            a = net(actor, s)
            s2, r, pit = PitWorld.step(s, a)
            ret += alive * r
            disc += alive * cfg.gamma ** t * r
            alive &= ~pit
            s = s2
    return {"return": float(ret.mean()), "pit_rate": float(1 - alive.mean()),
            "q_pred": float(q0.mean()), "q_true": float(disc.mean()),
            "overestimation": float((q0 - disc).mean())}


def run_continuum(cfg: ContinuumConfig, ctx: RunContext | None = None) -> dict:
    """Train one offline method on the shared dataset and evaluate it."""
    if cfg.method not in METHODS:
        raise ValueError(f"unknown offline method {cfg.method!r}; choose from {METHODS}")
    data = behaviour_dataset(cfg.transitions, cfg.episode_steps, np.random.default_rng(cfg.data_seed))
    dev = run_device(cfg.device)
    seed_everything(cfg.seed)
    actor = mlp(2, (cfg.hidden, cfg.hidden), 2, output_activation=nn.Tanh()).to(dev)
    critics = nn.ModuleList([mlp(4, (cfg.hidden, cfg.hidden), 1) for _ in range(2)]).to(dev)
    actor_t, critics_t = target_copy(actor), target_copy(critics)
    opt_a = torch.optim.Adam(actor.parameters(), lr=cfg.lr)
    opt_c = torch.optim.Adam(critics.parameters(), lr=cfg.lr)
    T = {k: torch.as_tensor(v, device=dev) for k, v in data.items()}
    n = len(T["s"])
    gen = torch.Generator().manual_seed(cfg.seed)  # CPU draws, moved to the device

    def Q(i, s, a):
        return critics[i](torch.cat([s, a], -1)).squeeze(-1)

    for step in range(cfg.steps):
        idx = torch.randint(0, n, (cfg.batch_size,), generator=gen).to(dev)
        s, a, r, s2, done = (T[k][idx] for k in ("s", "a", "r", "s2", "done"))
        with torch.no_grad():
            eps = (cfg.policy_noise * torch.randn(a.shape, generator=gen).to(dev)).clamp(-cfg.noise_clip,
                                                                                          cfg.noise_clip)
            a2 = (actor_t(s2) + eps).clamp(-1, 1)
            q2 = torch.min(*(c(torch.cat([s2, a2], -1)).squeeze(-1) for c in critics_t))
            y = r + cfg.gamma * (1 - done) * q2
        loss_c = sum(((Q(i, s, a) - y) ** 2).mean() for i in range(2))
        if cfg.method == "cql":
            # log-sum-exp over uniform and policy actions (at s and s') minus data-action Q
            k = cfg.cql_samples
            uni = torch.rand((k, *a.shape), generator=gen).to(dev) * 2 - 1
            with torch.no_grad():
                pol = torch.stack([(actor(x) + 0.1 * torch.randn(a.shape, generator=gen).to(dev)).clamp(-1, 1)
                                   for x in (s, s2) for _ in range(k // 2 or 1)])
            samples = torch.cat([uni, pol])
            for i in range(2):
                q_s = torch.stack([Q(i, s, x) for x in samples])  # samples x batch
                penalty = torch.logsumexp(q_s, 0) - np.log(len(samples)) - Q(i, s, a)
                loss_c = loss_c + cfg.cql_alpha * penalty.mean()
        opt_c.zero_grad()
        loss_c.backward()
        opt_c.step()
        if ctx is not None:
            ctx.check_finite(loss_c.item(), "critic loss", step)

        pi = actor(s)
        bc = ((pi - a) ** 2).sum(-1).mean()
        if cfg.method == "td3bc":
            loss_a = -cfg.lam * Q(0, s, pi).mean() + bc if cfg.lam > 0 else bc
        else:
            loss_a = -Q(0, s, pi).mean()
        opt_a.zero_grad()
        loss_a.backward()
        opt_a.step()
        soft_update(actor_t, actor, cfg.polyak)
        soft_update(critics_t, critics, cfg.polyak)

    ev = evaluate_policy(actor, critics[0], cfg, np.random.default_rng(cfg.seed + 77))
    ev["dataset_return"] = behaviour_return(data)
    return ev


def behaviour_return(data: dict) -> float:
    """Mean undiscounted return of the dataset's episodes (the behaviour policy)."""
    starts = np.flatnonzero(np.r_[True, np.any(data["s"][1:] != data["s2"][:-1], axis=1)])
    ends = np.r_[starts[1:], len(data["s"])]
    return float(np.mean([data["r"][a:b].sum() for a, b in zip(starts, ends)][:-1]))


def continuum_label(cfg: ContinuumConfig) -> str:
    if cfg.method == "td3bc":
        return "BC" if cfg.lam == 0 else f"TD3-BC λ={cfg.lam:g}"
    return {"cql": "CQL", "naive": "Offline TD3 (naive)"}[cfg.method]
