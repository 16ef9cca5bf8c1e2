"""PEARL planning latency at the thesis's planner sizes (Chapter 5, "Performance").

    .venv/bin/python benchmarks/bench_pearl_latency.py [--obs-dim 40] [--action-dim 12] [--repeats 10]

25 candidates x 10 particles x 5 MPPI iterations over a 300-minute horizon (30 steps of
10 minutes) through a 5-member ensemble of 200-wide tanh networks (5 layers), inputs the
current and 2 previous observations plus the action. Reports the FLOPs of one planning
step, the latency per action, and the floor that this machine's matmul rate implies.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from thesislib.agents.pearl import MPPIPlanner, PlannerConfig, ProbabilisticEnsemble, ensemble_step, planner_flops


def matmul_rate(n: int = 512, repeats: int = 20) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * n ** 3 * repeats / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--obs-dim", type=int, default=40)
    ap.add_argument("--action-dim", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    d_in = 3 * args.obs_dim + args.action_dim
    model = ProbabilisticEnsemble(d_in, args.obs_dim, members=5, layers=5, width=200)
    cfg = PlannerConfig(horizon=30, candidates=25, particles=10, iterations=5)
    planner = MPPIPlanner(args.action_dim, cfg)
    gen = torch.Generator().manual_seed(0)
    base = ensemble_step(model, lambda s, a: torch.cat([s, a], -1), gen)

    def step(s, a):
        return torch.cat([base(s, a), s[..., :-args.obs_dim]], -1)

    def reward(s, a):
        return -(s[..., : args.obs_dim] ** 2).sum(-1)

    s0 = np.zeros(3 * args.obs_dim, np.float32)
    planner.plan(step, reward, s0)  # warm up
    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        planner.plan(step, reward, s0)
        times.append(time.perf_counter() - start)
    flops = planner_flops(cfg, d_in, args.obs_dim, layers=5, width=200)
    rate = matmul_rate()
    print(f"torch threads: {torch.get_num_threads()}")
    print(f"planner FLOPs per action: {flops / 1e9:.2f} GFLOP")
    print(f"measured fp32 matmul rate: {rate / 1e9:.1f} GFLOP/s -> floor {flops / rate * 1e3:.0f} ms per action")
    print(f"latency per action: median {1e3 * np.median(times):.0f} ms, min {1e3 * min(times):.0f} ms "
          f"(thesis: ~870 ms on a laptop GPU; target here <= 250 ms)")


if __name__ == "__main__":
    main()
