"""PEARL planning latency at the thesis's planner sizes (Chapter 5, "Performance").

    .venv/bin/python benchmarks/bench_pearl_latency.py [--obs-dim 40] [--action-dim 12] [--repeats 10]
    .venv/bin/python benchmarks/bench_pearl_latency.py --engines [--threads 1] [--out FILE]
    .venv/bin/python benchmarks/bench_pearl_latency.py --particles 10 5 [--threads 1] [--out FILE]

25 candidates x 10 particles x 5 MPPI iterations over a 300-minute horizon (30 steps of
10 minutes) through a 5-member ensemble of 200-wide tanh networks (5 layers), inputs the
current and 2 previous observations plus the action. Reports the FLOPs of one planning
step, the latency per action, and the floor that this machine's matmul rate implies.

``--engines`` times the agent itself instead: :meth:`PEARL.act` after commissioning, on
the eager and the compiled planning engine (``PEARLConfig.engine``) in one process at the
Mixed-Use building's sizes (34 observations, 12 actions), with the thesis's planner and
ensemble, and writes ``benchmarks/results/pearl-latency-cpu.json``: each engine's median
and minimum latency per action, the compiled engine's first-action time (compilation),
and the largest difference between the two engines' planned returns on the same
candidates and noise.

``--particles M [M ...]`` times :meth:`PEARL.act` on the compiled engine at each number
of trajectory-sampling particles (Appendix C: 10; `default`: 5, one per ensemble member),
everything else as ``--engines``, and writes ``benchmarks/results/pearl-particles-cpu.json``.

``--year`` adds the wall time of a full-year PEARL run, *estimated* from measured parts
(a year of 52,560 steps is ~13 h here, too long to run as a benchmark): the planning
latency per step, plus PEARL's model updates — one per commissioning step (18 steps)
and one per simulated day on all data so far (25 epochs of minibatch 32), timed at
several dataset sizes and interpolated linearly in the number of transitions.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from thesislib.agents.pearl import (PEARL, MPPIPlanner, PEARLConfig, PlannerConfig, ProbabilisticEnsemble,
                                    ensemble_step, fit_ensemble, planner_flops)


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
    ap.add_argument("--year", action="store_true", help="estimate a full-year run's wall time")
    ap.add_argument("--engines", action="store_true", help="time PEARL.act on the eager and compiled engines")
    ap.add_argument("--threads", type=int, default=1, help="torch threads for --engines (a Chapter 5 worker: 1)")
    ap.add_argument("--particles", type=int, nargs="+", help="time the compiled agent at these particle counts")
    ap.add_argument("--out", default=None, help="JSON to write (default: benchmarks/results/pearl-latency-cpu.json, "
                                                "or pearl-particles-cpu.json with --particles)")
    args = ap.parse_args()
    if args.out is None:
        args.out = f"benchmarks/results/pearl-{'particles' if args.particles else 'latency'}-cpu.json"
    if args.particles:
        particles(args)
        return
    if args.engines:
        engines(args)
        return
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
    if args.year:
        year_estimate(model, d_in, args.obs_dim, float(np.median(times)))


def _commissioned(engine: str, obs_dim: int, action_dim: int, particles: int = 10) -> PEARL:
    """A PEARL agent at the thesis's sizes (``particles`` aside), fitted on a commissioning
    period of random transitions of a stable linear system, past commissioning (it plans
    for return)."""
    cfg = PEARLConfig(engine=engine, particles=particles)
    agent = PEARL(obs_dim, action_dim, lambda s, a: -(s ** 2).sum(-1) - 0.1 * (a ** 2).sum(-1), cfg, seed=0)
    rng = np.random.default_rng(0)
    A = rng.uniform(-1, 1, (action_dim, obs_dim)).astype(np.float32) * 0.2
    s = np.zeros(obs_dim, np.float32)
    for t in range(agent.commissioning_steps):
        a = rng.uniform(-1, 1, action_dim).astype(np.float32)
        s2 = np.clip(0.8 * s + a @ A, -1, 1).astype(np.float32)
        agent.observe(s, a, s2, refit=t == agent.commissioning_steps - 1)
        s = s2
    return agent


def engines(args) -> None:
    obs_dim, action_dim, s = _mixed_use(args)
    rows, agents = {}, {}
    for engine in ("eager", "compiled"):
        agent = agents[engine] = _commissioned(engine, obs_dim, action_dim)
        rows[engine] = _latency(agent, s, args.repeats)
        print(engine, {k: round(v, 3) for k, v in rows[engine].items()}, flush=True)
    cfg = agents["eager"].planner.cfg
    U = torch.rand(cfg.candidates, cfg.horizon, action_dim, generator=torch.Generator().manual_seed(1)) * 2 - 1
    s0 = torch.as_tensor(agents["eager"].state(s))
    G = {}
    with torch.no_grad():
        for engine, agent in agents.items():
            G[engine] = agent.planner.rollout(agent._step_fn(torch.Generator().manual_seed(2)),
                                              agent._planning_reward, s0, U)
    flops = planner_flops(cfg, agents["eager"].model.d_in, obs_dim, layers=5, width=200)
    rate = matmul_rate()
    result = {**_header(args, obs_dim, action_dim),
              "planner": {"horizon": cfg.horizon, "candidates": cfg.candidates, "particles": cfg.particles,
                          "iterations": cfg.iterations},
              "gflop_per_action": flops / 1e9, "matmul_gflops": rate / 1e9, "floor_s": flops / rate,
              "engines": rows, "speedup_median": rows["eager"]["median_s"] / rows["compiled"]["median_s"],
              "max_return_difference": float((G["eager"] - G["compiled"]).abs().max()),
              "max_return_magnitude": float(G["eager"].abs().max())}
    print(f"compiled is {result['speedup_median']:.2f}x eager; floor {result['floor_s'] * 1e3:.0f} ms per action; "
          f"returns differ by at most {result['max_return_difference']:.2e} "
          f"(of {result['max_return_magnitude']:.2e})")
    _write(result, args.out)


def _mixed_use(args) -> tuple[int, int, np.ndarray]:
    """Mixed-Use's observation and action sizes and a state to plan from, on ``args.threads``."""
    torch.set_num_threads(args.threads)
    obs_dim, action_dim = 34, 12
    return obs_dim, action_dim, np.full(obs_dim, 0.1, np.float32)


