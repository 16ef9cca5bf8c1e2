import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from thesislib import sweep as S
from thesislib.results import RunStore
from thesislib.sweep import (RunSpec, SerialExecutor, SweepError, UnknownExecutorError,
                             grid, make_executor, run_grid)
from fixtures.toy import ToyConfig, square_run


def specs(xs, **kw):
    return [RunSpec(square_run, ToyConfig(x=x, **kw)) for x in xs]


def test_grid_is_the_cartesian_product():
    g = grid(square_run, ToyConfig(), x=[1, 2, 3], seed=[0, 1])
    assert len(g) == 6
    assert {(s.config.x, s.config.seed) for s in g} == {(x, s) for x in (1, 2, 3) for s in (0, 1)}
    assert "seed=0" in g[0].label() and "square_run" in g[0].label()


@dataclasses.dataclass(frozen=True)
class BarrierConfig:
    folder: str
    i: int
    parties: int


def barrier_run(cfg, ctx):
    """Checks in, then waits (up to 60 s) until ``parties`` distinct processes have."""
    folder = Path(cfg.folder)
    (folder / f"{os.getpid()}.pid").touch()
    deadline = time.time() + 60
    while len(list(folder.glob("*.pid"))) < cfg.parties and time.time() < deadline:
        time.sleep(0.02)
    return {"pid": os.getpid(), "i": cfg.i}


def test_local_pool_runs_in_parallel_workers(tmp_path):
    """With two workers asked for, two runs are computed at the same time by two
    processes (each waits for the other): exactly two worker PIDs on any machine."""
    (tmp_path / "pids").mkdir()
    todo = [RunSpec(barrier_run, BarrierConfig(str(tmp_path / "pids"), i, 2)) for i in range(4)]
    out = run_grid(todo, executor="local", store=tmp_path / "res", progress=False, max_workers=2)
    assert [r["i"] for r in out] == [0, 1, 2, 3]
    pids = {r["pid"] for r in out}
    assert os.getpid() not in pids, "the local pool computes in worker processes"
    assert len(pids) == 2, f"two workers must share the runs, got {pids}"


def test_local_pool_computes_in_order_and_caches(tmp_path):
    store = RunStore(tmp_path)
    out = run_grid(specs([1, 2, 3, 4], sleep=0.2), executor="local", store=store, progress=False)
    assert [r["y"] for r in out] == [1, 4, 9, 16]
    assert all(r["pid"] != os.getpid() for r in out), "the local pool computes in worker processes"
    for s in specs([1, 2, 3, 4], sleep=0.2):
        assert store.has(square_run, s.config)
    # second call: served from the store without computing (a failing executor proves it)
    class Refuse(SerialExecutor):
        def submit(self, *a, **k):
            raise AssertionError("nothing should be computed")
    again = run_grid(specs([1, 2, 3, 4], sleep=0.2), executor=Refuse(), store=store, progress=False)
    assert [r["y"] for r in again] == [1, 4, 9, 16]


def test_failures_are_reported_and_the_rest_cached(tmp_path):
    store = RunStore(tmp_path)
    todo = specs([1, 2]) + [RunSpec(square_run, ToyConfig(x=7, fail=True))]
    with pytest.raises(SweepError, match=r"(?s)1 run\(s\) failed.*x=7.*failed on purpose"):
        run_grid(todo, executor="local", store=store, progress=False)
    assert store.has(square_run, ToyConfig(x=1))
    assert store.has(square_run, ToyConfig(x=2))


def test_serial_executor(tmp_path):
    out = run_grid(specs([5]), executor="serial", store=tmp_path, progress=False)
    assert out[0]["y"] == 25 and out[0]["pid"] == os.getpid()


