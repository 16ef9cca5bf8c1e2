"""State coverage of maze datasets (thesis Fig. "Point-mass maze state coverage by dataset").

``python -m thesislib.data.coverage --episodes 20 --out figures/datasets`` collects (or
reuses) RANDOM, DIAYN and RND point-mass-maze datasets of equal size under
``$THESISLIB_EXORL_ROOT`` (default ``./datasets``) and draws the three heat maps. With
real ExORL downloads in that root, the same command draws the real datasets' coverage.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

ARENA = 0.3
AGENT_LABELS = {"random": "RANDOM", "diayn": "DIAYN", "rnd": "RND"}


def histogram(positions: np.ndarray, bins: int = 30) -> np.ndarray:
    hist, _, _ = np.histogram2d(positions[:, 0], positions[:, 1], bins=bins,
                                range=[[-ARENA, ARENA], [-ARENA, ARENA]])
    return hist


def coverage_fraction(positions: np.ndarray, bins: int = 30) -> float:
    """Fraction of the arena's bins x bins cells that the dataset visits at least once."""
    return float((histogram(positions, bins) > 0).mean())


def concentration(positions: np.ndarray, top: int = 10, bins: int = 100) -> float:
    """Share of the states that lie in the ``top`` most-visited of ``bins x bins`` cells.

    Coverage counts cells visited at least once; this says how much of the data piles
    up in a few places, e.g. a point mass held against a wall by an explorer whose
    saturated actions push into it. On the maze, FB's backward embedding B cannot be
    orthonormal over a dataset that is a few repeated states, and FB's values diverge
    (docs/ch03.md, "why FB diverged"). Uniform data gives a little
    more than ``top / bins**2``; a dataset of one repeated state gives 1.
    """
    hist = histogram(np.asarray(positions, float), bins).ravel()
    if hist.sum() == 0:
        raise ValueError("no positions inside the maze arena")
    return float(np.sort(hist)[::-1][:top].sum() / hist.sum())


def coverage_figure(datasets: dict[str, np.ndarray], bins: int = 30):
    """One log-scaled visitation heat map per dataset (positions: N x 2)."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    fig, axes = plt.subplots(1, len(datasets), figsize=(4 * len(datasets), 3.8), layout="constrained")
    for ax, (name, pos) in zip(np.atleast_1d(axes), datasets.items()):
        hist = histogram(pos, bins)
        img = ax.imshow(hist.T + 1e-9, origin="lower", extent=[-ARENA, ARENA, -ARENA, ARENA],
                        norm=LogNorm(vmin=1, vmax=max(hist.max(), 2)), cmap="viridis")
        ax.plot([-0.18, 0.18], [0, 0], c="w", lw=3)
        ax.plot([0, 0], [-0.18, 0.18], c="w", lw=3)
        ax.set_title(f"{name}: {coverage_fraction(pos, bins):.0%} of cells")
        ax.set_xticks([]), ax.set_yticks([])
    fig.colorbar(img, ax=axes, label="visits", shrink=0.8)
    return fig


def main(argv=None) -> None:
    from ..plotting import save_figure, set_style
    from ..results import atomic_write_json
    from . import collect as C
    from . import exorl
    from .explore import ExploreConfig

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--root", default=os.environ.get(exorl.ROOT_ENV, "datasets"))
    ap.add_argument("--out", default="figures/datasets")
    ap.add_argument("--hidden", type=int, default=256)
    args = ap.parse_args(argv)
    positions, fractions = {}, {}
    for agent, label in AGENT_LABELS.items():
        cfg = None if agent == "random" else ExploreConfig(agent=agent, hidden=args.hidden)
        C.collect("point_mass_maze_reach_top_left", args.episodes, args.root, agent=agent, explore=cfg)
        data = exorl.load("point_mass_maze", agent, root=args.root, max_episodes=args.episodes)
        positions[label] = data.observation[:, :2]
        fractions[label] = coverage_fraction(positions[label])
        print(f"{label}: {len(data)} transitions, coverage {fractions[label]:.3f}")
    set_style()
    out = Path(args.out)
    save_figure(coverage_figure(positions), out / "maze_coverage")
    atomic_write_json(out / "maze_coverage.json", {"episodes": args.episodes, "coverage": fractions})


if __name__ == "__main__":
    main()
