"""Tiny run functions for trying executors and the results cache (used by the tests).

``python -m thesislib.toy <results-root> <steps> <sleep>`` runs :func:`counting_run`,
which checkpoints every step; kill it part-way and run it again to see it resume.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

from .results import RunContext, cached_run


@dataclass(frozen=True)
class ToyConfig:
    x: float = 1.0
    seed: int = 0
    steps: int = 5
    sleep: float = 0.0
    fail: bool = False
    nan_at: int = -1


def square_run(cfg: ToyConfig, ctx: RunContext | None = None) -> dict:
    """Returns x**2 and the process that computed it; raises if ``cfg.fail``."""
    if cfg.fail:
        raise RuntimeError(f"toy run with x={cfg.x} failed on purpose")
    time.sleep(cfg.sleep)
    return {"y": cfg.x ** 2, "pid": os.getpid(), "seed": cfg.seed}


def counting_run(cfg: ToyConfig, ctx: RunContext) -> dict:
    """Counts to ``steps``, checkpointing after every step; resumes from a checkpoint."""
    resumed = ctx.resume()
    state, start = (resumed if resumed is not None else ({"total": 0.0, "visited": []}, 0))
    for step in range(start, cfg.steps):
        loss = float("nan") if step == cfg.nan_at else cfg.x
        ctx.check_finite(loss, "toy loss", step)
        state["total"] += loss
        state["visited"].append(step)
        ctx.checkpoint(state, step + 1)
        time.sleep(cfg.sleep)
    return {"total": state["total"], "visited": state["visited"], "resumed_from": start}


if __name__ == "__main__":
    from thesislib.toy import ToyConfig as Config, counting_run as run  # named by module, not __main__

    root, steps, sleep = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    print(cached_run(run, Config(steps=steps, sleep=sleep), store=root), flush=True)
