"""Figure style and deterministic figure files."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
import matplotlib.pyplot as plt  # noqa: E402
import seaborn as sns  # noqa: E402

#: method -> colour, fixed across chapters so that a method looks the same everywhere
PALETTE = dict(zip(
    ["FB", "VC-FB", "MC-FB", "DVC-FB", "CQL", "TD3", "SF-LAP", "GC-IQL", "FB-M", "FB-stack",
     "HILP", "PEARL", "RBC", "SAC", "PPO", "MPC-DNN", "Oracle"],
    sns.color_palette("tab20", 17),
))
# Chapter 5's controllers share figures; tab20's neighbouring shades are too alike for them
PALETTE.update(zip(["PEARL", "RBC", "SAC", "PPO", "MPC-DNN", "Oracle"],
                   [*sns.color_palette("tab10", 5)[:1], (0.15, 0.15, 0.15), *sns.color_palette("tab10", 5)[1:]]))


def set_style() -> None:
    """The package's figure style (seaborn ``whitegrid``, paper context, 150 dpi)."""
    sns.set_theme(context="paper", style="whitegrid", font_scale=1.1)
    plt.rcParams.update({
        "figure.dpi": 110, "savefig.dpi": 150, "savefig.bbox": "tight",
        "axes.spines.top": False, "axes.spines.right": False,
        "pdf.fonttype": 42, "svg.hashsalt": "thesislib",
    })


def save_figure(fig, path: str | os.PathLike) -> list[Path]:
    """Save ``fig`` as ``<path>.pdf`` and ``<path>.png`` with no timestamps or versions in
    the metadata, so the same figure gives the same bytes."""
    stem = Path(path)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for ext, meta in ((".pdf", {"CreationDate": None, "ModDate": None, "Producer": None,
                                "Creator": None}),
                      (".png", {"Software": None})):
        target = stem.with_suffix(ext)
        fig.savefig(target, metadata=meta)
        out.append(target)
    return out
