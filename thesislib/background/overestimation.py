"""Overestimation: one critic vs TD3's clipped double-Q (Chapter 2, "Actor critic methods").

TD3's critic target (Eq. "TD3 critic loss") is

    y = r + gamma * min_{i=1,2} Q_{phi_i^-}(s', pi(s') + eps),  eps ~ clip(N(0, sigma), -c, c).

With a single critic the actor climbs whatever positive errors the critic makes and the
bootstrapped target carries them forward, so the critic *overestimates* the return of
its own policy. This demo measures that bias: every ``eval_every`` steps it compares the
critic's prediction ``Q_1(s, pi(s))`` at fresh start states with the true discounted
return of ``pi`` from those states (computed by rolling out the noise-free dynamics).

Environment ("noisy reach"): ``s in [-1, 1]^dim``, ``a in [-1, 1]^dim``,
``s' = clip(s + 0.25 a)``, ``r = 1 - |s'|^2 / dim + noise``, noise ``N(0, reward_noise^2)``;
episodes of ``episode_steps`` steps that end by time limit (so the critic bootstraps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ..nets import mlp, soft_update, target_copy
from ..results import RunContext
from ..utils import run_device, seed_everything


@dataclass(frozen=True)
class OverestimationConfig:
    seed: int = 0
    twin: bool = True
    """True: TD3's clipped double-Q target; False: the target of a single critic."""
    steps: int = 6_000
    hidden: int = 64
    dim: int = 4
    reward_noise: float = 1.0
    gamma: float = 0.8
    episode_steps: int = 50
    batch_size: int = 128
    lr: float = 1e-3
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    explore_noise: float = 0.1
    policy_delay: int = 2
    tau: float = 0.05
    start_steps: int = 500
    eval_every: int = 500
    eval_states: int = 64
    device: str = "cpu"
    """Torch device of the networks and batches ("cpu" or "cuda")."""


class NoisyReach:
    def __init__(self, dim: int, reward_noise: float, rng: np.random.Generator):
        self.dim, self.noise, self.rng = dim, reward_noise, rng

    def reset(self, n: int | None = None) -> np.ndarray:
        return self.rng.uniform(-1, 1, size=(self.dim,) if n is None else (n, self.dim))

    @staticmethod
    def next_state(s: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.clip(s + 0.25 * np.clip(a, -1, 1), -1, 1)

    def mean_reward(self, s2: np.ndarray) -> np.ndarray:
        return 1.0 - np.mean(s2 ** 2, axis=-1)

    def step(self, s: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, float]:
        s2 = self.next_state(s, a)
        return s2, float(self.mean_reward(s2) + self.noise * self.rng.standard_normal())


def true_return(env: NoisyReach, actor: nn.Module, s0: np.ndarray, gamma: float,
                horizon: int) -> np.ndarray:
    """Discounted return of the deterministic ``actor`` from each row of ``s0``
    (expected reward: the noise has mean zero)."""
    s, G = s0.copy(), np.zeros(len(s0))
    dev = next(actor.parameters()).device
    with torch.no_grad():
        for t in range(horizon):
            a = actor(torch.as_tensor(s, dtype=torch.float32, device=dev)).cpu().numpy()
            s = env.next_state(s, a)
            G += gamma ** t * env.mean_reward(s)
    return G


def run_overestimation(cfg: OverestimationConfig, ctx: RunContext | None = None) -> dict:
    """Train a TD3 agent online and track critic bias; returns the bias curve."""
    dev = run_device(cfg.device)
    rng = seed_everything(cfg.seed)
    env = NoisyReach(cfg.dim, cfg.reward_noise, rng)
    d = cfg.dim
    actor = mlp(d, (cfg.hidden, cfg.hidden), d, output_activation=nn.Tanh()).to(dev)
    critics = nn.ModuleList([mlp(2 * d, (cfg.hidden, cfg.hidden), 1)
                             for _ in range(2 if cfg.twin else 1)]).to(dev)
    actor_t, critics_t = target_copy(actor), target_copy(critics)
    opt_a = torch.optim.Adam(actor.parameters(), lr=cfg.lr)
    opt_c = torch.optim.Adam(critics.parameters(), lr=cfg.lr)
    horizon = int(np.ceil(np.log(1e-3) / np.log(cfg.gamma)))

    S = np.zeros((cfg.steps, d), np.float32)
    A = np.zeros((cfg.steps, d), np.float32)
    Rw = np.zeros(cfg.steps, np.float32)
    S2 = np.zeros((cfg.steps, d), np.float32)
    eval_s0 = np.random.default_rng(cfg.seed + 10_000).uniform(-1, 1, (cfg.eval_states, d))
    curve = []
    s, t = env.reset(), 0
    for n in range(cfg.steps):
        if n < cfg.start_steps:
            a = rng.uniform(-1, 1, d)
        else:
            with torch.no_grad():
                a = actor(torch.as_tensor(s, dtype=torch.float32, device=dev)).cpu().numpy()
            a = np.clip(a + cfg.explore_noise * rng.standard_normal(d), -1, 1)
        s2, r = env.step(s, a)
        S[n], A[n], Rw[n], S2[n] = s, a, r, s2
        s, t = s2, t + 1
        if t >= cfg.episode_steps:
            s, t = env.reset(), 0

        if n + 1 >= cfg.start_steps:
            idx = rng.integers(0, n + 1, cfg.batch_size)
            bs, ba, br, bs2 = (torch.as_tensor(x[idx], device=dev) for x in (S, A, Rw, S2))
            with torch.no_grad():
                eps = (cfg.policy_noise * torch.randn_like(ba)).clamp(-cfg.noise_clip, cfg.noise_clip)
                a2 = (actor_t(bs2) + eps).clamp(-1, 1)
                q_next = torch.stack([q(torch.cat([bs2, a2], -1)).squeeze(-1) for q in critics_t])
                y = br + cfg.gamma * q_next.min(0).values
            loss_c = sum(((q(torch.cat([bs, ba], -1)).squeeze(-1) - y) ** 2).mean() for q in critics)
            opt_c.zero_grad()
            loss_c.backward()
            opt_c.step()
            if ctx is not None:
                ctx.check_finite(loss_c.item(), "critic loss", n)
            if n % cfg.policy_delay == 0:
                loss_a = -critics[0](torch.cat([bs, actor(bs)], -1)).mean()
                opt_a.zero_grad()
                loss_a.backward()
                opt_a.step()
                soft_update(actor_t, actor, cfg.tau)
                soft_update(critics_t, critics, cfg.tau)

        if (n + 1) % cfg.eval_every == 0:
            with torch.no_grad():
                s0 = torch.as_tensor(eval_s0, dtype=torch.float32, device=dev)
                q_pred = critics[0](torch.cat([s0, actor(s0)], -1)).squeeze(-1).cpu().numpy()
            g = true_return(env, actor, eval_s0, cfg.gamma, horizon)
            curve.append({"step": n + 1, "q_pred": float(q_pred.mean()), "q_true": float(g.mean()),
                          "bias": float((q_pred - g).mean())})
    return {"curve": curve, "final_bias": curve[-1]["bias"], "final_return": curve[-1]["q_true"],
            "mean_bias_second_half": float(np.mean([c["bias"] for c in curve[len(curve) // 2:]]))}
