"""The regeneration CLI: bad inputs, failing notebooks, figures never erased."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from thesislib import regenerate as RG
from thesislib.__main__ import main
from thesislib.presets import UnknownPresetError
from thesislib.results import RunStore
from fixtures.toy import ToyConfig, square_run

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
    (["regenerate", "--preset", "huge"], "invalid choice: 'huge' (choose from 'smoke', 'default', 'long', 'full')"),
    (["regenerate", "--chapters", "7"], "invalid choice: 7 (choose from 2, 3, 4, 5)"),
    (["regenerate", "--executor", "k8s"], "invalid choice: 'k8s' (choose from 'serial', 'local', 'submitit', 'ray')"),
    (["regenerate", "--device", "tpu"], "invalid choice: 'tpu'"),
    (["regenerate", "--slurm-partition", "gpu"], "the Slurm options (slurm_partition) need --executor submitit"),
    (["regenerate", "--executor", "submitit", "--slurm-time", "0"], "--slurm-time: expected a positive int, got '0'"),
    (["regenerate", "--executor", "submitit", "--gpus-per-node", "x"], "--gpus-per-node: expected a whole number"),
    (["regenerate", "--executor", "submitit", "--slurm-cluster", "k8s"], "invalid choice: 'k8s'"),
    (["regenerate", "--executor", "submitit", "--executor-config", "/no/such.json"], "cannot read /no/such.json"),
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


def test_cli_reads_the_executor_config_and_names_bad_keys(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"slurm_partitoin": "gpu"}')
    out = _cli("regenerate", "--executor", "submitit", "--executor-config", str(bad))
    assert out.returncode == 2 and "unknown submitit option 'slurm_partitoin'" in out.stderr
    bad.write_text("[1, 2]")
    out = _cli("regenerate", "--executor", "submitit", "--executor-config", str(bad))
    assert out.returncode == 2 and "must hold a JSON object" in out.stderr


def test_cli_submitit_without_slurm_stops_before_any_notebook(tmp_path):
    env = {**os.environ, "PATH": str(Path(sys.executable).parent)}  # python, but no sbatch
    out = subprocess.run([sys.executable, "-m", "thesislib", "regenerate", "--preset", "smoke",
                          "--executor", "submitit", "--slurm-time", "60", "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, env=env)
    assert out.returncode == 2 and "no Slurm" in out.stderr and "--slurm-cluster local" in out.stderr
    assert not (tmp_path / "o").exists()


OPTIONS_NB = GOOD.replace('json.dumps({"preset": PRESET, "executor": EXECUTOR})',
                          'json.dumps({"executor": EXECUTOR, "options": EXECUTOR_OPTIONS})')


def test_slurm_options_reach_the_notebook(tmp_path, monkeypatch):
    """--slurm-* flags and --executor-config travel regenerate -> notebook parameters
    (the notebooks hand them to make_executor -> SubmititExecutor); flags win."""
    (tmp_path / "notebooks").mkdir()
    (tmp_path / "notebooks" / f"{RG.NOTEBOOKS[2]}.py").write_text(OPTIONS_NB)
    monkeypatch.setattr(RG, "REPO_ROOT", tmp_path)
    config = tmp_path / "slurm.json"
    config.write_text(json.dumps({"slurm_partition": "cpu", "slurm_account": "lab", "mem_gb": 8}))
    out = tmp_path / "figures"
    code = main(["regenerate", "--preset", "smoke", "--chapters", "2", "--executor", "submitit",
                 "--slurm-cluster", "local", "--slurm-partition", "gpu", "--slurm-time", "600",
                 "--gpus-per-node", "1", "--cpus-per-task", "4", "--executor-config", str(config),
                 "--out", str(out), "--results", str(tmp_path / "r"), "--no-progress"])
    assert code == 0
    written = json.loads((out / "ch02" / "values.json").read_text())
    assert written == {"executor": "submitit", "options": {
        "cluster": "local", "slurm_partition": "gpu", "slurm_account": "lab", "mem_gb": 8,
        "timeout_min": 600, "gpus_per_node": 1, "cpus_per_task": 4}}


def test_notebook_paths_never_point_at_committed_figures_by_default(tmp_path, monkeypatch):
    monkeypatch.delenv("THESISLIB_RESULTS", raising=False)
    monkeypatch.chdir(tmp_path)  # as Jupyter / nbconvert do from notebooks/
    out, results = RG.notebook_paths(2, "default", None, None)
    assert out == RG.REPO_ROOT / "_build" / "direct" / "default" / "ch02"
    assert results == RG.REPO_ROOT / "results", "not ./results of the working directory"
    out, results = RG.notebook_paths(5, "smoke", "figures/ch05", "my-results")
    assert out == RG.REPO_ROOT / "figures" / "ch05", "an explicit OUT_DIR is honoured, from the repo root"
    assert results == RG.REPO_ROOT / "my-results"
    monkeypatch.setenv("THESISLIB_RESULTS", str(tmp_path / "cache"))
    assert RG.notebook_paths(2, "smoke")[1] == tmp_path / "cache"
    assert RG.notebook_paths(2, "smoke", tmp_path / "x")[0] == tmp_path / "x"
    with pytest.raises(RG.UnknownChapterError, match="chapters are"):
        RG.notebook_paths(7, "smoke")
    with pytest.raises(UnknownPresetError):
        RG.notebook_paths(2, "huge")


@pytest.mark.parametrize("stem", ["ch02_background", "ch05_pearl"])
def test_chapter_notebooks_resolve_their_paths_in_the_config_cell(stem):
    """The cell after ``parameters`` turns OUT_DIR/RESULTS_DIR into notebook_paths(...),
    and the parameters default to None (a build folder, the shared cache)."""
    import jupytext

    cells = jupytext.read(RG.REPO_ROOT / "notebooks" / f"{stem}.py").cells
    i = next(k for k, c in enumerate(cells) if "parameters" in c.metadata.get("tags", []))
    params = {}
    exec(cells[i].source, {}, params)  # noqa: S102 - our own notebook's literals
    assert params["OUT_DIR"] is None and params["RESULTS_DIR"] is None and params["EXECUTOR_OPTIONS"] == {}
    chapter = int(stem[2:4])
    assert f"OUT_DIR, RESULTS_DIR = notebook_paths({chapter}, PRESET, OUT_DIR, RESULTS_DIR)" in cells[i + 1].source
    assert "**EXECUTOR_OPTIONS" in cells[i + 1].source


DIRECT_NB = """# %% tags=["parameters"]
PRESET = "smoke"
OUT_DIR = None
RESULTS_DIR = None
# %%
from thesislib.regenerate import notebook_paths
OUT_DIR, RESULTS_DIR = notebook_paths(2, PRESET, OUT_DIR, RESULTS_DIR)
OUT_DIR.mkdir(parents=True, exist_ok=True)
(OUT_DIR / "values.json").write_text("{}")
print(OUT_DIR)
"""


def test_a_direct_papermill_run_leaves_figures_untouched(tmp_path):
    """papermill without OUT_DIR, started in notebooks/ (as nbconvert runs): the notebook
    writes under _build/direct/, not figures/ nor notebooks/figures/."""
    import jupytext
    import papermill as pm

    figures = RG.REPO_ROOT / "figures"
    before = {p: p.stat().st_mtime_ns for p in figures.rglob("*") if p.is_file()}
    nb = jupytext.reads(DIRECT_NB, fmt="py:percent")
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    src = tmp_path / "direct.ipynb"
    jupytext.write(nb, src)
    target = RG.REPO_ROOT / "_build" / "direct" / "smoke" / "ch02" / "values.json"
    target.unlink(missing_ok=True)
    pm.execute_notebook(str(src), str(tmp_path / "out.ipynb"), kernel_name="python3",
                        cwd=str(RG.REPO_ROOT / "notebooks"), progress_bar=False)
    assert target.exists()
    assert not (RG.REPO_ROOT / "notebooks" / "figures").exists()
    after = {p: p.stat().st_mtime_ns for p in figures.rglob("*") if p.is_file()}
    assert after == before, "figures/ must not change"


WARN_NB = GOOD.replace("# %%\nimport json, pathlib", """# %%
from thesislib.sweep import RunSpec, run_grid
from fixtures.toy import ToyConfig, square_run
[r] = run_grid([RunSpec(square_run, ToyConfig(x=3))], executor=EXECUTOR, store=RESULTS_DIR, progress=False)
assert r["y"] == 9
import json, pathlib""")


def test_cache_warnings_reach_the_terminal_of_regenerate(tmp_path, capsys):
    """A result.json that is not UTF-8, met inside a notebook, is moved aside and
    recomputed, and the warning naming it is printed by regenerate, not only kept in the
    executed notebook."""
    nb = tmp_path / "notebooks"
    nb.mkdir()
    (nb / f"{RG.NOTEBOOKS[2]}.py").write_text(WARN_NB)
    results = tmp_path / "res"
    bad = RunStore(results).run_dir(square_run, ToyConfig(x=3)) / "result.json"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"\xff\xfe\x00garbage")
    [o] = RG.regenerate(preset="smoke", chapters=[2], executor="serial", out=tmp_path / "o",
                        build=tmp_path / "b", results=results, notebooks_dir=nb, progress=False)
    assert o.status == "ok", o.message
    printed = capsys.readouterr().out
    assert "[thesislib]   warning: cell" in printed and "UserWarning: corrupt result" in printed
    assert str(bad) in printed
    assert "1 warning(s) above" in printed, printed
    assert json.loads(bad.read_text())["result"]["y"] == 9, "recomputed"
    assert list(bad.parent.glob("result.json.corrupt-*"))


HANG_NB = """# %% tags=["parameters"]
OUT_DIR = "x"
# %%
import os, pathlib, time
from thesislib.sweep import local_pool
pool = local_pool(2)
futures = [pool.submit(time.sleep, 600) for _ in range(2)]
while len(pool._processes) < 2:
    time.sleep(0.05)
