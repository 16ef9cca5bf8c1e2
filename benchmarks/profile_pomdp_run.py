"""Where one Chapter 4 run's wall time goes: the updates, the batches, the reward labels
and the evaluation rollouts of :func:`thesislib.experiments.ch04_runs.pomdp_run`.

    .venv/bin/python benchmarks/profile_pomdp_run.py --method fbm --memory gru \
        [--steps 1000] [--eval-every 1000] [--seeds 0 1 2] [--root EXORL_ROOT] \
        [--out benchmarks/results/profile-pomdp-fbm-gru-cpu.json]

The run is the `default` preset's Chapter 4 run of that method (its networks, batch,
context lengths, labels and evaluation episodes; the memory study's view, flickering,
read by every network), trained for ``--steps`` updates with an evaluation every
``--eval-every``. Without ``--root`` the walker data are ``--episodes`` episodes of
uniform-random actions collected into a temporary folder by the package's own collector
(the time split depends on the data's size only through the labels' relabelling, which
samples the same number of rows from any set). The parts are timed by wrapping the
functions the run calls; the first update, which compiles the step, is reported apart.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def timer(store: dict, name: str, fn):
    def timed(*args, **kwargs):
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        store[name].append(time.perf_counter() - t)
        return out

    return timed


def random_walker(root: Path, episodes: int) -> str:
    from thesislib.data.collect import collect

    if not (root / "walker" / "random" / "buffer").is_dir():
        collect("walker_walk", episodes, root, agent="random", seed=0, progress=False)
    return "random"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--method", default="fbm", choices=["fbm", "fb", "fb_stack", "hilp"])
    ap.add_argument("--memory", default="gru", choices=["gru", "transformer", "s4d"])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--eval-every", type=int, default=1000)
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="default: the preset's")
    ap.add_argument("--root", default=None, help="an ExORL-layout root holding walker/<algo>/buffer")
    ap.add_argument("--algo", default="rnd", help="the dataset under --root")
    ap.add_argument("--episodes", type=int, default=20, help="random walker episodes when --root is not given")
    ap.add_argument("--engine", default=None, choices=["compiled", "eager"], help="default: the preset's")
    ap.add_argument("--max-episode-steps", type=int, default=None, help="default: the preset's (full episodes)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if args.steps <= 0 or args.eval_every <= 0:
        raise SystemExit("--steps and --eval-every must be positive")
    torch.set_num_threads(args.threads)

    from thesislib import agents, evaluation, training
    from thesislib.data import batches as batches_mod
    from thesislib.data import pomdp
    from thesislib.experiments import ch04, ch04_runs
    from thesislib.presets import get_preset
    from thesislib.results import RunContext

    preset = get_preset("default")
    pc, cfg = preset.partial, ch04.fb_config(preset)
    if args.method == "fbm":
        cfg = dataclasses.replace(cfg, **ch04.memory_changes(cfg, args.memory, pc.memory_state_size,
                                                             pc.memory_gru_state_size))
    if args.engine:
        cfg = dataclasses.replace(cfg, engine=args.engine)
    if args.root is None:
        root = Path(tempfile.mkdtemp(prefix="profile-walker-"))
        algo = random_walker(root, args.episodes)
    else:
        root, algo = Path(args.root), args.algo
    seeds = tuple(args.seeds) if args.seeds else tuple(preset.seeds)
    run = ch04_runs.POMDPRun(method=args.method, domain="walker", parts=(ch04_runs.DataPart(algo, str(root), algo),),
                             config=cfg, observation=pc.memory_observation, route="all", seeds=seeds,
                             tasks=training.domain_tasks("walker"), steps=args.steps, eval_every=args.eval_every,
                             eval_episodes=cfg.eval_episodes, labels=cfg.z_inference_labels,
                             max_episode_steps=args.max_episode_steps or pc.max_episode_steps, noise_std=pc.noise_std,
                             flicker_prob=pc.flicker_prob)

    T: dict[str, list[float]] = collections.defaultdict(list)
    patches = [(training, "task_labels", "reward labels"), (evaluation.Evaluator, "__call__", "evaluation rollouts"),
               (batches_mod.TensorBatches, "sample", "batches"), (batches_mod.NumpyBatches, "sample", "batches"),
               (ch04_runs, "load_parts", "loading the data"), (pomdp, "views", "the partial views"),
               (agents, "make", "building the agent"), (evaluation.Evaluator, "__init__", "building the environments"),
               (evaluation.Evaluator, "close", "building the environments")]
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]
    for (owner, name, fn), (_, _, label) in zip(saved, patches):
        setattr(owner, name, timer(T, label, fn))
    train = training.train

    def timed_train(agent, data, **kw):
        for attr in ("update_tensors", "update"):
            if hasattr(agent, attr):
                setattr(agent, attr, timer(T, "updates", getattr(agent, attr)))
                break
        T["engine"] = [getattr(agent, "engine", "eager")]
        return train(agent, data, **kw)

    training.train = timed_train
    with tempfile.TemporaryDirectory() as d:
        ctx = RunContext(dir=Path(d), name="profile", key="profile")
        t = time.perf_counter()
        try:
            out = ch04_runs.pomdp_run(run, ctx)
        finally:
            training.train = train
            for owner, name, fn in saved:
                setattr(owner, name, fn)
        total = time.perf_counter() - t

    engine = T.pop("engine")[0]
    updates = np.array(T["updates"])
    first = float(updates[0])
    parts = {k: float(np.sum(v)) for k, v in T.items()}
    parts["updates"] -= first
    parts["first update (compiles)"] = first
    parts["other"] = total - sum(parts.values())
    row = dict(method=args.method, memory=args.memory if args.method == "fbm" else None, seeds=list(seeds),
               engine=engine, steps=args.steps, eval_every=args.eval_every, evaluations=len(T["evaluation rollouts"]),
               max_episode_steps=run.max_episode_steps,
               batch=cfg.batch_size, transitions=out["transitions"], total_s=total,
               seconds=parts, share={k: v / total for k, v in parts.items()},
               share_without_compile={k: v / (total - first) for k, v in parts.items() if k != "first update (compiles)"},
               update_ms_median=float(np.median(updates[1:]) * 1e3) if len(updates) > 1 else None,
               evaluation_s_each=float(np.mean(T["evaluation rollouts"])),
               labels_s_each=float(np.mean(T["reward labels"])))
    for k, v in parts.items():
        print(f"{k:26s} {v:8.1f} s  {100 * v / total:5.1f}%", flush=True)
    median = "" if row["update_ms_median"] is None else f"; median update {row['update_ms_median']:.1f} ms"
    print(f"total {total:.1f} s{median} ({engine})")
    if args.out:
        out_path = Path(args.out)
        old = json.loads(out_path.read_text()) if out_path.exists() else {}
        rows = [r for r in old.get("runs", []) if (r["method"], r.get("memory"), r["seeds"]) !=
                (row["method"], row["memory"], row["seeds"])] + [row]
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(json.dumps(dict(device=platform.machine(), threads=args.threads, torch=torch.__version__,
                                            load_average_1min=os.getloadavg()[0], runs=rows), indent=1) + "\n")
        print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
