"""Progress per run through the sweep layer (issue 13, item 5): runs done/total, the run
that finished and the one running, elapsed and ETA, in Jupyter (a bar) and on the
terminal of ``regenerate`` (lines printed from the kernel's progress events)."""

import dataclasses
import io
import json

import pytest

from thesislib import regenerate as RG
from thesislib import sweep as S


@dataclasses.dataclass(frozen=True)
class FakeConfig:
    method: str = "FB"
    seed: int = 0
    steps: int = 10


def fake_run(cfg: FakeConfig, ctx=None) -> dict:
    if cfg.method == "broken":
        raise RuntimeError("this run fails on purpose")
    return {"value": cfg.seed * 10 + len(cfg.method)}


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _events(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_format_duration():
    assert [S.format_duration(s) for s in (None, 0, 42.4, 61, 245, 3600, 7385)] == \
        ["?", "0 s", "42 s", "1 min 01 s", "4 min 05 s", "1 h 00 min", "2 h 03 min"]


def test_labels_name_the_fields_that_vary_in_the_grid():
    specs = S.grid(fake_run, FakeConfig(), method=["FB", "VC-FB"], seed=[0, 1])
    assert S.run_labels(specs) == ["fake_run method='FB', seed=0", "fake_run method='FB', seed=1",
                                   "fake_run method='VC-FB', seed=0", "fake_run method='VC-FB', seed=1"]
    assert S.run_labels(specs[:1]) == ["fake_run"]  # nothing varies
    long = [S.RunSpec(fake_run, {"x": "y" * 500})]
    assert len(S.run_labels(long)[0]) == S.LABEL_CHARS and S.run_labels(long)[0].endswith("...")


def test_reporter_counts_cached_runs_and_gives_elapsed_eta_and_the_current_run(tmp_path):
    clock, sink = FakeClock(), tmp_path / "progress.jsonl"
    p = S.RunProgress(5, cached=1, desc="fake runs", slots=2, sink=sink, clock=clock)
    for key in "abcd":
        p.started(key, f"run {key}")
    assert p.running() == ["run a", "run b"]  # two workers: the first two unfinished
    assert p.eta() is None  # no run computed yet
    clock.now += 30
    p.finished("a")
    clock.now += 30
    p.finished("c", ok=False)
    clock.now += 60
    p.tick()
    p.finished("b")
    p.finished("d")
    p.close()
    start, first, second, tick, third, fourth, end = _events(sink)
    assert S.format_progress(start) == "fake runs: 5 run(s), 1 cached, 4 to compute, 2 at a time"
    assert S.format_progress(first) == ("fake runs: 2/5 runs (1 cached), elapsed 30 s, ETA 1 min 30 s; "
                                        "finished run a; running run b (+1 more)")
    assert (first["done"], first["total"], first["running"]) == (2, 5, ["run b", "run c"])
    assert S.format_progress(second) == ("fake runs: 3/5 runs (1 cached, 1 failed), elapsed 1 min 00 s, "
                                         "ETA 1 min 00 s; failed run c; running run b (+1 more)")
    assert S.format_progress(tick) == ("fake runs: 3/5 runs (1 cached, 1 failed), elapsed 2 min 00 s, "
                                       "ETA 2 min 00 s; running run b (+1 more)")
    assert second["running"] == ["run b", "run d"]  # c finished first: d takes its worker
    assert S.format_progress(fourth).endswith("ETA 0 s; finished run d")
    assert S.format_progress(end) == "fake runs: 5/5 runs (1 cached, 1 failed) in 2 min 00 s"


def test_without_a_worker_count_the_runs_are_running_or_queued():
    clock = FakeClock()
    p = S.RunProgress(3, desc="slurm runs", slots=None, clock=clock)
    for key in range(3):
        p.started(key, f"run {key}")
    clock.now += 10
    p.finished(1)
    event = p.snapshot("tick")
    assert S.format_progress(event) == ("slurm runs: 1/3 runs, elapsed 10 s, ETA 20 s; "
                                        "running or queued run 0 (+1 more)")


def test_run_grid_reports_every_run_serially_and_from_the_cache(tmp_path, monkeypatch):
    sink = tmp_path / "progress.jsonl"
    monkeypatch.setenv(S.PROGRESS_ENV, str(sink))
    specs = S.grid(fake_run, FakeConfig(), seed=[0, 1, 2])
    results = S.run_grid(specs, executor="serial", store=tmp_path / "res", progress=False, desc="fake runs")
    assert [r["value"] for r in results] == [2, 12, 22]
    events = _events(sink)
    assert [e["event"] for e in events] == ["start", "finish", "finish", "finish", "end"]
    assert [e["last"] for e in events[1:4]] == ["fake_run seed=0", "fake_run seed=1", "fake_run seed=2"]
    assert [e["done"] for e in events] == [0, 1, 2, 3, 3]
    # serially the run being computed is exact: the next one while the previous finishes
    assert events[1]["running"] == [] and all(e["total"] == 3 for e in events)

    sink.write_text("")
    S.run_grid(specs, executor="serial", store=tmp_path / "res", progress=False, desc="fake runs")
    assert [S.format_progress(e) for e in _events(sink)] == ["fake runs: 3/3 run(s) cached",
                                                             "fake runs: 3/3 runs (3 cached) in 0 s"]


def test_run_grid_reports_a_failed_run_and_still_raises(tmp_path, monkeypatch):
    sink = tmp_path / "progress.jsonl"
    monkeypatch.setenv(S.PROGRESS_ENV, str(sink))
    specs = S.grid(fake_run, FakeConfig(), method=["FB", "broken"])
    with pytest.raises(S.SweepError, match="this run fails on purpose"):
        S.run_grid(specs, executor="serial", store=tmp_path / "res", progress=False)
    *_, failed, end = _events(sink)
    assert failed["ok"] is False and failed["last"] == "fake_run method='broken'"
    assert S.format_progress(end).startswith("runs: 2/2 runs (1 failed)")


def test_run_grid_bar_shows_runs_done_of_total_with_the_cached_ones(tmp_path, capsys):
    specs = S.grid(fake_run, FakeConfig(), seed=[0, 1, 2])
    S.run_grid(specs[:1], executor="serial", store=tmp_path / "res", progress=False)
    bars = []
    real = S.RunProgress

    class Recording(real):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            bars.append(self._bar)

    S.RunProgress = Recording
    try:
        S.run_grid(specs, executor="serial", store=tmp_path / "res", progress=True, desc="fake runs")
    finally:
        S.RunProgress = real
    [bar] = bars
    assert (bar.n, bar.total) == (3, 3) and bar.initial == 1  # the cached run counts as done
    err = capsys.readouterr().err
    assert "fake runs |" in err and "3/3 runs, elapsed" in err and "running fake_run seed=1" in err


def test_regenerate_echo_prints_each_event_as_a_line(tmp_path):
    sink, out = tmp_path / "p.jsonl", io.StringIO()
    sink.write_text("")
    clock = FakeClock()
    with RG.ProgressEcho(sink, out, poll_s=0.01) as echo:
        p = S.RunProgress(2, desc="building runs", slots=1, sink=sink, clock=clock)
        p.started(0, "pearl_run seed=0")
        p.started(1, "pearl_run seed=1")
        clock.now += 90
        p.finished(0)
        with open(sink, "a") as fh:
            fh.write('{"event": "finish", "desc": "half a li')  # being written: read next time
        echo.poll()
        lines = out.getvalue().splitlines()
        assert lines == ["[thesislib]   building runs: 2 run(s), 0 cached, 2 to compute, 1 at a time",
                         "[thesislib]   building runs: 1/2 runs, elapsed 1 min 30 s, ETA 1 min 30 s; "
                         "finished pearl_run seed=0; running pearl_run seed=1"]
        with open(sink, "a") as fh:
            fh.write('ne"}\n')  # the rest of the line: not an event, skipped
        clock.now += 60
        p.tick()
        p.close()  # interrupted: the end says how far it got
    assert out.getvalue().splitlines()[2:] == [
        "[thesislib]   building runs: 1/2 runs, elapsed 2 min 30 s, ETA 2 min 30 s; running pearl_run seed=1",
        "[thesislib]   building runs: stopped at 1/2 runs after 2 min 30 s"]


GRID_NB = '''# %% [markdown]
# A fake chapter with one sweep
# %% tags=["parameters"]
PRESET = "smoke"
DEVICE = "auto"
EXECUTOR = "serial"
EXECUTOR_OPTIONS = {}
OUT_DIR = None
RESULTS_DIR = None
PROGRESS = True
# %%
import pathlib
from thesislib.sweep import grid, run_grid
from fixtures.toy import ToyConfig, square_run
results = run_grid(grid(square_run, ToyConfig(), x=[1.0, 2.0]), executor="serial", store=RESULTS_DIR,
                   progress=PROGRESS, desc="toy runs")
pathlib.Path(OUT_DIR).mkdir(parents=True, exist_ok=True)
'''


@pytest.mark.notebook
def test_regenerate_prints_the_kernels_runs_on_its_terminal(tmp_path):
    import os

    nb = tmp_path / "notebooks"
    nb.mkdir()
    (nb / f"{RG.NOTEBOOKS[2]}.py").write_text(GRID_NB)
    out = io.StringIO()
    [o] = RG.regenerate(preset="smoke", chapters=[2], executor="serial", out=tmp_path / "o",
                        build=tmp_path / "b", results=tmp_path / "r", notebooks_dir=nb, progress=False,
                        stream=out)
    assert o.status == "ok", o.message
    text = out.getvalue()
    assert "the .py of the jupytext pair is what runs" in text
    assert "[thesislib]   toy runs: 2 run(s), 0 cached, 2 to compute" in text
    assert "[thesislib]   toy runs: 1/2 runs, elapsed" in text and "finished square_run x=1.0" in text
    assert "[thesislib]   toy runs: 2/2 runs, elapsed" in text and "finished square_run x=2.0" in text
    assert " runs in " not in text  # the end of a completed sweep is not said twice
    assert S.PROGRESS_ENV not in os.environ