def test_compute_seconds_count_every_returned_run_once(tmp_path, monkeypatch):
    """What the runs took to make, cached or not: a cache read adds nothing new, a new run adds its time."""
    import json

    monkeypatch.setattr(S, "_COMPUTE", {})
    run_grid(specs([1, 2]), executor="serial", store=tmp_path, progress=False)
    made = [json.loads(p.read_text())["wall_time_s"] for p in tmp_path.glob("*/*/result.json")]
    assert len(made) == 2 and S.compute_seconds() == pytest.approx(sum(made))
    run_grid(specs([1, 2]), executor="serial", store=tmp_path, progress=False)  # all cached: no double count
    assert S.compute_seconds() == pytest.approx(sum(made))
    monkeypatch.setattr(S, "_COMPUTE", {})
    run_grid(specs([2]), executor="serial", store=tmp_path, progress=False)  # a fresh process reads the cache
    assert 0 < S.compute_seconds() <= sum(made)


def test_unknown_executor():
    with pytest.raises(UnknownExecutorError, match="valid executors are: serial, local, submitit, ray"):
        run_grid(specs([1]), executor="slurmish")
    with pytest.raises(UnknownExecutorError):
        make_executor("nope")


@pytest.mark.parametrize("cluster", ["debug", "local"])
def test_submitit_executor(tmp_path, cluster):
    pool = make_executor("submitit", folder=tmp_path / "jobs", cluster=cluster, timeout_min=7,
                         slurm_partition="gpu", gpus_per_node=0, mem_gb=1, cpus_per_task=1)
    out = run_grid(specs([2, 3]), executor=pool, store=tmp_path / "res", progress=False)
    pool.shutdown()
    assert [r["y"] for r in out] == [4, 9]
    assert pool._executor.cluster == cluster
    if cluster == "local":
        assert all(r["pid"] != os.getpid() for r in out)
        assert pool._executor._executor.parameters["timeout_min"] == 7, "the time limit reaches submitit"


def test_submitit_without_slurm_is_an_error_not_a_local_fallback(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no sbatch here
    with pytest.raises(S.SlurmUnavailableError, match=r"no Slurm.*--slurm-cluster local"):
        make_executor("submitit", folder=tmp_path / "jobs", timeout_min=60)
    with pytest.raises(S.SlurmUnavailableError):
        make_executor("submitit", folder=tmp_path / "jobs", cluster="slurm", timeout_min=60)
    assert not (tmp_path / "jobs").exists(), "nothing was submitted anywhere"


def test_slurm_needs_a_time_limit(tmp_path, monkeypatch):
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "sbatch").write_text("#!/bin/sh\nexit 1\n")
    (fake / "sbatch").chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}{os.environ['PATH']}")
    with pytest.raises(ValueError, match=r"--slurm-time MINUTES"):
        make_executor("submitit", folder=tmp_path / "jobs", slurm_partition="gpu")


@pytest.mark.parametrize("options, message", [
    ({"slurm_partitoin": "gpu"}, "unknown submitit option 'slurm_partitoin'; valid options are: cluster,"),
    ({"timeout_min": "60"}, "'timeout_min' must be int"),
    ({"timeout_min": 0}, "must be positive"),
    ({"gpus_per_node": True}, "'gpus_per_node' must be int"),
    ({"cluster": "kubernetes"}, "valid clusters are: slurm, local, debug"),
])
def test_bad_submitit_options_are_named(options, message, tmp_path):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        make_executor("submitit", folder=tmp_path, **options)


def test_slurm_options_are_refused_by_local_executors():
    with pytest.raises(ValueError, match="takes no options.*--executor submitit"):
        make_executor("local", slurm_partition="gpu")


def _blas_probe():
    import torch

    return {"pid": os.getpid(), "blas": S.blas_threads(), "torch": torch.get_num_threads(),
            "omp": os.environ.get("OMP_NUM_THREADS")}


needs_threads = pytest.mark.skipif(
    (os.cpu_count() or 1) < 2 or S.blas_threads() is None,
    reason="one core (1 BLAS thread is the default) or no OpenBLAS found to ask")


