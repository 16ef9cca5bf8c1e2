"""Parity with the thesis's own code: its FB and VC-FB beside the package's, same data,
sizes, seeds and evaluation.

    THESISLIB_REFERENCE_ZSRL=/path/to/zero-shot-rl .venv/bin/python benchmarks/bench_reference_parity.py \\
        --root DATA [DATA ...] [--updates 32000] [--eval-every 8000] [--methods fb vcfb] [--config default]

``THESISLIB_REFERENCE_ZSRL`` is a work tree of ``enjeeneer/zero-shot-rl`` (e.g. ``git
archive`` of a mirror, unpacked). Its agents (``agents/fb/agent.py::FB``,
``agents/cfb/agent.py::CFB``) are imported from there and run unmodified; none of its code
is copied here. Its logging imports (``wandb``, ``loguru``) are given empty modules when they
are not installed: the agents never call them.

Both sides train on the maze RND set sub-sampled to 100k (seed 42, the package's
``--root``: a download or the base collection), one run per seed (the reference trains a
seed at a time, the package stacks them), for ``--updates`` updates at the sizes of
``--config`` (``bench_learning_budget.CONFIGS``), and are scored every ``--eval-every``
updates by the package's :class:`~thesislib.evaluation.Evaluator` (the same environments,
goals and rollouts): the reference agents through :class:`ReferenceAgents`, which calls their
own encoder, actor and ``infer_z``. Written to ``--out`` (default
``benchmarks/results/reference_parity/``): each side's curve (evals x seeds x tasks), its
time per update, and per evaluation whether the package's seed-mean task scores lie within
the reference's seed spread.

Without ``THESISLIB_REFERENCE_ZSRL`` it says what it needs and exits 2; CI never needs it.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
import time
import types
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

ENV = "THESISLIB_REFERENCE_ZSRL"
DOMAIN = "point_mass_maze"


def need_reference() -> Path | None:
    path = os.environ.get(ENV)
    if not path:
        print(f"bench_reference_parity: set {ENV} to a work tree of enjeeneer/zero-shot-rl (the thesis's "
              "code), e.g. the search tool's `fetch` then `git archive HEAD | tar -x -C DIR`", file=sys.stderr)
        return None
    if not Path(path, "agents", "fb", "agent.py").is_file():
        print(f"bench_reference_parity: {ENV}={path!r} holds no agents/fb/agent.py: not a zero-shot-rl work tree",
              file=sys.stderr)
        return None
    return Path(path)


def import_reference(path: Path):
    """``(FB, CFB)`` classes of the reference, imported from ``path`` as they are."""
    for name in ("wandb", "loguru"):  # logging only: the agents never call them
        try:
            importlib.import_module(name)
        except ImportError:
            stub = types.ModuleType(name)
            stub.logger = types.SimpleNamespace(info=print, warning=print, debug=print)
            sys.modules[name] = stub
    sys.path.insert(0, str(path))
    fb = importlib.import_module("agents.fb.agent")
    cfb = importlib.import_module("agents.cfb.agent")
    return fb.FB, cfb.CFB


def reference_kwargs(cfg, obs_dim: int, action_dim: int, method: str) -> dict:
    """The reference constructor's arguments at the package config's sizes (one hidden
    width per network, as the reference takes them)."""
    import torch

    kw = dict(observation_length=obs_dim, action_length=action_dim,
              preprocessor_hidden_dimension=cfg.preprocessor_hidden[0],
              preprocessor_output_dimension=cfg.preprocessor_out,
              preprocessor_hidden_layers=len(cfg.preprocessor_hidden), preprocessor_activation="relu",
              z_dimension=cfg.d, forward_hidden_dimension=cfg.forward_hidden[0],
              forward_hidden_layers=len(cfg.forward_hidden), forward_number_of_features=2,
              backward_hidden_dimension=cfg.backward_hidden[0], backward_hidden_layers=len(cfg.backward_hidden),
              actor_hidden_dimension=cfg.actor_hidden[0], actor_hidden_layers=len(cfg.actor_hidden),
              forward_activation="relu", backward_activation="relu", actor_activation="relu",
              actor_learning_rate=cfg.lr if method == "fb" else cfg.actor_lr_conservative,
              critic_learning_rate=cfg.lr, learning_rate_coefficient=1.0,
              orthonormalisation_coefficient=cfg.orthonormality_coef, discount=cfg.discount,
              batch_size=cfg.batch_size, z_mix_ratio=cfg.z_mix_ratio, gaussian_actor=False,
              std_dev_clip=cfg.policy_noise_clip, std_dev_schedule=str(cfg.policy_noise_std), tau=cfg.polyak,
              device=torch.device("cpu"))
    if method == "fb":
        return kw | {"name": "fb"}
    # Appendix G's scheme: 6N samples, half of them uniform (ood_action_weight 0.5)
    return kw | dict(total_action_samples=6 * cfg.ood_action_samples, ood_action_weight=0.5, alpha=0.01,
                     target_conservative_penalty=cfg.conservative_budget, vcfb=True, mcfb=False, lagrange=True)


class ReferenceAgents:
    """Seeds of reference agents behind the interface the package's Evaluator calls:
    ``S``, ``device``, ``act(obs S x n x o, z S x d)``, ``infer_task_from_goal``,
    ``infer_task`` (each seed's own ``encoder``, ``actor`` and ``infer_z``)."""

    recurrent = False

    def __init__(self, agents, d: int):
        import torch

        self.agents, self.S, self.d, self.device = list(agents), len(agents), int(d), torch.device("cpu")

    def act(self, obs, task, eval: bool = True):
        import torch

        out = []
        with torch.no_grad():
            for i, a in enumerate(self.agents):
                o = torch.as_tensor(obs[i], dtype=torch.float32)
                z = torch.as_tensor(task, dtype=torch.float32)[i].expand(o.shape[0], -1)
                action, _ = a.actor(a.encoder(o), z, float(a.std_dev_schedule), sample=False)
                out.append(action)
        return torch.stack(out)

    def infer_task_from_goal(self, goal):
        import torch

        g = torch.as_tensor(np.asarray(goal, np.float32)).reshape(1, -1)
        return torch.as_tensor(np.stack([np.asarray(a.infer_z(g)).reshape(-1) for a in self.agents]))

    def infer_task(self, obs, rewards):
        import torch

        o = torch.as_tensor(np.asarray(obs, np.float32))
        r = torch.as_tensor(np.asarray(rewards, np.float32)).reshape(-1, 1)
        return torch.as_tensor(np.stack([np.asarray(a.infer_z(o, r)).reshape(-1) for a in self.agents]))


def reference_batch(data, rng: np.random.Generator, batch_size: int, gamma: float):
    """A reference ``Batch`` of the package's dataset (its discounts carry γ, as its buffer's)."""
    import torch

    from agents.base import Batch

    b = data.sample(batch_size, rng)
    t = lambda x: torch.as_tensor(np.asarray(x, np.float32))  # noqa: E731
    n = len(b.obs)
    return Batch(observations=t(b.obs), next_observations=t(b.next_obs), actions=t(b.action),
                 discounts=t(gamma * np.asarray(b.discount)).reshape(n, 1), rewards=torch.zeros(n, 1),
                 not_dones=torch.ones(n, 1))


def reference_curve(cls, method: str, data, cfg, *, seeds: int, updates: int, eval_every: int, episodes: int,
                    max_episode_steps: int | None = None) -> dict:
    """Train one reference agent per seed (``torch.manual_seed(seed)``) on the same per-seed
    batch streams as the package's (``training._batch_rngs``) and score them together."""
    import torch

    from thesislib.evaluation import Evaluator, scores_array
    from thesislib.training import _batch_rngs, domain_tasks, task_labels

    torch.set_num_threads(1)
    agents = []
    for s in range(seeds):
        torch.manual_seed(s)
        np.random.seed(s)
        agents.append(cls(**reference_kwargs(cfg, data.obs_dim, data.action_dim, method)))
    rngs = _batch_rngs(range(seeds))
    tasks = domain_tasks(DOMAIN)
    evaluator = Evaluator({t: task_labels(data, t, cfg.z_inference_labels) for t in tasks}, seeds, episodes,
                          max_steps=max_episode_steps)
    curve = {"side": "reference", "method": method, "tasks": list(tasks), "eval_steps": [], "returns": [],
             "train_s": 0.0}
    view = ReferenceAgents(agents, cfg.d)
    try:
        for step in range(1, updates + 1):
            t0 = time.perf_counter()
            for a, rng in zip(agents, rngs):
                a.update(reference_batch(data, rng, cfg.batch_size, cfg.discount), step)
            curve["train_s"] += time.perf_counter() - t0
            if step % eval_every == 0 or step == updates:
                curve["eval_steps"].append(step)
                curve["returns"].append({k: np.asarray(v).tolist() for k, v in evaluator(view).items()})
                print(f"  reference {method} {step:>7} updates "
                      + " ".join(f"{s:.0f}" for s in scores_array(curve["returns"], tasks)[-1].mean(0)), flush=True)
    finally:
        evaluator.close()
    curve["scores"] = scores_array(curve["returns"], tasks).tolist()
    curve["ms_per_update"] = curve["train_s"] / updates * 1e3  # all seeds, one after another
    return curve


def package_curve(method: str, data, cfg, *, seeds: int, updates: int, eval_every: int, episodes: int,
                  max_episode_steps: int | None = None) -> dict:
    import torch

    from curves import train_curve

    torch.set_num_threads(1)
    c = train_curve(method, DOMAIN, data, cfg, seeds=seeds, budget_s=math.inf, eval_every=eval_every,
                    eval_episodes=episodes, max_updates=updates, max_episode_steps=max_episode_steps,
                    label=f"package {method}")
    return {"side": "package", "method": method, "tasks": c["tasks"], "eval_steps": c["eval_steps"],
            "scores": c["scores"], "ms_per_update": c["ms_per_update"], "engine": c.get("engine")}


def within_spread(package: dict, reference: dict, tol: float = 0.5) -> list[dict]:
    """Per evaluation both sides share: is each task's package seed-mean inside the
    reference's [min, max] over seeds (widened by ``tol`` of 1,000, so that returns of
    1e-28 and 0 count as equal)?"""
    out = []
    ref_at = dict(zip(reference["eval_steps"], np.asarray(reference["scores"])))
    for step, p in zip(package["eval_steps"], np.asarray(package["scores"])):
        if step not in ref_at:
            continue
        r = ref_at[step]
        mean = p.mean(0)
        inside = (mean >= r.min(0) - tol) & (mean <= r.max(0) + tol)
        out.append({"step": step, "package_mean": mean.tolist(), "reference_min": r.min(0).tolist(),
                    "reference_max": r.max(0).tolist(), "inside": inside.tolist(), "all_inside": bool(inside.all())})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", nargs="+", default=[r for r in [os.environ.get("THESISLIB_EXORL_ROOT")] if r],
                    help="ExORL-layout folders, one holding point_mass_maze/rnd/buffer")
    ap.add_argument("--config", default="default")
    ap.add_argument("--methods", nargs="+", default=["fb", "vcfb"], choices=["fb", "vcfb"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--updates", type=int, default=32_000)
    ap.add_argument("--eval-every", type=int, default=8_000)
    ap.add_argument("--episodes", type=int, default=None, help="rollouts per task and seed (default: the config's)")
    ap.add_argument("--max-episode-steps", type=int, default=None, help="shorter evaluation episodes (tests)")
    ap.add_argument("--transitions", type=int, default=100_000)
    ap.add_argument("--out", default="benchmarks/results/reference_parity")
    args = ap.parse_args(argv)
    ref_path = need_reference()
    if ref_path is None:
        return 2
    from bench_learning_budget import CONFIGS, root_for

    from thesislib import agents
    from thesislib.data import exorl

    root = root_for(args.root, DOMAIN, "rnd")
    if root is None:
        print(f"bench_reference_parity: no {DOMAIN}/rnd/buffer under --root {args.root!r}", file=sys.stderr)
        return 2
    data = exorl.load(DOMAIN, "rnd", root=root)
    if args.transitions < len(data):
        data = data.subsample(args.transitions, seed=42)
    cfg = agents.for_domain(CONFIGS[args.config], DOMAIN)
    episodes = args.episodes or cfg.eval_episodes
    FB, CFB = import_reference(ref_path)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    kw = dict(seeds=args.seeds, updates=args.updates, eval_every=args.eval_every, episodes=episodes,
              max_episode_steps=args.max_episode_steps)
    summary = {"date": time.strftime("%Y-%m-%d"), "config": args.config, "transitions": len(data),
               "updates": args.updates, "methods": {}}
    for m in args.methods:
        ref = reference_curve(FB if m == "fb" else CFB, m, data, cfg, **kw)
        pkg = package_curve(m, data, cfg, **kw)
        spread = within_spread(pkg, ref)
        for side in (ref, pkg):
            (out / f"{side['side']}-{m}.json").write_text(json.dumps(side) + "\n")
        summary["methods"][m] = {"reference_ms_per_update_all_seeds": ref["ms_per_update"],
                                 "package_ms_per_update_stacked": pkg["ms_per_update"], "package_engine": pkg["engine"],
                                 "within_reference_spread": spread}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
