"""The learning-budget study: at what budget do Chapter 3's agents first learn here?

    .venv/bin/python benchmarks/bench_learning_budget.py --root DATA [DATA ...] [--core-hours 5] [--workers 2]
        [--configs default thesis_opt] [--datasets maze_rnd maze_uniform walker_rnd] [--methods fb vcfb]

Trains FB and VC-FB (3 stacked seeds each, the compiled engine) on

* ``maze_rnd``: the maze's RND set sub-sampled to 100k transitions (``--root``: ExORL
  layout folders, a download or the package's base collections);
* ``maze_uniform``: the full-coverage maze set (:mod:`thesislib.data.uniform_maze`, written
  by this script into ``--work`` if missing), the control that lacks no action;
* ``walker_rnd``: walker's RND set sub-sampled to 100k,

at each configuration of :data:`CONFIGS`, every run given the same wall time
(``--core-hours`` split evenly; ``--workers`` runs side by side, one thread each). Every
run is evaluated every ``--eval-every`` updates with per-task scores; its curve is written
to ``--out`` (default ``benchmarks/results/learning_budget/``) after every evaluation, and
its checkpoint to ``--work``, so an interrupted study resumes where it stopped and keeps
what it has. Then it reports, per configuration, the first budget (updates) at which

* (a) FB (and every other method trained on walker) beats uniform-random and zero
  actions there (the sanity rule of the notebooks: the 95% CI of P(method > baseline)
  over seeds x tasks lies above 1/2);
* (b) a maze goal beyond the start room is reached by at least 2 of the 3 seeds
  (``REACHED``: a task score of at least 100 of 1,000);
* (c) VC-FB's and FB's scores separate on maze RND 100k (the CI of P(VC-FB > FB) excludes 1/2),

or that none does within the study, and draws ``curves.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from thesislib.presets import FBConfig, get_preset  # noqa: E402

#: the configurations compared, each at the same wall time
CONFIGS: dict[str, FBConfig] = {
    # today's `default` Chapter 3 networks and optimiser
    "default": dataclasses.replace(get_preset("default").conservative.fb, engine="compiled"),
    # `default` with the thesis's code's two hidden layers in the actor head
    # (``actor_hidden_layers: 2``; `default` has one): an architecture question of the parity
    "default_actor2": dataclasses.replace(get_preset("default").conservative.fb, engine="compiled",
                                          actor_hidden=(64, 64)),
    # `default` with the thesis's code's architecture throughout: two hidden layers in the
    # actor head and LayerNorm -> Tanh there only (plain ReLU preprocessors and B), the
    # other architecture question of the parity (``FBModelConfig.input_norm``)
    "reference_arch": dataclasses.replace(get_preset("default").conservative.fb, engine="compiled",
                                          actor_hidden=(64, 64), input_norm="reference"),
    # the thesis's optimiser settings (Appendix C) at widths this CPU affords
    "thesis_opt": FBConfig(engine="compiled", forward_hidden=(256, 256), backward_hidden=(256, 256, 256),
                           preprocessor_hidden=(256,), preprocessor_out=256, actor_hidden=(256,),
                           batch_size=512, lr=1e-4, d=50, d_maze=100, eval_episodes=3),
    # for the tests: the same code path in seconds
    "tiny": FBConfig(engine="eager", d=8, d_maze=8, forward_hidden=(32, 32), backward_hidden=(32, 32),
                     preprocessor_hidden=(32,), preprocessor_out=32, actor_hidden=(32,), batch_size=64),
}
DATASETS = {"maze_rnd": ("point_mass_maze", "rnd", 100_000), "maze_uniform": ("point_mass_maze", "uniform", None),
            "walker_rnd": ("walker", "rnd", 100_000)}
#: a maze task score that counts as reaching the goal (of 1,000)
REACHED = 100.0
FAR_GOALS = ("point_mass_maze_reach_top_right", "point_mass_maze_reach_bottom_left",
             "point_mass_maze_reach_bottom_right")


def root_for(roots, domain: str, algo: str) -> str | None:
    """The first of ``roots`` (ExORL-layout folders) holding ``<domain>/<algo>/buffer``."""
    for r in roots or ():
        if Path(r, domain, algo, "buffer").is_dir():
            return str(r)
    return None


def load(dataset: str, roots, work: Path, uniform_episodes: int = 1_000):
    from thesislib.data import exorl

    domain, algo, n = DATASETS[dataset]
    root = root_for(roots, domain, algo)
    if algo == "uniform":
        from thesislib.data.uniform_maze import collect_uniform_maze

        root = str(work / "data")
        collect_uniform_maze(root, episodes=uniform_episodes, steps=100)
    data = exorl.load(domain, algo, root=root)
    return domain, data.subsample(n, seed=42) if n is not None and n < len(data) else data


def one_run(job: dict) -> dict:
    """A worker: one (config, dataset, method) curve, resumed from its checkpoint."""
    import torch

    from curves import train_curve

    torch.set_num_threads(1)
    cfg = CONFIGS[job["config"]]
    domain, data = load(job["dataset"], job["root"], Path(job["work"]), job.get("uniform_episodes", 1_000))
    out = Path(job["out"]) / f"{job['name']}.json"

    def write(curve: dict) -> None:
        record = {**{k: job[k] for k in ("config", "dataset", "method")}, "budget_s": job["budget_s"],
                  "transitions": len(data), "date": time.strftime("%Y-%m-%d"), **curve}
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(record) + "\n")
        tmp.replace(out)

    curve = train_curve(job["method"], domain, data, cfg, seeds=job["seeds"], budget_s=job["budget_s"],
                        eval_every=job["eval_every"], eval_episodes=cfg.eval_episodes,
                        max_updates=job.get("max_updates"), max_episode_steps=job.get("max_episode_steps"),
                        checkpoint=Path(job["work"]) / "checkpoints" / f"{job['name']}.pt", on_eval=write,
                        label=job["name"])
    write(curve)
    return curve


def sanity(domain: str, seeds: int, episodes: int, evaluations: int, max_episode_steps: int | None) -> dict:
    """Uniform-random and zero-action task scores (seeds x tasks), as the notebooks' sanity check."""
    from thesislib.experiments.ch03_runs import SanityRun, sanity_run

    return {p: np.asarray(sanity_run(SanityRun(domain, p, tuple(range(seeds)), episodes, max_episode_steps,
                                               evaluations=evaluations), None)["scores"])
            for p in ("random", "zero")}


