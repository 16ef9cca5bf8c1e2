"""The command line's help and the jupytext pairs (issue 13, item 7): every subcommand in
``--help`` (the coverage figure included), ``--device`` and ``collect`` explained, and an
``.ipynb`` edited after its ``.py`` stopping ``regenerate`` with a clear message."""

import os
import subprocess
import sys
import time

import nbformat
import pytest

from thesislib import regenerate as RG
from thesislib.__main__ import _parser, main


def _help(*args) -> str:
    out = subprocess.run([sys.executable, "-m", "thesislib", *args, "--help"], capture_output=True, text=True,
                         env=os.environ | {"COLUMNS": "200"})
    assert out.returncode == 0, out.stderr
    return " ".join(out.stdout.split())


def test_help_lists_every_subcommand():
    text = _help()
    for command in ("regenerate", "collect", "coverage", "site"):
        assert command in text
    assert "draw the maze state-coverage figure" in text


def test_regenerate_help_explains_device_and_the_py_of_each_pair():
    text = _help("regenerate")
    assert "--device {auto,cpu,cuda} where the torch runs compute: 'auto' (default) picks CUDA" in text
    assert "regenerate runs the .py (notebooks/chNN_*.py), never the .ipynb" in text
    assert "an .ipynb was edited after its .py" in text


def test_collect_help_says_its_default_preset_its_time_and_the_domains():
    text = _help("collect")
    assert "The preset defaults to 'default'" in text and "about 1 h 45 min on a CPU" in text
    assert "(default: default, about 1 h 45 min" in text
    assert "from: cheetah, jaco, point_mass_maze, quadruped, walker" in text


def test_coverage_subcommand_calls_the_coverage_module(monkeypatch, tmp_path):
    from thesislib.data import coverage

    calls = []
    monkeypatch.setattr(coverage, "main", lambda argv=None: calls.append(argv))
    monkeypatch.setenv("THESISLIB_EXORL_ROOT", str(tmp_path / "exorl"))
    assert main(["coverage", "--episodes", "3", "--out", str(tmp_path / "fig")]) == 0
    assert calls == [["--episodes", "3", "--root", str(tmp_path / "exorl"), "--out", str(tmp_path / "fig"),
                      "--hidden", "256"]]
    args = _parser().parse_args(["coverage"])
    assert (args.episodes, args.out, args.hidden) == (20, "figures/datasets", 256)


def test_coverage_subcommand_rejects_a_bad_episode_count():
    out = subprocess.run([sys.executable, "-m", "thesislib", "coverage", "--episodes", "0"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "--episodes: expected a positive int, got '0'" in out.stderr


PY = '''# %% [markdown]
# A chapter
# %% tags=["parameters"]
PRESET = "default"
# %%
print("the code that runs")
'''


def _pair(folder, *, edit_ipynb: bool, ipynb_newer: bool):
    import jupytext

    folder.mkdir(exist_ok=True)
    py = folder / f"{RG.NOTEBOOKS[2]}.py"
    py.write_text(PY)
    nb = jupytext.reads(PY, fmt="py:percent")
    if edit_ipynb:
        nb.cells[-1].source = 'print("an edit made in Jupyter")'
    ipynb = py.with_suffix(".ipynb")
    nbformat.write(nb, str(ipynb))
    now = time.time()
    os.utime(py, (now - 100, now - 100) if ipynb_newer else (now, now))
    os.utime(ipynb, (now, now) if ipynb_newer else (now - 100, now - 100))
    return py, ipynb


def test_an_ipynb_edited_after_its_py_is_a_problem(tmp_path):
    py, ipynb = _pair(tmp_path / "a", edit_ipynb=True, ipynb_newer=True)
    problem = RG.paired_notebook_problem(py)
    assert problem.startswith(f"{ipynb} was edited after {py.name}, its jupytext pair, and their cells differ")
    assert "the edits in the .ipynb would be ignored" in problem
    assert f"jupytext --sync {ipynb}" in problem


@pytest.mark.parametrize("edit_ipynb, ipynb_newer", [(False, True), (True, False)])
def test_a_synced_pair_or_a_newer_py_is_not_a_problem(tmp_path, edit_ipynb, ipynb_newer):
    py, _ = _pair(tmp_path / "a", edit_ipynb=edit_ipynb, ipynb_newer=ipynb_newer)
    assert RG.paired_notebook_problem(py) is None
    (py.with_suffix(".ipynb")).unlink()
    assert RG.paired_notebook_problem(py) is None  # a .py without its .ipynb runs


def test_regenerate_stops_before_any_notebook_on_a_stale_pair(tmp_path, capsys):
    nb = tmp_path / "notebooks"
    _pair(nb, edit_ipynb=True, ipynb_newer=True)
    with pytest.raises(RG.StaleNotebookError, match="was edited after ch02_background.py"):
        RG.regenerate(preset="smoke", chapters=[2], executor="serial", out=tmp_path / "o",
                      build=tmp_path / "b", results=tmp_path / "r", notebooks_dir=nb, progress=False)
    assert not (tmp_path / "b").exists() and not (tmp_path / "o").exists()
    assert "[thesislib] chapter" not in capsys.readouterr().out  # no notebook started

