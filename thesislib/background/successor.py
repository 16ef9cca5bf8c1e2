"""Successor representations, successor features and forward-backward representations
(Chapter 2, "Multi-step Model-based Reinforcement Learning").

Three ways to the same object, from exact to learned:

1. The successor representation of a tabular MDP in closed form (Eq. "SR"),
   ``M^pi(s0, a0, s) = sum_t gamma^t Pr(s_{t+1} = s | s0, a0)``, i.e.
   ``M^pi = P (I - gamma diag(1 - term) P_pi)^{-1}``, and ``Q^pi_R = M^pi R``
   (Eq. "Q from SR") for any reward R, by a matrix-vector product.
2. Successor features ``psi^pi(s, a) = E[sum_t gamma^t phi(s_{t+1})]`` (Eq. "successor
   features") learned by TD from reward-free transitions; ``Q^pi_R = psi^pi w_R`` with
   ``w_R`` found by least squares on reward-labelled states (Eq. "Q from SFs").
3. A forward-backward representation (Eq. "forward-backward framework") learned from the
   same data: ``M^{pi_z}(s0, a0, ds) ~ F(s0, a0, z)^T B(s) rho(ds)`` for a whole family of
   policies ``pi_z(s) = argmax_a F(s, a, z)^T z``. A new task is solved zero-shot: infer
   ``z_R = E_{s ~ rho}[R(s) B(s)]`` from reward-labelled states and act with ``pi_{z_R}``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as Fn

from ..agents.losses import fb_measure_loss, orthonormality_loss
from ..nets import mlp, soft_update, target_copy
from ..results import RunContext
from ..utils import run_device, seed_everything
from .mdp import TabularMDP, evaluate_policy, gridworld, policy_matrix, value_iteration


# ------------------------------------------------------------------------------ exact SR
def successor_representation(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """Closed-form SR of ``policy``, shape (S, A, S): discounted occupancy of next states."""
    pi = policy_matrix(mdp, policy)
    S = mdp.n_states
    P_pi = np.einsum("sa,sat->st", pi, mdp.P)
    cont = (~mdp.terminal).astype(float)
    # rows: distribution of s_{t+1}; continuing from s_{t+1} requires it to be non-terminal
    return mdp.P @ np.linalg.inv(np.eye(S) - mdp.gamma * cont[:, None] * P_pi)


def q_from_sr(M: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Q^pi_R(s, a) = sum_s M^pi(s, a, s') R(s')."""
    return M @ R


# ------------------------------------------------------------------------- data + SFs
@dataclass(frozen=True)
class Transitions:
    s: np.ndarray
    a: np.ndarray
    s2: np.ndarray


def collect_uniform(mdp: TabularMDP, n: int, rng: np.random.Generator) -> Transitions:
    """``n`` reward-free transitions: s uniform over states, a uniform, s' ~ P(.|s, a)."""
    s = rng.integers(0, mdp.n_states, n)
    a = rng.integers(0, mdp.n_actions, n)
    cdf = np.cumsum(mdp.P[s, a], axis=-1)
    s2 = np.minimum((cdf < rng.random((n, 1))).sum(axis=1), mdp.n_states - 1)
    return Transitions(s, a, s2)


def td_successor_features(mdp: TabularMDP, data: Transitions, phi: np.ndarray,
                          policy: np.ndarray, *, sweeps: int = 150, lr: float = 1.0) -> np.ndarray:
    """Batch expected-SARSA TD for successor features, shape (S, A, d).

    Each sweep moves every psi(s, a) by ``lr`` times the mean TD error of the dataset's
    transitions from (s, a):
    delta = phi(s') + gamma (1 - term(s')) sum_a' pi(a'|s') psi(s', a') - psi(s, a).
    Pairs absent from the data keep psi = 0.
    """
    pi = policy_matrix(mdp, policy)
    S, A, d = mdp.n_states, mdp.n_actions, phi.shape[1]
    psi = np.zeros((S, A, d))
    cont = (~mdp.terminal[data.s2]).astype(float)[:, None]
    pair = data.s * A + data.a
    counts = np.maximum(np.bincount(pair, minlength=S * A), 1)[:, None]
    for _ in range(sweeps):
        nxt = np.einsum("ba,bad->bd", pi[data.s2], psi[data.s2])
        delta = phi[data.s2] + mdp.gamma * cont * nxt - psi[data.s, data.a]
        mean_delta = np.stack([np.bincount(pair, delta[:, k], minlength=S * A) for k in range(d)], 1)
        psi += lr * (mean_delta / counts).reshape(S, A, d)
    return psi


