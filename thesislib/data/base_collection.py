"""Base collections: the long exploration runs the thesis's 100k sets are sub-sampled from.

The thesis's 100k datasets are uniform sub-samples (fixed seed) of ExORL's ~10M-transition
collections, so they keep a long exploration run's coverage (Appendix B). Without an
ExORL download the package collects one base set per (domain, agent) with
:func:`collect_base`, a cached run (:mod:`thesislib.results`): its data live in its run
folder and are re-collected only when its config or the collector's code changes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..results import RunContext, depends_on


@dataclass(frozen=True)
class BaseCollection:
    """One base collection (Appendix B): ``episodes`` episodes of ``algo`` on ``domain``."""

    domain: str
    algo: str
    episodes: int
    seed: int = 0
    explore_hidden: int = 256
    explore_batch: int = 256
    explore_lr: float = 1e-4
    explore_envs: int = 8
    explore_update_every: int = 8


@depends_on("thesislib.data.explore")
def collect_base(cfg: BaseCollection, ctx: RunContext) -> dict:
    """Collect the base set into ``<run dir>/exorl`` (ExORL layout; resumable through the
    collector's own checkpoints) and report its size and throughput."""
    from . import exorl
    from .collect import COLLECTION_TASK, collect
    from .explore import explore_config

    explore = explore_config(cfg.algo, cfg)
    info = collect(COLLECTION_TASK[cfg.domain], cfg.episodes, ctx.dir / "exorl", agent=cfg.algo, seed=cfg.seed,
                   explore=explore, progress=ctx.progress)
    files = exorl.episode_files(ctx.dir / "exorl", cfg.domain, cfg.algo)
    return {"domain": cfg.domain, "algo": cfg.algo, "episodes": len(files),
            "transitions": count_transitions(files), "seconds": info["seconds"],
            "steps_per_second": info["steps_per_second"]}


def count_transitions(files: Sequence[Path]) -> int:
    from .exorl import _NAME

    return int(sum(int(m["len"]) for p in files if (m := _NAME.match(p.name))))