def beats(x: np.ndarray, y: np.ndarray) -> tuple[bool, tuple[float, float, float]]:
    from thesislib import stats

    poi = stats.poi_interval(np.asarray(x, float), np.asarray(y, float), rng=0)
    return bool(poi[1] > 0.5), tuple(float(v) for v in poi)


def findings(curves: dict[tuple[str, str, str], dict], baselines: dict | None) -> dict:
    """The first budget of (a), (b) and (c) per configuration, with the evidence."""
    out = {}
    for config in sorted({c for c, _, _ in curves}):
        f = {}
        walker = [] if baselines is None else [(m, c) for (cf, ds, m), c in sorted(curves.items())
                                                if (cf, ds) == (config, "walker_rnd")]
        for m, c in walker:
            first, evidence = None, []
            for step, s in zip(c["eval_steps"], np.asarray(c["scores"])):
                pois = {p: beats(s, baselines[p]) for p in ("random", "zero")}
                evidence.append([step, *pois["random"][1], *pois["zero"][1]])
                if first is None and all(ok for ok, _ in pois.values()):
                    first = step
            # FB's key keeps the name the study's first summary used
            f["a_fb_beats_sanity_on_walker" if m == "fb" else f"a_beats_sanity_on_walker.{m}"] = first
            f[f"a_evidence_step_P_random_P_zero.{m}"] = evidence
        for ds in ("maze_rnd", "maze_uniform"):
            for m in ("fb", "vcfb"):
                c = curves.get((config, ds, m))
                if not c:
                    continue
                first = None
                for step, s in zip(c["eval_steps"], np.asarray(c["scores"])):
                    far = [c["tasks"].index(t) for t in FAR_GOALS]
                    if ((s[:, far] >= REACHED).sum(0) >= 2).any():
                        first = step
                        break
                f[f"b_far_goal_by_2_of_3_seeds.{ds}.{m}"] = first
        fb, vc = curves.get((config, "maze_rnd", "fb")), curves.get((config, "maze_rnd", "vcfb"))
        if fb and vc:
            first, evidence = None, []
            for k, step in enumerate(fb["eval_steps"]):
                if k >= len(vc["eval_steps"]) or vc["eval_steps"][k] != step:
                    break
                x, y = np.asarray(vc["scores"])[k], np.asarray(fb["scores"])[k]
                _, poi = beats(x, y)
                evidence.append([step, *poi])
                if first is None and (poi[1] > 0.5 or poi[2] < 0.5):
                    first = step
            f["c_vcfb_fb_separate_on_maze_rnd"] = first
            f["c_evidence_step_P_low_high"] = evidence
        f["updates_reached"] = {f"{d}.{m}": c["updates"] for (cf, d, m), c in curves.items() if cf == config}
        out[config] = f
    return out


