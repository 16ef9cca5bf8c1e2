"""Changed-dynamics datasets (Chapter 4, "Partially observed changes in dynamics").

An RND (or random) collection made by the package with every body mass and dof damping
coefficient scaled: x0.5 and x1.5 to train on, x2.0 for the extrapolation oracle. A cached
run (:mod:`thesislib.results`) whose key follows the collector's code only, not the
agents' (it lives apart from :mod:`thesislib.experiments.ch04_runs` for that reason).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..results import RunContext, depends_on


@dataclass(frozen=True)
class DynamicsCollection:
    """An RND (or random) collection of ``episodes`` episodes on ``domain`` with every
    mass and damping coefficient multiplied by ``dynamics_scale`` (Chapter 4: x0.5, x1.5
    for training, x2.0 for the extrapolation oracle)."""

    domain: str
    algo: str
    episodes: int
    dynamics_scale: float
    seed: int = 0
    explore_hidden: int = 256
    explore_batch: int = 256
    explore_lr: float = 1e-4
    explore_envs: int = 8
    explore_update_every: int = 8

    @property
    def folder_algo(self) -> str:
        """The dataset's name in the ExORL layout (the collector's ``<algo>_scale<s>``)."""
        return f"{self.algo}_scale{self.dynamics_scale:g}"


@depends_on("thesislib.data.explore", "thesislib.data.collect")
def collect_dynamics(cfg: DynamicsCollection, ctx: RunContext) -> dict:
    """Collect the changed-dynamics set into ``<run dir>/exorl/<domain>/<algo>_scale<s>``
    (resumable through the collector's checkpoints); report its size and throughput."""
    from . import exorl
    from .base_collection import count_transitions
    from .collect import COLLECTION_TASK, collect
    from .explore import explore_config

    explore = explore_config(cfg.algo, cfg)
    info = collect(COLLECTION_TASK[cfg.domain], cfg.episodes, ctx.dir / "exorl", agent=cfg.algo, seed=cfg.seed,
                   dynamics_scale=float(cfg.dynamics_scale), explore=explore, progress=ctx.progress)
    files = exorl.episode_files(ctx.dir / "exorl", cfg.domain, cfg.folder_algo)
    return {"domain": cfg.domain, "algo": cfg.folder_algo, "dynamics_scale": cfg.dynamics_scale,
            "episodes": len(files), "transitions": count_transitions(files), "seconds": info["seconds"],
            "steps_per_second": info["steps_per_second"]}
