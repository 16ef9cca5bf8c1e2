"""Learning curves to a wall-time budget: the loop that ``gpu_curves.py`` and
``bench_learning_budget.py`` share.

:func:`train_curve` trains one agent (stacked seeds) on an offline dataset until a budget
of wall seconds (or updates) is spent, evaluating every ``eval_every`` updates and at the
end with the thesis's protocol, and hands each partial curve to ``on_eval`` so that a
caller can write it down as it grows. With ``checkpoint`` it saves the agent, the batch
generators and the curve after every evaluation and resumes from there: an interrupted
study keeps what it has and continues to the same numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from thesislib import agents
from thesislib.evaluation import Evaluator, scores_array
from thesislib.training import _batch_rngs, domain_tasks, sample_stacked, task_labels


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def train_curve(method: str, domain: str, data, cfg, *, seeds: int, budget_s: float, eval_every: int,
                eval_episodes: int, segment: int = 1_000, device: torch.device | str = "cpu",
                max_updates: int | None = None, max_episode_steps: int | None = None,
                checkpoint: Path | None = None, on_eval: Callable[[dict], None] | None = None,
                label: str = "") -> dict:
    """Train ``method`` on ``data`` until ``budget_s`` seconds of training and evaluation
    are spent (or ``max_updates``); returns the curve: evaluation steps, per-task scores
    ``evals x seeds x tasks``, the time per update of one ``segment`` after the first
    (compiling) update, and the logged metrics."""
    device = torch.device(device)
    cfg = agents.for_domain(cfg, domain)
    agent = agents.make(method, data.obs_dim, data.action_dim, cfg, seeds=tuple(range(seeds)), device=device)
    tasks = domain_tasks(domain)
    rngs = _batch_rngs(agent.seeds)
    curve = {"method": method, "domain": domain, "tasks": list(tasks), "seeds": seeds, "eval_steps": [],
             "returns": [], "eval_s": [], "log": [], "updates": 0, "spent_s": 0.0, "first_update_s": None,
             "ms_per_update": None, "complete": False}
    if checkpoint is not None and checkpoint.exists():
        saved = torch.load(checkpoint, weights_only=False)
        agent.load_state_dict(saved["agent"])
        for rng, s in zip(rngs, saved["rngs"]):
            rng.bit_generator.state = s
        curve = saved["curve"]
    if curve["complete"]:
        return _finish(curve | {"engine": agent.engine})
    evaluator = Evaluator({t: task_labels(data, t, 10_000) for t in tasks}, agent.S, eval_episodes,
                          max_steps=max_episode_steps)
    step, spent0 = curve["updates"], curve["spent_s"]
    t0 = time.perf_counter()
    seg_start = seg_from = None
    try:
        while True:
            step += 1
            t = time.perf_counter()
            metrics = agent.update_tensors(sample_stacked(data, rngs, cfg.batch_size), step)
            if seg_start is None:
                sync(device)
                if curve["first_update_s"] is None:
                    curve["first_update_s"] = time.perf_counter() - t  # includes compilation
                seg_start, seg_from = time.perf_counter(), step
            if curve["ms_per_update"] is None and step - seg_from == segment:
                sync(device)
                curve["ms_per_update"] = (time.perf_counter() - seg_start) / segment * 1e3
            spent = spent0 + time.perf_counter() - t0
            last = spent >= budget_s or (max_updates is not None and step >= max_updates)
            if step % eval_every == 0 or last:
                curve["log"].append({"step": step, **{k: float(v) for k, v in metrics.items()}})
                te = time.perf_counter()
                returns = evaluator(agent)
                curve["eval_s"].append(time.perf_counter() - te)
                curve["returns"].append({k: np.asarray(v).tolist() for k, v in returns.items()})
                curve["eval_steps"].append(step)
                curve["updates"], curve["spent_s"] = step, spent0 + time.perf_counter() - t0
                curve["complete"] = bool(last)
                scores = np.asarray(scores_array(curve["returns"], tasks))[-1].mean(0)
                print(f"  {label or method} {step:>8} updates {curve['spent_s']:7.0f} s  "
                      + "  ".join(f"{t.split('_', 3)[-1]} {s:.0f}" for t, s in zip(tasks, scores)), flush=True)
                if checkpoint is not None:
                    checkpoint.parent.mkdir(parents=True, exist_ok=True)
                    tmp = checkpoint.with_suffix(".tmp")
                    torch.save({"agent": agent.state_dict(), "rngs": [r.bit_generator.state for r in rngs],
                                "curve": curve}, tmp)
                    tmp.replace(checkpoint)
                if on_eval is not None:
                    on_eval(_finish(dict(curve)))
            if last:
                break
    finally:
        evaluator.close()
    curve["engine"] = agent.engine
    return _finish(curve)


def _finish(curve: dict) -> dict:
    out = dict(curve)
    out["scores"] = scores_array(curve["returns"], curve["tasks"]).tolist() if curve["returns"] else []
    if out["ms_per_update"] is None and curve["updates"] > 1:  # a budget shorter than one segment
        train_s = curve["spent_s"] - sum(curve["eval_s"]) - (curve["first_update_s"] or 0.0)
        out["ms_per_update"] = max(train_s, 0.0) / (curve["updates"] - 1) * 1e3
    out["eval_s_mean"] = float(np.mean(curve["eval_s"])) if curve["eval_s"] else None
    return out
