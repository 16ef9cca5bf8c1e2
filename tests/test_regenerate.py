"""The regeneration CLI: bad inputs, failing notebooks, figures never erased."""

import subprocess
import sys

import pytest

from thesislib import regenerate as RG
from thesislib.__main__ import main
from thesislib.presets import UnknownPresetError

GOOD = '''# %% tags=["parameters"]
PRESET = "default"
DEVICE = "auto"
EXECUTOR = "local"
OUT_DIR = "x"
RESULTS_DIR = "r"
PROGRESS = True
# %%
import json, pathlib
pathlib.Path(OUT_DIR, "values.json").write_text(json.dumps({"preset": PRESET, "executor": EXECUTOR}))
'''
BAD = GOOD.replace('pathlib.Path(OUT_DIR', 'raise ValueError("this cell fails on purpose")\npathlib.Path(OUT_DIR')


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "thesislib", *args], capture_output=True, text=True)


@pytest.mark.parametrize("args, message", [
    (["regenerate", "--preset", "huge"], "invalid choice: 'huge' (choose from 'smoke', 'default', 'full')"),
    (["regenerate", "--chapters", "7"], "invalid choice: 7 (choose from 2, 3, 4, 5)"),
    (["regenerate", "--executor", "k8s"], "invalid choice: 'k8s' (choose from 'serial', 'local', 'submitit', 'ray')"),
    (["regenerate", "--device", "tpu"], "invalid choice: 'tpu'"),
])
def test_cli_rejects_bad_input_with_clear_message(args, message):
    out = _cli(*args)
    assert out.returncode == 2
    assert message in out.stderr


def test_api_rejects_bad_input():
    with pytest.raises(UnknownPresetError, match="valid presets"):
        RG.regenerate(preset="huge")
    with pytest.raises(RG.UnknownChapterError, match="chapters are"):
        RG.regenerate(preset="smoke", chapters=[9])
    with pytest.raises(ValueError, match="valid executors"):
        RG.regenerate(preset="smoke", executor="k8s")


def _write_notebooks(tmp_path, good_chapter=2, bad_chapter=3):
    nb = tmp_path / "notebooks"
    nb.mkdir()
    (nb / f"{RG.NOTEBOOKS[good_chapter]}.py").write_text(GOOD)
    (nb / f"{RG.NOTEBOOKS[bad_chapter]}.py").write_text(BAD)
    return nb


def test_failing_notebook_is_reported_and_does_not_stop_or_erase_others(tmp_path, capsys):
    nb = _write_notebooks(tmp_path)
    out = tmp_path / "figures"
    # figures from an earlier good run of chapter 3 must survive its failure now
    (out / "ch03").mkdir(parents=True)
    (out / "ch03" / "old_figure.png").write_bytes(b"earlier good figure")
    outcomes = RG.regenerate(preset="smoke", chapters=[3, 2], executor="serial", out=out,
                             build=tmp_path / "build", results=tmp_path / "res",
                             notebooks_dir=nb, progress=False)
    status = {o.chapter: o for o in outcomes}
    assert status[3].status == "failed"
    assert "ValueError: this cell fails on purpose" in status[3].message
    assert "cell" in status[3].message and status[3].executed.exists()
    assert status[2].status == "ok", "a failing notebook does not stop the next one"
    assert (out / "ch03" / "old_figure.png").read_bytes() == b"earlier good figure"
    assert (out / "ch02" / "values.json").read_text() == '{"preset": "smoke", "executor": "serial"}'
    printed = capsys.readouterr().out
    assert "summary:" in printed and "failed" in printed and "ok" in printed


def test_missing_notebook_is_reported(tmp_path):
    nb = _write_notebooks(tmp_path)
    [o] = RG.regenerate(preset="smoke", chapters=[5], out=tmp_path / "f", build=tmp_path / "b",
                        results=tmp_path / "r", notebooks_dir=nb, progress=False)
    assert o.status == "missing" and "not written yet" in o.message


def test_available_chapters_follow_the_notebooks_folder(tmp_path):
    nb = _write_notebooks(tmp_path)
    assert RG.available_chapters(nb) == [2, 3]
    assert 2 in RG.available_chapters()


def test_default_out_protects_committed_figures():
    assert RG.default_out("default").name == "figures"
    assert "_build" in RG.default_out("smoke").parts


def test_main_returns_nonzero_when_a_notebook_fails(tmp_path, monkeypatch):
    _write_notebooks(tmp_path)  # under tmp_path/notebooks, which REPO_ROOT now points at
    monkeypatch.setattr(RG, "REPO_ROOT", tmp_path)
    code = main(["regenerate", "--preset", "smoke", "--chapters", "3", "--executor", "serial",
                 "--out", str(tmp_path / "o"), "--no-progress"])
    assert code == 1
