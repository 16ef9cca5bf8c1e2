import json
import os
import signal
import subprocess
import sys
import time

import pytest

from thesislib import results as R
from thesislib.results import NonFiniteError, RunStore, cached_run, run_key
from thesislib.toy import ToyConfig, counting_run, square_run


def test_cache_hit_and_miss(tmp_path):
    store = RunStore(tmp_path)
    calls = []

    def fn(cfg, ctx):
        calls.append(cfg)
        return square_run(cfg)

    assert store.run(fn, ToyConfig(x=3), name="sq")["y"] == 9
    assert store.run(fn, ToyConfig(x=3), name="sq")["y"] == 9
    assert len(calls) == 1, "same config must be served from the cache"
    assert store.run(fn, ToyConfig(x=4), name="sq")["y"] == 16
    assert len(calls) == 2, "a changed config must be recomputed"
    store.run(fn, ToyConfig(x=3), name="sq", force=True)
    assert len(calls) == 3, "force=True recomputes"


def test_key_depends_on_name_config_and_version(monkeypatch):
    k = run_key("a", ToyConfig())
    assert k == run_key("a", ToyConfig())
    assert k != run_key("b", ToyConfig())
    assert k != run_key("a", ToyConfig(seed=1))
    monkeypatch.setattr(R, "__version__", "9.9.9")
    assert k != run_key("a", ToyConfig())


def test_result_and_config_files(tmp_path):
    store = RunStore(tmp_path)
    cached_run(square_run, ToyConfig(x=2), store=store)
    d = store.run_dir(R.run_name(square_run), ToyConfig(x=2))
    record = json.loads((d / "result.json").read_text())
    assert record["result"]["y"] == 4 and record["version"]
    assert json.loads((d / "config.json").read_text())["config"]["x"] == 2
    assert not list(d.glob(".*.tmp")), "no temporary files left behind"


def test_half_written_temp_file_is_not_a_result(tmp_path):
    store = RunStore(tmp_path)
    d = store.run_dir("sq", ToyConfig())
    d.mkdir(parents=True)
    (d / ".result.json.abc.tmp").write_text('{"result": {"y": 12')  # a write cut short
    assert store.load("sq", ToyConfig()) is None
    assert store.run(square_run, ToyConfig(), name="sq")["y"] == 1


def test_corrupt_result_is_moved_aside_not_lost(tmp_path):
    store = RunStore(tmp_path)
    d = store.run_dir("sq", ToyConfig())
    d.mkdir(parents=True)
    (d / "result.json").write_text("{not json")
    with pytest.warns(UserWarning, match="corrupt result"):
        assert store.load("sq", ToyConfig()) is None
    kept = list(d.glob("result.json.corrupt-*"))
    assert len(kept) == 1 and kept[0].read_text() == "{not json"


def test_failed_run_stores_nothing_and_force_keeps_old_result(tmp_path):
    store = RunStore(tmp_path)
    with pytest.raises(RuntimeError, match="on purpose"):
        store.run(square_run, ToyConfig(fail=True), name="sq")
    assert not store.has("sq", ToyConfig(fail=True))

    store.run(square_run, ToyConfig(x=5), name="sq5")

    def broken(cfg, ctx):
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        store.run(broken, ToyConfig(x=5), name="sq5", force=True)
    assert store.load("sq5", ToyConfig(x=5))["y"] == 25, "a failed forced re-run must not erase the result"


def test_nan_raises_clear_error_and_keeps_checkpoint(tmp_path):
    store = RunStore(tmp_path)
    cfg = ToyConfig(steps=6, nan_at=3)
    with pytest.raises(NonFiniteError, match=r"toy loss became nan at step 3 .*checkpoint is kept"):
        store.run(counting_run, cfg)
    assert not store.has(R.run_name(counting_run), cfg)
    assert (store.run_dir(R.run_name(counting_run), cfg) / "checkpoint.pt").exists()


def test_killed_run_resumes_from_checkpoint(tmp_path):
    """Kill a run with SIGKILL part-way, then ask for it again: it resumes."""
    steps, sleep = 40, 0.05
    cfg = ToyConfig(steps=steps, sleep=sleep)
    store = RunStore(tmp_path)
    ckpt = store.run_dir(R.run_name(counting_run), cfg) / "checkpoint.pt"
    proc = subprocess.Popen([sys.executable, "-m", "thesislib.toy", str(tmp_path), str(steps), str(sleep)])
    deadline = time.time() + 60
    while not ckpt.exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert ckpt.exists() and not store.has(R.run_name(counting_run), cfg)
    res = store.run(counting_run, cfg)
    assert res["resumed_from"] > 0, "the second run must start from the checkpoint"
    assert res["visited"] == list(range(steps)), "every step done exactly once overall"
    assert res["total"] == steps * cfg.x
    assert not ckpt.exists(), "a finished run supersedes its checkpoint"


def test_result_must_be_a_dict(tmp_path):
    with pytest.raises(TypeError, match="must return a dict"):
        cached_run(lambda c, ctx: 3, ToyConfig(), store=tmp_path, name="bad")


def test_unstorable_config_is_rejected(tmp_path):
    with pytest.raises(TypeError, match="cannot store"):
        run_key("x", {"f": object()})
