"""A ring MDP with a continuous action and its exact values: ground truth for FB.

``n`` states on a ring, observed one-hot; the action ``a`` in [-1, 1] moves one state
left if ``a < -1/3``, right if ``a > 1/3``, else the agent stays. Small enough for exact
dynamic programming, continuous-action like the thesis's domains, and with a dataset of
uniform-random actions on ``[low, 1]`` (``low = 0`` leaves every 'left' move out: the
out-of-distribution actions of Chapter 3's didactic example, in miniature).
"""

from __future__ import annotations

import numpy as np
import torch

from .agents.losses import fb_task
from .data.dataset import OfflineDataset

N_STATES = 6


def ring_step(s: int, a: float, n: int = N_STATES) -> int:
    return (s + (1 if a > 1 / 3 else (-1 if a < -1 / 3 else 0))) % n


def ring_dataset(episodes: int = 20, T: int = 200, seed: int = 0, low: float = -1.0,
                 n: int = N_STATES) -> OfflineDataset:
    """Episodes of uniform-random actions in [low, 1] from uniform start states."""
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(episodes):
        s = int(rng.integers(n))
        obs, act = [np.eye(n)[s]], [np.zeros(1)]
        for _ in range(T):
            a = rng.uniform(low, 1)
            s = ring_step(s, a, n)
            obs.append(np.eye(n)[s])
            act.append([a])
        eps.append(dict(observation=np.array(obs), action=np.array(act), physics=np.zeros((T + 1, 1)),
                        discount=np.ones(T + 1)))
    return OfflineDataset.from_episodes(eps, name="ring")


def policy_q(next_state: list[int], reward: np.ndarray, gamma: float, actions: np.ndarray,
             n: int = N_STATES) -> np.ndarray:
    """Exact ``Q^pi(s, a) = r(s') + gamma V^pi(s')`` (reward on the next state, as the
    thesis's ``Q = sum_t gamma^t r(s_{t+1})``) of the deterministic policy whose successor
    of ``s`` is ``next_state[s]``, on an ``n x len(actions)`` grid."""
    A, b = np.eye(n), np.zeros(n)
    for s in range(n):
        A[s, next_state[s]] -= gamma
        b[s] = reward[next_state[s]]
    V = np.linalg.solve(A, b)
    return np.array([[reward[ring_step(s, a, n)] + gamma * V[ring_step(s, a, n)] for a in actions]
                     for s in range(n)])


@torch.no_grad()
def fb_q_check(agent, data: OfflineDataset, goal: int, gamma: float, grid: int = 9) -> dict:
    """FB's ``Q = F(s, a, z)^T E_rho[r B]`` for the reward ``1[s = goal]`` against the exact
    Q of its own policy ``pi_z``, with ``rho`` the dataset's next-state distribution.

    Returns the correlation, the mean absolute error and the range of the exact Q over
    the state x action grid, and the agent's policy (seed 0).
    """
    n = data.obs_dim
    nxt = data.observation[data.transitions]
    r = (nxt.argmax(1) == goal).astype(np.float32)
    z = agent.infer_task(nxt, r)[:1]
    z_raw = fb_task(agent.B(torch.as_tensor(nxt, device=agent.device)[None].expand(agent.S, -1, -1)),
                    torch.as_tensor(r, device=agent.device)[None].expand(agent.S, -1), normalise=False)[:1]
    states = np.eye(n, dtype=np.float32)
    acts = agent.act(states, z.expand(agent.S, -1))[0, :, 0].float().cpu().numpy()
    pi = [ring_step(s, a, n) for s, a in enumerate(acts)]
    actions = np.linspace(-1, 1, grid)
    q_dp = policy_q(pi, np.eye(n)[goal], gamma, actions, n)
    o = torch.as_tensor(np.repeat(states, grid, 0), device=agent.device)[None].expand(agent.S, -1, -1)
    a = torch.as_tensor(np.tile(actions, n)[:, None], dtype=torch.float32, device=agent.device)[None]
    F = agent.F(o, a.expand(agent.S, -1, -1), z.expand(agent.S, o.shape[1], -1))[:1]
    q_fb = (F.float() * z_raw[:, None, None, :]).sum(-1).min(1).values[0].reshape(n, grid).cpu().numpy()
    return {"corr": float(np.corrcoef(q_dp.ravel(), q_fb.ravel())[0, 1]),
            "mae": float(np.abs(q_dp - q_fb).mean()), "range": float(q_dp.max() - q_dp.min()),
            "policy": pi}
