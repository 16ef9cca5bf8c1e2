"""A run's own output goes to run.log beside its result; warnings that matter still show;
a building run through the sweep layer prints nothing on the terminal."""

import dataclasses
import importlib.util
import json
import os
import subprocess
import sys
import warnings

import pytest

from thesislib import runlog, sweep
from thesislib.results import RunStore


def test_output_of_every_kind_goes_to_the_log(tmp_path, capfd):
    log = tmp_path / "run" / runlog.LOG_FILE
    with runlog.output_to(log):
        print("from print")
        print("from sys.stderr", file=sys.stderr)
        os.write(1, b"from file descriptor 1\n")
        subprocess.run([sys.executable, "-c", "import os; os.write(2, b'from a child process\\n')"], check=True)
    print("after the block")
    out, err = capfd.readouterr()
    assert out == "after the block\n" and err == ""
    text = log.read_text()
    for line in ("from print", "from sys.stderr", "from file descriptor 1", "from a child process"):
        assert line in text
    assert text.startswith("==== ") and "run started" in text.splitlines()[0]


def test_a_second_attempt_appends(tmp_path, capfd):
    log = tmp_path / runlog.LOG_FILE
    for attempt in ("first", "second"):
        with runlog.output_to(log):
            print(attempt)
    text = log.read_text()
    assert text.count("run started") == 2 and text.index("first") < text.index("second")


def test_warnings_that_matter_are_shown_and_noise_is_not(tmp_path, capfd):
    log = tmp_path / runlog.LOG_FILE
    with runlog.output_to(log):
        warnings.simplefilter("always")  # the suite's own filters would hide the SyntaxWarning
        warnings.warn("a checkpoint could not be read", RuntimeWarning)
        warnings.warn_explicit("invalid escape sequence '\\ '", SyntaxWarning,
                               "/venv/lib/python3.12/site-packages/pyenergyplus/func.py", 560)
    out, err = capfd.readouterr()
    assert out == ""
    assert "RuntimeWarning: a checkpoint could not be read" in err
    assert "SyntaxWarning" not in err
    text = log.read_text()
    assert "RuntimeWarning: a checkpoint could not be read" in text and "SyntaxWarning" in text


def test_is_noise_only_for_the_listed_package():
    assert runlog.is_noise(SyntaxWarning, "/x/site-packages/pyenergyplus/func.py")
    assert not runlog.is_noise(SyntaxWarning, "/x/site-packages/numpy/core.py")
    assert not runlog.is_noise(RuntimeWarning, "/x/site-packages/pyenergyplus/func.py")


def test_streams_and_descriptors_are_restored_after_an_error(tmp_path, capfd):
    before = sys.stdout, sys.stderr
    with pytest.raises(ValueError, match="inside"):
        with runlog.output_to(tmp_path / runlog.LOG_FILE):
            raise ValueError("inside")
    assert (sys.stdout, sys.stderr) == before
    os.write(1, b"back on the terminal\n")
    assert capfd.readouterr().out == "back on the terminal\n"


@dataclasses.dataclass(frozen=True)
class Chatty:
    words: str = "chatter"


def chatty_run(cfg: Chatty, ctx) -> dict:
    print(cfg.words)
    return {"said": cfg.words}


def test_sweep_runs_write_their_output_to_run_log(tmp_path, capfd):
    [result] = sweep.run_grid([sweep.RunSpec(chatty_run, Chatty())], executor="serial", store=tmp_path,
                              progress=False)
    assert result == {"said": "chatter"}
    out, err = capfd.readouterr()
    assert "chatter" not in out + err
    run_dir = RunStore(tmp_path).run_dir(chatty_run, Chatty())
    assert "chatter" in (run_dir / runlog.LOG_FILE).read_text()
    assert json.loads((run_dir / "result.json").read_text())["result"] == {"said": "chatter"}


# ------------------------------------------------------------------ a real simulator
@dataclasses.dataclass(frozen=True)
class TinyBuilding:
    steps: int = 3


