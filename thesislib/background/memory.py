"""Memory under partial observability (Chapter 2, "Partial Observability" and "Dynamics
Generalisation": memory models, Eq. "generalised memory model").

The *cue-recall* POMDP: at t = 0 the agent observes a cue (left or right); for the next
``delay`` steps it observes only noise; at the last step it sees a "decide" flag and
must pick the side of the cue (reward 1, else 0). The last observation carries no
information about the cue, so any memoryless policy ``pi(a | o_t)`` succeeds half the
time, while a policy on the history ``pi(a | o_0, ..., o_t)``, here a GRU whose hidden
state ``h_t = f(o_t, h_{t-1})`` is carried through the episode, can solve it.

Both policies are trained with REINFORCE on batches of episodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..results import RunContext
from ..utils import run_device, seed_everything

OBS_DIM = 4  # [cue left, cue right, decide flag, noise]


@dataclass(frozen=True)
class MemoryConfig:
    seed: int = 0
    memory: bool = True
    """True: GRU policy over the history; False: MLP on the latest observation only."""
    delay: int = 8
    updates: int = 400
    batch_size: int = 128
    hidden: int = 32
    lr: float = 3e-3
    eval_every: int = 20
    device: str = "cpu"
    """Torch device of the policy and the episodes ("cpu" or "cuda"; episodes are drawn on
    the CPU generator and moved, so they are the same on every device)."""


def episodes(batch: int, delay: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Observations (batch, delay + 2, OBS_DIM) and the cue (batch,) in {0, 1}."""
    cue = torch.randint(0, 2, (batch,), generator=gen)
    T = delay + 2
    obs = torch.zeros(batch, T, OBS_DIM)
    obs[torch.arange(batch), 0, cue] = 1.0
    obs[:, :, 3] = torch.randn(batch, T, generator=gen)
    obs[:, -1, 2] = 1.0
    return obs, cue


class GRUPolicy(nn.Module):
    def __init__(self, hidden: int):
        super().__init__()
        self.encode = nn.Sequential(nn.Linear(OBS_DIM, hidden), nn.Tanh())
        self.gru = nn.GRU(hidden, hidden, batch_first=True)
        self.head = nn.Linear(hidden, 2)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h, _ = self.gru(self.encode(obs))  # hidden state carried from zeros
        return self.head(h[:, -1])


class MLPPolicy(nn.Module):
    def __init__(self, hidden: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(OBS_DIM, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                                 nn.ReLU(), nn.Linear(hidden, 2))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs[:, -1])  # the latest observation only


def run_memory(cfg: MemoryConfig, ctx: RunContext | None = None) -> dict:
    dev = run_device(cfg.device)
    seed_everything(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    policy = (GRUPolicy(cfg.hidden) if cfg.memory else MLPPolicy(cfg.hidden)).to(dev)
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    curve, baseline = [], 0.5
    for k in range(cfg.updates + 1):
        if k % cfg.eval_every == 0 or k == cfg.updates:
            with torch.no_grad():
                obs, cue = (x.to(dev) for x in episodes(1024, cfg.delay, gen))
                success = (policy(obs).argmax(-1) == cue).float().mean().item()
            curve.append((k, success))
        if k == cfg.updates:
            break
        obs, cue = (x.to(dev) for x in episodes(cfg.batch_size, cfg.delay, gen))
        dist = torch.distributions.Categorical(logits=policy(obs))
        a = dist.sample()
        r = (a == cue).float()
        loss = -((r - baseline) * dist.log_prob(a)).mean()
        baseline = 0.9 * baseline + 0.1 * r.mean().item()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if ctx is not None:
            ctx.check_finite(loss.item(), "policy-gradient loss", k)
    return {"curve": curve, "final_success": curve[-1][1]}