pids = [os.getpid(), *pool._processes]
pathlib.Path(os.environ["TL_PIDS"]).write_text(" ".join(map(str, pids)))
time.sleep(600)
"""


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _terminal_signals() -> None:
    """The child starts as from a terminal: SIGINT and SIGTERM at their default disposition
    and unblocked. A child inherits an ignored or blocked signal from the process that
    starts it (here the test runner, whose state earlier tests may have changed), and a
    Python that starts with SIGINT ignored never raises KeyboardInterrupt."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_stops_the_kernel_and_its_workers(tmp_path, sig):
    """SIGINT (Ctrl-C) or SIGTERM to regenerate while a notebook's pool is busy:
    regenerate exits with 130 and the kernel (its own session, out of reach of the
    terminal's Ctrl-C) and its pool workers are gone within seconds."""
    repo = tmp_path / "repo"
    (repo / "notebooks").mkdir(parents=True)
    (repo / "pyproject.toml").write_text("")
    (repo / "notebooks" / f"{RG.NOTEBOOKS[2]}.py").write_text(HANG_NB)
    pid_file = tmp_path / "pids"
    script = (f"import sys; from thesislib import regenerate as RG; RG.REPO_ROOT = __import__('pathlib').Path({str(repo)!r}); "
              "from thesislib.__main__ import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.Popen([sys.executable, "-c", script, "regenerate", "--preset", "smoke", "--chapters", "2",
                             "--executor", "serial", "--no-progress", "--out", str(tmp_path / "o")],
                            env={**os.environ, "TL_PIDS": str(pid_file)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_terminal_signals)
    pids = []
    try:
        deadline = time.time() + 180
        while not pid_file.exists() and time.time() < deadline and proc.poll() is None:
            time.sleep(0.1)
        assert pid_file.exists(), proc.communicate(timeout=10)
        time.sleep(0.2)
        pids = [int(p) for p in pid_file.read_text().split()]
        assert len(pids) == 3 and all(_alive(p) for p in pids)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, err
        assert "interrupted" in err
        deadline = time.time() + 10
        while time.time() < deadline and any(_alive(p) for p in pids):
            time.sleep(0.1)
        left = [p for p in pids if _alive(p)]
        assert not left, f"processes {left} outlived regenerate"
        assert not (tmp_path / "o" / "ch02").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
        for p in pids:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