def infer_reward_weights(phi: np.ndarray, rewards: np.ndarray) -> np.ndarray:
    """w_R = argmin_w E[(R(s) - phi(s)^T w)^2] by least squares."""
    return np.linalg.lstsq(phi, rewards, rcond=None)[0]


# ------------------------------------------------------------------ discrete-action FB
@dataclass(frozen=True)
class DiscreteFBConfig:
    seed: int = 0
    layout: str | None = None
    slip: float = 0.1
    gamma: float = 0.9
    transitions: int = 20_000
    d: int = 32
    hidden: int = 128
    steps: int = 3_000
    batch_size: int = 256
    lr: float = 3e-4
    polyak: float = 0.01
    z_mix_ratio: float = 0.5
    orthonormality_coef: float = 1.0
    goals: tuple[int, ...] = (-1, 5, 20, 30)
    """Goal states (indices; negative counts from the end) of the evaluation tasks."""
    device: str = "cpu"
    """Torch device of F, B and the batches ("cpu" or "cuda"; random draws are made on the
    CPU generator and moved, so the samples are the same on every device)."""


def reward_free_grid(cfg: DiscreteFBConfig) -> TabularMDP:
    """The gridworld's dynamics without terminal states: one MDP, many tasks."""
    base = gridworld(cfg.layout, slip=cfg.slip, gamma=cfg.gamma)
    return base.with_reward(np.zeros(base.n_states), terminal=np.zeros(base.n_states, bool))


class DiscreteFB(torch.nn.Module):
    """F(s, ., z) in R^{A x d} and B(s) in R^d over one-hot states."""

    def __init__(self, n_states: int, n_actions: int, d: int, hidden: int):
        super().__init__()
        self.n_states, self.n_actions, self.d = n_states, n_actions, d
        self.F = mlp(n_states + d, (hidden, hidden), n_actions * d, input_norm=True)
        self.B = mlp(n_states, (hidden, hidden), d)

    def forward_F(self, s: torch.Tensor, z: torch.Tensor) -> torch.Tensor:  # batch x A x d
        x = torch.cat([Fn.one_hot(s, self.n_states).float(), z], -1)
        return self.F(x).view(-1, self.n_actions, self.d)

    def backward_B(self, s: torch.Tensor) -> torch.Tensor:  # batch x d, norm sqrt(d)
        b = self.B(Fn.one_hot(s, self.n_states).float())
        return np.sqrt(self.d) * Fn.normalize(b, dim=-1)

    def q(self, s: torch.Tensor, z: torch.Tensor) -> torch.Tensor:  # batch x A
        return torch.einsum("bad,bd->ba", self.forward_F(s, z), z)


def sample_z(model: DiscreteFB, s: torch.Tensor, ratio: float, gen: torch.Generator) -> torch.Tensor:
    """Half Gaussian directions on the sqrt(d)-sphere, half B(s) of dataset states
    (Appendix "Task Sampling Distribution Z")."""
    n, d = len(s), model.d
    z = np.sqrt(d) * Fn.normalize(torch.randn(n, d, generator=gen).to(s.device), dim=-1)
    use_b = torch.rand(n, generator=gen).to(s.device) < ratio
    perm = torch.randperm(n, generator=gen).to(s.device)
    with torch.no_grad():
        zb = model.backward_B(s[perm])
    return torch.where(use_b[:, None], zb, z)


def fb_loss(model: DiscreteFB, target: DiscreteFB, s, a, s2, z, gamma: float,
            ortho: float) -> tuple[torch.Tensor, dict]:
    """The FB loss of Chapter 3's agents (:func:`thesislib.agents.losses.fb_measure_loss`,
    Eq. FB loss, and :func:`~thesislib.agents.losses.orthonormality_loss`) for a discrete
    action: M = F(s,a,z) B(s')^T over the batch, the target's action the argmax of its Q."""
    n = len(s)
    rows = torch.arange(n, device=s.device)
    F_sa = model.forward_F(s, z)[rows, a]  # batch x d
    B_next = model.backward_B(s2)  # batch x d
    with torch.no_grad():
        q_next = target.q(s2, z)
        a2 = q_next.argmax(-1)
        F_next = target.forward_F(s2, z)[rows, a2]
        M_bar = F_next @ target.backward_B(s2).T  # batch x batch
    M = F_sa @ B_next.T  # batch x batch
    loss_fb = fb_measure_loss(M, M_bar, torch.full((n,), gamma, device=s.device))
    loss_ortho = orthonormality_loss(B_next)
    loss = loss_fb + ortho * loss_ortho
    return loss, {"fb_loss": loss_fb.item(), "ortho_loss": loss_ortho.item()}


