"""One evaluation of the maze, every task at once against one task at a time.

    .venv/bin/python benchmarks/bench_evaluation.py --root DATA [DATA ...]

The `default` Chapter 3 FB (3 stacked seeds, untrained) on the maze's RND set: one
:class:`~thesislib.evaluation.Evaluator` call (3 rollouts per goal and seed, 1,000 steps,
every goal's environments in lock-step, one actor call per step) against
:func:`~thesislib.evaluation.rollout_returns` per goal, on one thread. Writes
``benchmarks/results/evaluation-batched-tasks-cpu.json``: both wall times and the largest
difference of a single return between the two paths.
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
    ap.add_argument("--out", default="benchmarks/results/evaluation-batched-tasks-cpu.json")
    args = ap.parse_args(argv)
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


if __name__ == "__main__":
    raise SystemExit(main())
