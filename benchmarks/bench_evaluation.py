"""One evaluation of the maze, every task at once against one task at a time.

    .venv/bin/python benchmarks/bench_evaluation.py --root DATA [DATA ...]
    .venv/bin/python benchmarks/bench_evaluation.py --memory gru   # FB-M on walker, no data needed

The `default` Chapter 3 FB (3 stacked seeds, untrained) on the maze's RND set: one
:class:`~thesislib.evaluation.Evaluator` call (3 rollouts per goal and seed, 1,000 steps,
every goal's environments in lock-step, one actor call per step) against
:func:`~thesislib.evaluation.rollout_returns` per goal, on one thread. Writes
``benchmarks/results/evaluation-batched-tasks-cpu.json``: both wall times and the largest
difference of a single return between the two paths.

``--memory KIND`` times the same for Chapter 4's `default` FB-M (its memory in every
network) on walker's four tasks, untrained, with a random z per task and seed: the rollouts'
cost does not depend on what the agent learnt. Writes
``benchmarks/results/evaluation-batched-tasks-fbm-<KIND>-cpu.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", nargs="+", default=[r for r in [os.environ.get("THESISLIB_EXORL_ROOT")] if r])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--out", default=None)
    ap.add_argument("--memory", default=None, choices=["gru", "transformer", "s4d", "stack"],
                    help="time Chapter 4's FB-M with this memory model on walker instead")
    ap.add_argument("--max-steps", type=int, default=None, help="shorter episodes (tests)")
    args = ap.parse_args(argv)
    if args.memory:
        return recurrent(args)
    args.out = args.out or "benchmarks/results/evaluation-batched-tasks-cpu.json"
    import torch

    from bench_learning_budget import CONFIGS, load, root_for

    from thesislib import agents
    from thesislib import evaluation as E
    from thesislib.training import domain_tasks, task_labels

    if root_for(args.root, "point_mass_maze", "rnd") is None:
        print(f"bench_evaluation: no point_mass_maze/rnd/buffer under --root {args.root!r}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    domain, data = load("maze_rnd", args.root, Path("."))
    cfg = agents.for_domain(dataclasses.replace(CONFIGS["default"], engine="eager"), domain)
    agent = agents.make("fb", data.obs_dim, data.action_dim, cfg, seeds=(0, 1, 2))
    tasks = domain_tasks(domain)
    labels = {t: task_labels(data, t, cfg.z_inference_labels) for t in tasks}
    ev = E.Evaluator(labels, agent.S, args.episodes)
    out = {}
    try:
        t = time.perf_counter()
        together = ev(agent)
        out["all_tasks_at_once_s"] = time.perf_counter() - t
        t = time.perf_counter()
        apart = {k: E.rollout_returns(agent, labels[k].infer(agent), ev._batches[k], args.episodes) for k in tasks}
        out["one_task_at_a_time_s"] = time.perf_counter() - t
    finally:
        ev.close()
    out["max_abs_return_difference"] = float(max(abs(together[k] - apart[k]).max() for k in tasks))
    out |= {"date": time.strftime("%Y-%m-%d"),
            "what": f"one maze evaluation of the default Ch3 FB (3 seeds x {args.episodes} rollouts x 4 goals, "
                    "1,000 steps), one thread, untrained agent"}
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


def recurrent(args) -> int:
    import torch

    from thesislib import agents, envs
    from thesislib import evaluation as E
    from thesislib.envs.wrappers import obs_dim
    from thesislib.presets import get_preset
    from thesislib.training import domain_tasks

    torch.set_num_threads(1)
    cfg = dataclasses.replace(get_preset("default").partial.fb, memory=args.memory, memory_route="all")
    tasks = domain_tasks("walker")
    probe = envs.make(tasks[0])
    dims = obs_dim(probe), probe.action_spec().shape[0]
    agent = agents.make("fbm" if args.memory != "stack" else "fb_stack", *dims, cfg, seeds=(0, 1, 2))
    g = torch.Generator().manual_seed(0)
    zs = {t: torch.nn.functional.normalize(torch.randn(agent.S, agent.d, generator=g), dim=-1) * agent.d ** 0.5
          for t in tasks}
    # each path on fresh environments of the same seeds: a dm_control reset draws a new start
    fresh = lambda: {t: E.EnvBatch(t, agent.S * args.episodes, seed=1000 * k) for k, t in enumerate(tasks)}  # noqa: E731
    first, second = fresh(), fresh()
    out = {}
    try:
        t0 = time.perf_counter()
        together = E.rollout_tasks(agent, zs, first, args.episodes, args.max_steps)
        out["all_tasks_at_once_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        apart = {t: E.rollout_returns(agent, zs[t], second[t], args.episodes, args.max_steps) for t in tasks}
        out["one_task_at_a_time_s"] = time.perf_counter() - t0
    finally:
        for b in [*first.values(), *second.values()]:
            b.close()
    out["max_abs_return_difference"] = float(max(abs(together[t] - apart[t]).max() for t in tasks))
    out |= {"date": time.strftime("%Y-%m-%d"), "memory": args.memory,
            "what": f"one walker evaluation of the default Ch4 FB-M ({args.memory} in F, B and the actor; 3 seeds x "
                    f"{args.episodes} rollouts x {len(tasks)} tasks, {args.max_steps or 1000} steps), one thread, "
                    "untrained agent, a random z per task and seed"}
    path = Path(args.out or f"benchmarks/results/evaluation-batched-tasks-fbm-{args.memory}-cpu.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
