import hashlib

import matplotlib.pyplot as plt

from thesislib.plotting import save_figure, set_style


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_save_figure_is_deterministic(tmp_path):
    set_style()
    digests = []
    for k in range(2):
        fig, ax = plt.subplots()
        ax.plot([0, 1, 2], [1, 0, 2], label="line")
        ax.legend()
        paths = save_figure(fig, tmp_path / f"run{k}" / "fig")
        plt.close(fig)
        assert [p.suffix for p in paths] == [".pdf", ".png"]
        digests.append([_digest(p) for p in paths])
    assert digests[0] == digests[1], "the same figure must give the same bytes"
    assert b"CreationDate" not in (tmp_path / "run0" / "fig.pdf").read_bytes()
