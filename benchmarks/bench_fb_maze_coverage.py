"""FB on full-coverage vs exploration maze data: the control experiment of Chapter 3.

    .venv/bin/python benchmarks/bench_fb_maze_coverage.py [--methods fb vcfb] [--steps 10000]
        [--width 64] [--batch 128] [--lr 3e-4] [--rnd-root DIR] [--out benchmarks/results/fb-maze-coverage.json]

Trains each method (3 stacked seeds, the `default` Chapter 3 FB config with networks
``--width`` wide) on 100k transitions of

* ``uniform``: :func:`thesislib.data.uniform_maze.collect_uniform_maze` (1,000 episodes of
  100 uniform-random steps from uniformly random free positions: every room, position and
  action direction is in the data), written under ``--scratch``;
* ``rnd``: an RND maze collection in ExORL layout (``--rnd-root``: a download or a base
  collection's ``exorl`` folder, e.g. ``results/thesislib.data.base_collection.collect_base/<key>/exorl``),
  sub-sampled to 100k with the thesis's seed 42, when given;

and reports the predicted Q and FB loss at the end of training and the per-task mean
return at every evaluation. FB sound: bounded values and learning on ``uniform``; the
overestimation of Chapter 3: values that grow on the narrower data. A probe measured
(docs/ch03.md, "Chapter 3 probe"): FB on ``uniform`` Q 54, top-left return 639
after 10k updates; on the old RND base Q 2.2e5 and returns ~5.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch


def main(argv=None) -> None:
    from thesislib.data.uniform_maze import ALGO, collect_uniform_maze
    from thesislib.presets import get_preset
    from thesislib.results import RunStore, atomic_write_json
    from thesislib.training import TrainRun, train_run
    from thesislib.sweep import RunSpec, run_grid

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", nargs="+", default=["fb", "vcfb"])
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rnd-root", default=None, help="ExORL-layout root holding point_mass_maze/rnd/buffer")
    ap.add_argument("--scratch", default="benchmarks/results/scratch", help="where the uniform data and runs go")
    ap.add_argument("--out", default="benchmarks/results/fb-maze-coverage.json")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    scratch = Path(args.scratch)
    collect_uniform_maze(scratch / "uniform_data")
    sources = {"uniform": (ALGO, str(scratch / "uniform_data"))}
    if args.rnd_root:
        sources["rnd"] = ("rnd", str(Path(args.rnd_root).resolve()))
    w = args.width
    base = get_preset("default").conservative.fb
    fb = dataclasses.replace(base, forward_hidden=(w, w), backward_hidden=(w, w), preprocessor_hidden=(w,),
                             preprocessor_out=w, actor_hidden=(w,), batch_size=args.batch, lr=args.lr,
                             actor_lr_conservative=args.lr / 3)
    store = RunStore(scratch / "runs")
    rows = []
    for data_name, (algo, root) in sources.items():
        for method in args.methods:
            run = TrainRun(method, "point_mass_maze", algo, fb, seeds=(0, 1, 2), transitions=100_000,
                           steps=args.steps, eval_every=args.steps // 4, eval_episodes=3, root=root,
                           dataset_tag=f"bench:{data_name}")
            t = time.perf_counter()
            res = run_grid([RunSpec(train_run, run)], executor="serial", store=store, progress=False)[0]
            log = res["log"]
            mean = np.asarray(res["scores"]).mean(1)  # evaluations x tasks
            rows.append({"data": data_name, "method": method, "q_end": float(log["q"][-1]),
                         "fb_loss_end": float(log["fb_loss"][-1]), "tasks": res["tasks"],
                         "eval_steps": res["eval_steps"], "mean_return": mean.round(2).tolist(),
                         "train_seconds": res["train_seconds"], "wall_seconds": time.perf_counter() - t})
            print(f"{data_name:8s} {method:6s} Q {rows[-1]['q_end']:10.3g}  FB loss {rows[-1]['fb_loss_end']:10.3g}  "
                  f"last returns {mean[-1].round(1).tolist()}  ({res['train_seconds']:.0f} s)", flush=True)
    atomic_write_json(Path(args.out), {"config": vars(args), "rows": rows})


if __name__ == "__main__":
    main()