def _header(args, obs_dim: int, action_dim: int) -> dict:
    return {"device": platform.processor() or platform.machine(), "threads": args.threads,
            "torch": torch.__version__, "obs_dim": obs_dim, "action_dim": action_dim}


def _write(result: dict, out: str) -> None:
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")


def _latency(agent: PEARL, s: np.ndarray, repeats: int) -> dict:
    start = time.perf_counter()
    agent.act(s)
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        agent.act(s)
        times.append(time.perf_counter() - start)
    return {"first_action_s": first, "median_s": float(np.median(times)), "min_s": float(min(times))}


def particles(args) -> None:
    obs_dim, action_dim, s = _mixed_use(args)
    rows = {}
    for M in args.particles:
        agent = _commissioned("compiled", obs_dim, action_dim, particles=M)
        row = _latency(agent, s, args.repeats)
        cfg = agent.planner.cfg
        row["gflop_per_action"] = planner_flops(cfg, agent.model.d_in, obs_dim, layers=5, width=200) / 1e9
        rows[str(M)] = row
        print(f"{M} particles: {row['median_s'] * 1e3:.0f} ms median, {row['min_s'] * 1e3:.0f} ms min per action "
              f"({row['gflop_per_action']:.2f} GFLOP)", flush=True)
    _write({**_header(args, obs_dim, action_dim), "engine": "compiled", "repeats": args.repeats,
            "matmul_gflops": matmul_rate() / 1e9, "particles": rows}, args.out)


def year_estimate(model, d_in: int, obs_dim: int, plan_s: float, days: int = 365) -> None:
    rng = np.random.default_rng(0)
    sizes, per_epoch = [1_000, 4_000, 16_000], []
    warm = rng.standard_normal((256, d_in)).astype(np.float32)
    fit_ensemble(model, warm, warm[:, :obs_dim], epochs=1, batch_size=32, rng=rng)  # first-call overheads
    for n in sizes:
        x, y = rng.standard_normal((n, d_in)).astype(np.float32), rng.standard_normal((n, obs_dim)).astype(np.float32)
        start = time.perf_counter()
        fit_ensemble(model, x, y, epochs=1, batch_size=32, rng=rng)
        per_epoch.append(time.perf_counter() - start)
        print(f"one epoch on {n:,} transitions: {per_epoch[-1]:.2f} s")
    slope, intercept = np.polyfit(sizes, per_epoch, 1)
    steps_per_day = 144
    fits = sum(25 * (intercept + slope * n) for n in range(1, 19))  # commissioning: a refit per step
    fits += sum(25 * (intercept + slope * d * steps_per_day) for d in range(1, days + 1))
    planning = plan_s * days * steps_per_day
    print(f"full-year PEARL run (estimate): planning {planning / 3600:.1f} h + model updates {fits / 3600:.1f} h "
          f"= {(planning + fits) / 3600:.1f} h, plus EnergyPlus (~1-3 min a year)")


if __name__ == "__main__":
    main()