def infer_z(model: DiscreteFB, states: np.ndarray, rewards: np.ndarray, normalise: bool = True):
    """z_R = E[R(s) B(s)] over reward-labelled states (scaled to norm sqrt(d) if ``normalise``)."""
    dev = next(model.parameters()).device
    with torch.no_grad():
        B = model.backward_B(torch.as_tensor(states, device=dev))
        z = (torch.as_tensor(rewards, dtype=torch.float32, device=dev)[:, None] * B).mean(0)
    return np.sqrt(model.d) * Fn.normalize(z, dim=0) if normalise else z


def train_discrete_fb(cfg: DiscreteFBConfig, ctx: RunContext | None = None):
    """Train FB on uniform reward-free transitions of :func:`reward_free_grid`.

    Returns ``(model, mdp, data, losses)``.
    """
    dev = run_device(cfg.device)
    rng = seed_everything(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)  # CPU draws, moved to the device
    mdp = reward_free_grid(cfg)
    data = collect_uniform(mdp, cfg.transitions, rng)
    model = DiscreteFB(mdp.n_states, mdp.n_actions, cfg.d, cfg.hidden).to(dev)
    target = target_copy(model)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    S, A, S2 = (torch.as_tensor(x, device=dev) for x in (data.s, data.a, data.s2))
    losses = []
    for step in range(cfg.steps):
        idx = torch.randint(0, len(S), (cfg.batch_size,), generator=gen).to(dev)
        s, a, s2 = S[idx], A[idx], S2[idx]
        z = sample_z(model, s, cfg.z_mix_ratio, gen)
        loss, info = fb_loss(model, target, s, a, s2, z, cfg.gamma, cfg.orthonormality_coef)
        opt.zero_grad()
        loss.backward()
        opt.step()
        soft_update(target, model, cfg.polyak)
        if ctx is not None:
            ctx.check_finite(loss.item(), "FB loss", step)
        if step % 50 == 0 or step == cfg.steps - 1:
            losses.append((step, info["fb_loss"]))
    return model, mdp, data, losses


def goal_task(mdp: TabularMDP, goal: int) -> TabularMDP:
    R = np.zeros(mdp.n_states)
    R[goal] = 1.0
    return mdp.with_reward(R)


def run_discrete_fb(cfg: DiscreteFBConfig, ctx: RunContext | None = None) -> dict:
    """Train FB, then solve goal-reaching tasks zero-shot; compare with the optimum.

    For each goal g: label the dataset's next states with R_g(s') = 1[s' = g], infer z,
    act greedily with F(s, a, z)^T z, and compute the exact return of that policy and of
    the optimal policy (value iteration) from the uniform start distribution.
    """
    model, mdp, data, losses = train_discrete_fb(cfg, ctx)
    S = mdp.n_states
    all_s = torch.arange(S, device=next(model.parameters()).device)
    tasks = []
    for g in cfg.goals:
        g = g % S
        task = goal_task(mdp, g)
        rewards = task.R[data.s2]
        z = infer_z(model, data.s2, rewards)
        z_raw = infer_z(model, data.s2, rewards, normalise=False)
        with torch.no_grad():
            q_fb = model.q(all_s, z.expand(S, -1)).cpu().numpy()
            # Q recovered linearly: F(s,a,z)^T E[R B] estimates Q^{pi_z}_R (rho = data distribution)
            q_lin = torch.einsum("bad,d->ba", model.forward_F(all_s, z.expand(S, -1)), z_raw).cpu().numpy()
        pi = q_fb.argmax(1)
        V_pi, Q_pi = evaluate_policy(task, pi)
        V_star, _, _ = value_iteration(task)
        uniform = np.full(S, 1.0 / S)
        j_fb, j_star = float(uniform @ V_pi), float(uniform @ V_star)
        j_random = float(uniform @ evaluate_policy(task, np.full((S, mdp.n_actions), 0.25))[0])
        q_corr = float(np.corrcoef(q_lin.ravel(), Q_pi.ravel())[0, 1])
        tasks.append({"goal": int(g), "return_fb": j_fb, "return_optimal": j_star,
                      "return_random": j_random, "normalised": (j_fb - j_random) / (j_star - j_random),
                      "q_correlation": q_corr,
                      "q_relative_error": float(np.abs(q_lin - Q_pi).mean() / np.abs(Q_pi).mean()),
                      "policy": pi.tolist()})
    return {"tasks": tasks, "losses": losses,
            "mean_normalised": float(np.mean([t["normalised"] for t in tasks]))}
