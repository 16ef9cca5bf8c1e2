"""figures/ch02/successor_fb: the legend of the middle panel covers none of its bars
(issue 13, item 8)."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pandas as pd
import pytest

from thesislib.background import figures as FIG
from thesislib.background import mdp as M


def _figure(sr_error=2e-16, sf_error=3e-2):
    mdp = M.gridworld(gamma=0.9)
    S = mdp.n_states
    table = pd.DataFrame({"reward": ["goal (G)", "dense: column index", "random"],
                          "SR max error": [sr_error, 2 * sr_error, 2.5 * sr_error],
                          "SF max error": [sf_error, 1.1 * sf_error, 1.05 * sf_error],
                          "SF mean error": [sf_error / 3] * 3}).set_index("reward")
    demo = {"mdp": mdp, "M": np.ones((S, mdp.n_actions, S)), "table": table}
    fb = pd.DataFrame({"goal": [5, 5, 20, 20], "normalised": [0.4, 0.5, 0.6, 0.6]})
    return FIG.successor_figure(demo, fb)


@pytest.mark.parametrize("sr_error, sf_error", [(2e-16, 3e-2), (1e-3, 0.9), (1e-8, 1e-7)])
def test_the_legend_covers_no_bar_of_the_middle_panel(sr_error, sf_error):
    import matplotlib.pyplot as plt

    fig = _figure(sr_error, sf_error)
    fig.canvas.draw()
    ax = fig.axes[1]
    legend = ax.get_legend()
    assert legend is not None and [t.get_text() for t in legend.get_texts()] == ["SR max error", "SF max error"]
    box = legend.get_window_extent()
    bars = [p for p in ax.patches if p.get_height() > 0]
    assert len(bars) == 6
    for bar in bars:
        assert not box.overlaps(bar.get_window_extent()), (bar, box)
    assert ax.get_window_extent().contains(box.x0, box.y0)  # inside the panel, not on the next one
    plt.close(fig)