def plot(curves: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    configs = sorted({c for c, _, _ in curves})
    datasets = [d for d in DATASETS if any(k[1] == d for k in curves)]
    fig, axes = plt.subplots(len(configs), len(datasets), figsize=(4 * len(datasets), 3 * len(configs)),
                             squeeze=False)
    for i, cf in enumerate(configs):
        for j, ds in enumerate(datasets):
            ax = axes[i][j]
            for m in sorted({k[2] for k in curves if k[:2] == (cf, ds)}):
                c = curves.get((cf, ds, m))
                if not c or not c["scores"]:
                    continue
                s = np.asarray(c["scores"])  # evals x seeds x tasks
                ax.plot(c["eval_steps"], s.mean((1, 2)), marker="o", label=f"{m} (mean of tasks)")
                if ds.startswith("maze"):
                    far = [c["tasks"].index(t) for t in FAR_GOALS]
                    ax.plot(c["eval_steps"], s[:, :, far].mean((1, 2)), ls="--", label=f"{m} far goals")
            ax.set_title(f"{cf}: {ds}", fontsize=9)
            ax.set_xlabel("updates")
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", nargs="+", default=[r for r in [os.environ.get("THESISLIB_EXORL_ROOT")] if r],
                    help="ExORL-layout folders holding point_mass_maze/rnd and walker/rnd (the package's base "
                         "collections are one folder each: results/collect_base/*/exorl)")
    ap.add_argument("--configs", nargs="+", default=["default", "thesis_opt"], choices=list(CONFIGS))
    ap.add_argument("--datasets", nargs="+", default=list(DATASETS), choices=list(DATASETS))
    ap.add_argument("--methods", nargs="+", default=["fb", "vcfb"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--core-hours", type=float, default=5.0, help="the whole study's budget")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--eval-every", type=int, default=10_000)
    ap.add_argument("--max-updates", type=int, default=None)
    ap.add_argument("--max-episode-steps", type=int, default=None, help="shorter evaluation episodes (tests)")
    ap.add_argument("--uniform-episodes", type=int, default=1_000,
                    help="episodes of 100 steps of the full-coverage set")
    ap.add_argument("--out", default="benchmarks/results/learning_budget")
    ap.add_argument("--work", default="results/learning_budget", help="checkpoints and generated data")
    args = ap.parse_args(argv)
    needs_root = [d for d in args.datasets if DATASETS[d][1] != "uniform"]
    for d in needs_root:
        domain, algo, _ = DATASETS[d]
        if root_for(args.root, domain, algo) is None:
            print(f"bench_learning_budget: {d} needs {domain}/{algo}/buffer under --root {args.root!r} "
                  "(a download or the package's base collection; or drop it with --datasets)", file=sys.stderr)
            return 2
    out, work = Path(args.out), Path(args.work)
    out.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    jobs = [dict(config=c, dataset=d, method=m, name=f"{c}-{d}-{m}", root=args.root, work=str(work), out=str(out),
                 seeds=args.seeds, eval_every=args.eval_every, max_updates=args.max_updates,
                 max_episode_steps=args.max_episode_steps, uniform_episodes=args.uniform_episodes)
            for c in args.configs for d in args.datasets for m in args.methods]
    budget_s = args.core_hours * 3600 / len(jobs)  # each run one core for this long
    for j in jobs:
        j["budget_s"] = budget_s
    print(f"{len(jobs)} runs, {budget_s:.0f} s of one core each, {args.workers} at a time", flush=True)
    if args.workers > 1:
        import multiprocessing as mp

        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
            results = list(pool.map(one_run, jobs))
    else:
        results = [one_run(j) for j in jobs]
    curves = {(j["config"], j["dataset"], j["method"]): r for j, r in zip(jobs, results)}
    baselines = None
    if "walker_rnd" in args.datasets:
        cfg = CONFIGS[args.configs[0]]
        n_evals = max(len(c["eval_steps"]) for c in curves.values())
        baselines = sanity("walker", args.seeds, cfg.eval_episodes, n_evals, args.max_episode_steps)
    summary = {"date": time.strftime("%Y-%m-%d"), "core_hours": args.core_hours, "budget_s_per_run": budget_s,
               "workers": args.workers, "reached_threshold": REACHED,
               "configs": {c: dataclasses.asdict(CONFIGS[c]) for c in args.configs},
               "findings": findings(curves, baselines)}
    if baselines is not None:  # the sanity baselines' task means (of seeds x evaluations x episodes)
        summary["walker_baselines_task_means"] = {p: np.asarray(v).mean(0).tolist() for p, v in baselines.items()}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    plot(curves, out / "curves.png")
    print(json.dumps(summary["findings"], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
