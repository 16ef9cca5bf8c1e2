"""Tabular MDPs (Chapter 2, "Markov Decision Processes" and "Value Functions").

An MDP here is ``M = (S, A, P, R, rho_0)`` with the thesis's convention that the reward
depends on the next state, ``r_t = R(s_{t+1})``, and that some states are terminal: the
episode ends on entering them. So for every policy

    Q^pi(s, a) = sum_{s'} P(s'|s, a) [ R(s') + gamma (1 - term(s')) V^pi(s') ]      (Bellman)
    Q^*(s, a)  = sum_{s'} P(s'|s, a) [ R(s') + gamma (1 - term(s')) max_a' Q^*(s', a') ]

This module holds the gridworld used by every Chapter 2 demo, exact dynamic programming
(value iteration, policy evaluation) and two model-free learners on samples: tabular
Q-learning (Eq. "Q-learning update") and REINFORCE (the policy gradient theorem).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

ACTIONS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])  # up, down, left, right (row, col)
ACTION_NAMES = ("up", "down", "left", "right")


@dataclass(frozen=True)
class TabularMDP:
    P: np.ndarray
    """Transition probabilities, shape (S, A, S)."""
    R: np.ndarray
    """Reward of entering each state, shape (S,)."""
    terminal: np.ndarray
    """Episode ends on entering these states, shape (S,) bool."""
    rho0: np.ndarray
    """Initial state distribution, shape (S,)."""
    gamma: float
    coords: np.ndarray | None = None
    """(row, col) of each state in the grid, shape (S, 2), for plotting."""
    shape: tuple[int, int] | None = None

    @property
    def n_states(self) -> int:
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        return self.P.shape[1]

    def with_reward(self, R: np.ndarray, terminal: np.ndarray | None = None) -> "TabularMDP":
        """The same dynamics with another task (reward function)."""
        R = np.asarray(R, dtype=float)
        if R.shape != (self.n_states,):
            raise ValueError(f"reward must have shape ({self.n_states},), got {R.shape}")
        return dataclasses.replace(self, R=R, terminal=self.terminal if terminal is None
                                   else np.asarray(terminal, dtype=bool))


def gridworld(layout: str | None = None, *, slip: float = 0.1, gamma: float = 0.95) -> TabularMDP:
    """A gridworld from an ASCII ``layout``: ``#`` wall, ``S`` start, ``G`` goal (reward 1
    on entering, terminal), ``.`` free. Each move goes in a uniformly random direction with
    probability ``slip``; moving into a wall or the border stays put."""
    layout = layout or DEFAULT_LAYOUT
    rows = [r for r in layout.strip().splitlines()]
    if len({len(r) for r in rows}) != 1:
        raise ValueError("all rows of a gridworld layout must have the same length")
    cells = [(i, j) for i, r in enumerate(rows) for j, c in enumerate(r) if c != "#"]
    index = {c: k for k, c in enumerate(cells)}
    S, A = len(cells), len(ACTIONS)
    P = np.zeros((S, A, S))
    for (i, j), s in index.items():
        for a in range(A):
            for b in range(A):
                prob = (1 - slip) * (a == b) + slip / A
                ni, nj = i + ACTIONS[b][0], j + ACTIONS[b][1]
                P[s, a, index.get((ni, nj), s)] += prob
    char = {index[c]: rows[c[0]][c[1]] for c in cells}
    R = np.array([1.0 if char[s] == "G" else 0.0 for s in range(S)])
    starts = np.array([char[s] == "S" for s in range(S)], dtype=float)
    if starts.sum() == 0 or R.sum() == 0:
        raise ValueError("a layout needs at least one 'S' and one 'G'")
    return TabularMDP(P=P, R=R, terminal=R > 0, rho0=starts / starts.sum(), gamma=gamma,
                      coords=np.array(cells), shape=(len(rows), len(rows[0])))


DEFAULT_LAYOUT = """
S....#..
.##..#..
..#.....
..#..##.
.....#..
##.#...G
"""


# ---------------------------------------------------------------------- dynamic programming
def backup(mdp: TabularMDP, V: np.ndarray) -> np.ndarray:
    """Q(s, a) = sum_s' P(s'|s,a) [R(s') + gamma (1 - term(s')) V(s')]."""
    target = mdp.R + mdp.gamma * (~mdp.terminal) * V
    return mdp.P @ target


def value_iteration(mdp: TabularMDP, *, tol: float = 1e-10, max_iter: int = 10_000):
    """Iterate the Bellman optimality operator to a fixed point.

    Returns ``(V*, Q*, residuals)`` where ``residuals[k]`` is ``max |V_{k+1} - V_k|``.
    """
    V = np.zeros(mdp.n_states)
    residuals = []
    for _ in range(max_iter):
        Q = backup(mdp, V)
        V_new = Q.max(axis=1)
        residuals.append(float(np.max(np.abs(V_new - V))))
        V = V_new
        if residuals[-1] < tol:
            break
    return V, backup(mdp, V), np.array(residuals)


def bellman_optimality_residual(mdp: TabularMDP, Q: np.ndarray) -> float:
    """max |Q - T*Q|: zero exactly at Q*."""
    return float(np.max(np.abs(Q - backup(mdp, Q.max(axis=1)))))


def policy_matrix(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """A policy as an (S, A) matrix of probabilities (accepts greedy action indices)."""
    policy = np.asarray(policy)
    if policy.ndim == 1:
        pi = np.zeros((mdp.n_states, mdp.n_actions))
        pi[np.arange(mdp.n_states), policy] = 1.0
        return pi
    return policy


def evaluate_policy(mdp: TabularMDP, policy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``(V^pi, Q^pi)`` by solving the Bellman equation as a linear system."""
    pi = policy_matrix(mdp, policy)
    P_pi = np.einsum("sa,sat->st", pi, mdp.P)
    cont = mdp.gamma * (~mdp.terminal)
    # V = P_pi (R + gamma (1-term) V)  =>  (I - P_pi diag(cont)) V = P_pi R
    V = np.linalg.solve(np.eye(mdp.n_states) - P_pi * cont[None, :], P_pi @ mdp.R)
    return V, backup(mdp, V)


def expected_return(mdp: TabularMDP, policy: np.ndarray) -> float:
    """J(pi) = E_{s0 ~ rho0} V^pi(s0)."""
    return float(mdp.rho0 @ evaluate_policy(mdp, policy)[0])


def greedy(Q: np.ndarray) -> np.ndarray:
    return np.argmax(Q, axis=1)


# --------------------------------------------------------------------------- sampling
class Sampler:
    """Fast sampling of s' ~ P(.|s, a) and s0 ~ rho0 with cumulative tables."""

    def __init__(self, mdp: TabularMDP, rng: np.random.Generator):
        self.mdp, self.rng = mdp, rng
        self.cdf = np.cumsum(mdp.P, axis=-1)
        self.cdf0 = np.cumsum(mdp.rho0)

    def reset(self) -> int:
        return int(min(np.searchsorted(self.cdf0, self.rng.random()), self.mdp.n_states - 1))

    def step(self, s: int, a: int) -> tuple[int, float, bool]:
        s2 = int(min(np.searchsorted(self.cdf[s, a], self.rng.random()), self.mdp.n_states - 1))
        return s2, float(self.mdp.R[s2]), bool(self.mdp.terminal[s2])


def q_learning(mdp: TabularMDP, *, steps: int, rng: np.random.Generator, alpha: float = 0.1,
               epsilon: float = 0.1, max_episode_steps: int = 100, eval_every: int = 500):
    """Tabular Q-learning with epsilon-greedy exploration.

    Returns ``(Q, curve)``; ``curve`` is a list of ``(env_steps, J(greedy(Q)))``.
    """
    Q = np.zeros((mdp.n_states, mdp.n_actions))
    env = Sampler(mdp, rng)
    curve = [(0, expected_return(mdp, greedy(Q)))]
    s, t = env.reset(), 0
    for n in range(1, steps + 1):
        a = int(rng.integers(mdp.n_actions)) if rng.random() < epsilon else \
            int(rng.choice(np.flatnonzero(Q[s] == Q[s].max())))
        s2, r, done = env.step(s, a)
        delta = r + (0.0 if done else mdp.gamma * Q[s2].max()) - Q[s, a]  # TD error
        Q[s, a] += alpha * delta
        s, t = s2, t + 1
        if done or t >= max_episode_steps:
            s, t = env.reset(), 0
        if n % eval_every == 0:
            curve.append((n, expected_return(mdp, greedy(Q))))
    return Q, curve


def softmax(x: np.ndarray) -> np.ndarray:
    z = np.exp(x - x.max(axis=-1, keepdims=True))
    return z / z.sum(axis=-1, keepdims=True)


def reinforce(mdp: TabularMDP, *, steps: int, rng: np.random.Generator, lr: float = 0.5,
              max_episode_steps: int = 100, eval_every: int = 500):
    """REINFORCE with a tabular softmax policy and a running-mean baseline.

    theta <- theta + lr * grad log pi(a_t|s_t) (G_t - b), G_t the discounted return
    (Eq. "policy gradient theorem"). Returns ``(theta, curve)`` like :func:`q_learning`,
    where J is that of the (stochastic) policy itself.
    """
    theta = np.zeros((mdp.n_states, mdp.n_actions))
    env = Sampler(mdp, rng)
    curve = [(0, expected_return(mdp, softmax(theta)))]
    n, baseline, next_eval = 0, 0.0, eval_every
    while n < steps:
        s, episode = env.reset(), []
        for _ in range(max_episode_steps):
            a = int(rng.choice(mdp.n_actions, p=softmax(theta[s])))
            s2, r, done = env.step(s, a)
            episode.append((s, a, r))
            s, n = s2, n + 1
            if done or n >= steps:
                break
        G = 0.0
        for k in reversed(range(len(episode))):
            s_k, a_k, r_k = episode[k]
            G = r_k + mdp.gamma * G
            grad_log = -softmax(theta[s_k])
            grad_log[a_k] += 1.0
            theta[s_k] += lr * (mdp.gamma ** k) * (G - baseline) * grad_log
        baseline += 0.05 * (G - baseline)
        while n >= next_eval:
            curve.append((next_eval, expected_return(mdp, softmax(theta))))
            next_eval += eval_every
    return theta, curve


@dataclass(frozen=True)
class ControlConfig:
    seed: int = 0
    method: str = "q_learning"
    """``q_learning`` or ``reinforce``."""
    steps: int = 20_000
    gamma: float = 0.95
    slip: float = 0.1
    alpha: float = 0.1
    """Q-learning step size."""
    epsilon: float = 0.1
    """Q-learning exploration rate."""
    pg_lr: float = 0.5
    """REINFORCE step size."""
    eval_every: int = 500


def run_control(cfg: ControlConfig, ctx=None) -> dict:
    """Learning curve J(pi) vs environment steps of one model-free learner."""
    mdp = gridworld(slip=cfg.slip, gamma=cfg.gamma)
    rng = np.random.default_rng(cfg.seed)
    if cfg.method == "q_learning":
        _, curve = q_learning(mdp, steps=cfg.steps, rng=rng, alpha=cfg.alpha, epsilon=cfg.epsilon,
                              eval_every=cfg.eval_every)
    elif cfg.method == "reinforce":
        _, curve = reinforce(mdp, steps=cfg.steps, rng=rng, lr=cfg.pg_lr, eval_every=cfg.eval_every)
    else:
        raise ValueError(f"unknown method {cfg.method!r}; choose from ['q_learning', 'reinforce']")
    V_star, _, _ = value_iteration(mdp)
    return {"curve": curve, "optimal_return": float(mdp.rho0 @ V_star)}
