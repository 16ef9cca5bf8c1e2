import os

import pytest

from thesislib.results import RunStore, run_name
from thesislib.sweep import (RunSpec, SerialExecutor, SweepError, UnknownExecutorError,
                             grid, make_executor, run_grid)
from thesislib.toy import ToyConfig, square_run


def specs(xs, **kw):
    return [RunSpec(square_run, ToyConfig(x=x, **kw)) for x in xs]


def test_grid_is_the_cartesian_product():
    g = grid(square_run, ToyConfig(), x=[1, 2, 3], seed=[0, 1])
    assert len(g) == 6
    assert {(s.config.x, s.config.seed) for s in g} == {(x, s) for x in (1, 2, 3) for s in (0, 1)}
    assert "seed=0" in g[0].label() and "square_run" in g[0].label()


def test_local_pool_computes_in_order_and_caches(tmp_path):
    store = RunStore(tmp_path)
    out = run_grid(specs([1, 2, 3, 4], sleep=0.2), executor="local", store=store, progress=False)
    assert [r["y"] for r in out] == [1, 4, 9, 16]
    assert all(r["pid"] != os.getpid() for r in out), "the local pool computes in worker processes"
    assert len({r["pid"] for r in out}) == 2, "both cores are used"
    for s in specs([1, 2, 3, 4], sleep=0.2):
        assert store.has(run_name(square_run), s.config)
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
    assert store.has(run_name(square_run), ToyConfig(x=1))
    assert store.has(run_name(square_run), ToyConfig(x=2))


def test_serial_executor(tmp_path):
    out = run_grid(specs([5]), executor="serial", store=tmp_path, progress=False)
    assert out[0]["y"] == 25 and out[0]["pid"] == os.getpid()


def test_unknown_executor():
    with pytest.raises(UnknownExecutorError, match="valid executors are: serial, local, submitit, ray"):
        run_grid(specs([1]), executor="slurmish")
    with pytest.raises(UnknownExecutorError):
        make_executor("nope")


@pytest.mark.parametrize("cluster", ["debug", "local"])
def test_submitit_executor(tmp_path, cluster):
    pool = make_executor("submitit", folder=tmp_path / "jobs", cluster=cluster, timeout_min=5)
    out = run_grid(specs([2, 3]), executor=pool, store=tmp_path / "res", progress=False)
    pool.shutdown()
    assert [r["y"] for r in out] == [4, 9]
    if cluster == "local":
        assert all(r["pid"] != os.getpid() for r in out)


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