def tiny_building_run(cfg: TinyBuilding, ctx) -> dict:
    """A few steps of the default building (Sinergym's OfficeMedium on EnergyPlus)."""
    import numpy as np

    from thesislib.envs.buildings import make_building

    with make_building("office_mediterranean", days=1, start=(10, 1), workdir=ctx.dir / "eplus") as b:
        b.reset()
        rewards = [b.step(np.zeros(b.action_dim, np.float32))[1] for _ in range(cfg.steps)]
    return {"rewards": rewards}


def test_a_progress_bar_left_open_is_closed_into_the_log(tmp_path, capfd):
    from tqdm import tqdm

    log = tmp_path / runlog.LOG_FILE
    with runlog.output_to(log):
        bar = tqdm(total=10, desc="left open")
        bar.update(10)
    del bar  # a bar still open would draw its last frame here, on the terminal
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert "left open: 100%" in log.read_text()


@pytest.mark.skipif(importlib.util.find_spec("sinergym") is None, reason="needs sinergym and EnergyPlus")
def test_building_runs_print_nothing_on_the_terminal(tmp_path, capfd):
    """Two runs of the default building on a local pool (workers that start, simulate and
    exit): Sinergym's INFO lines and progress bars, and EnergyPlus's own output, land in
    each run's log; the terminal stays quiet (the threshold leaves room for one line)."""
    specs = [sweep.RunSpec(tiny_building_run, TinyBuilding(steps)) for steps in (2, 3)]
    results = sweep.run_grid(specs, executor="local", max_workers=2, store=tmp_path, progress=False)
    assert [len(r["rewards"]) for r in results] == [2, 3]
    out, err = capfd.readouterr()
    assert len(out) + len(err) < 200, (out + err)[:2000]
    for spec in specs:
        log = (RunStore(tmp_path).run_dir(spec.fn, spec.config) / runlog.LOG_FILE).read_text()
        assert "[ENVIRONMENT] (INFO)" in log and "Simulation Progress" in log  # the simulator talked, into the log


def test_progress_redraws_keep_only_their_last_frame(tmp_path, capfd):
    """A bar redrawn with carriage returns leaves one line per bar in the log, not every frame."""
    log = tmp_path / "run.log"
    log.write_bytes(b"earlier attempt\r kept as it was\n")
    start = log.stat().st_size
    with runlog.output_to(log):
        sys.stdout.write("collect:  10%\rcollect:  50%\rcollect: 100%\n")
        sys.stdout.write("a plain line\n")
        sys.stdout.flush()
    text = log.read_bytes().decode()  # bytes: read_text would turn "\r" into "\n"
    assert text.startswith("earlier attempt\r kept as it was\n")  # bytes before the attempt untouched
    tail = text[start:]
    assert "collect: 100%" in tail and "10%" not in tail and "50%" not in tail and "\r" not in tail
    assert "a plain line" in tail and "run started" in tail


def test_the_log_records_events_not_only_output(tmp_path, capfd):
    """started, checkpoint, resumed, finished (with its wall time) and failed (with the error)."""
    from fixtures.toy import ToyConfig, counting_run

    from thesislib.results import RunContext

    log = tmp_path / runlog.LOG_FILE
    ctx = RunContext(dir=tmp_path, name="toy", key="k")
    with runlog.output_to(log):
        ctx.checkpoint({"total": 1.0}, 3)
    assert ctx.resume() is not None
    with pytest.raises(RuntimeError, match="on purpose"):
        with runlog.output_to(log):
            raise RuntimeError("failed on purpose\nsecond line")
    events = [line.split(" ", 2)[2] for line in log.read_text().splitlines() if line.startswith("==== ")]
    assert events[0].startswith("run started (process ")
    assert events[1] == "checkpoint at step 3"
    assert events[2].startswith("run finished (") and events[2].endswith(" s)")
    assert events[3] == "resumed from the checkpoint at step 3"
    assert events[4].startswith("run started")
    assert events[5].startswith("run failed: RuntimeError: failed on purpose (")  # its first line only
    assert len(events) == 6
    assert ToyConfig and counting_run  # the fixtures the sweep tests run through the same log