@needs_threads
def test_local_pool_workers_run_one_blas_thread(monkeypatch):
    """The variables are in the worker's environment before numpy loads, so its OpenBLAS
    starts with 1 thread (setting them after the import, as before, left it at the core
    count), and torch uses 1 thread; the parent's environment is left as it was."""
    for var in S.THREAD_VARS:  # a parent without limits (the test runner may set them)
        monkeypatch.delenv(var, raising=False)
    with S.local_pool(2) as pool:
        probes = [pool.submit(_blas_probe).result(timeout=120) for _ in range(2)]
    assert all(p["blas"] == 1 for p in probes), probes
    assert all(p["torch"] == 1 and p["omp"] == "1" for p in probes), probes
    assert all(v not in os.environ for v in S.THREAD_VARS), "the parent's environment is unchanged"


@needs_threads
def test_limit_threads_after_numpy_is_loaded():
    """For workers started by others (submitit, Ray), numpy is loaded before the run:
    the loaded OpenBLAS is told directly."""
    code = ("import numpy\nfrom thesislib import sweep as S\nb = S.blas_threads()\n"
            "S._limit_threads()\nprint(b, S.blas_threads())")
    env = {k: v for k, v in os.environ.items() if k not in S.THREAD_VARS}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    before, after = map(int, out.stdout.split())
    assert before > 1 and after == 1, out


ORPHAN_PARENT = textwrap.dedent("""
    import os, sys, time
    from thesislib.sweep import local_pool
    pool = local_pool(2)
    futures = [pool.submit(time.sleep, 600) for _ in range(2)]
    pids = sorted(pool._processes)
    deadline = time.time() + 120
    while len(pids) < 2 and time.time() < deadline:
        time.sleep(0.05)
        pids = sorted(pool._processes)
    print(" ".join(map(str, pids)), flush=True)
    time.sleep(600)
""")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_exit_when_their_parent_is_killed():
    """SIGKILL the process that made a local pool while its workers are busy: the
    workers end by themselves within a few seconds (they used to live on, ~700 MB each)."""
    parent = subprocess.Popen([sys.executable, "-c", ORPHAN_PARENT], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2
        deadline = time.time() + 120  # the workers are busy once they have started
        while time.time() < deadline and not all(_alive(p) for p in pids):
            time.sleep(0.1)
        time.sleep(1.0)
        assert all(_alive(p) for p in pids)
    finally:
        parent.kill()
        parent.wait()
    deadline = time.time() + 10 * S.PARENT_POLL_S + 5
    while time.time() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    left = [p for p in pids if _alive(p)]
    for p in left:  # do not leave them behind if the test fails
        os.kill(p, signal.SIGKILL)
    assert not left, f"workers {left} outlived their parent"


def test_ray_executor(tmp_path):
    ray = pytest.importorskip("ray")
    pool = make_executor("ray", num_cpus=2)
    try:
        out = run_grid(specs([3, 4]), executor=pool, store=tmp_path, progress=False)
    finally:
        pool.shutdown()
    assert [r["y"] for r in out] == [9, 16]
    assert all(r["pid"] != os.getpid() for r in out)
    assert not ray.is_initialized()


def test_serial_runs_compute_with_one_thread_like_pool_workers(tmp_path):
    """The serial executor runs in the caller's process: each run is held to one torch
    (and OpenBLAS) thread, as a local-pool worker is, and the caller's counts come back."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        blas = S.blas_threads()
        out = run_grid([RunSpec(_threads_run, _ThreadsConfig())], executor="serial", store=tmp_path,
                       progress=False)[0]
        assert out["torch"] == 1
        if blas is not None:
            assert out["blas"] == 1
            assert S.blas_threads() == blas, "the caller's BLAS thread count is restored"
        assert torch.get_num_threads() == 2, "the caller's torch thread count is restored"
    finally:
        torch.set_num_threads(before)


@dataclasses.dataclass(frozen=True)
class _ThreadsConfig:
    tag: str = "threads"


def _threads_run(cfg: _ThreadsConfig, ctx) -> dict:
    import torch

    return {"torch": torch.get_num_threads(), "blas": S.blas_threads()}
