"""Sweeps: run grids of run-configs on an existing engine.

Notebooks only ask for results (:func:`run_grid`); the executor decides where they are
computed:

``serial``    in this process (debugging; what ``local`` falls back to for one run)
``local``     a process pool on this machine, one worker per core (the default)
``submitit``  Slurm through `submitit <https://github.com/facebookincubator/submitit>`_;
              ``cluster="local"``/``"debug"`` run submitit's own local executors
``ray``       a Ray cluster (``RAY_ADDRESS``), or a local Ray instance if none is set

Every worker computes through :func:`thesislib.results.cached_run`, so finished runs are
stored in the shared results root and a re-run of the sweep only computes what is missing.
The results root must therefore be visible to every worker (a shared filesystem on a
cluster).
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import itertools
import multiprocessing
import os
import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from .results import RunStore, cached_run, run_name

EXECUTORS = ("serial", "local", "submitit", "ray")


class UnknownExecutorError(ValueError):
    pass


class SweepError(RuntimeError):
    """Some runs of a sweep failed; the others finished and are cached."""

    def __init__(self, failures: list[tuple["RunSpec", BaseException]]):
        self.failures = failures
        lines = [f"  - {s.label()}: {type(e).__name__}: {e}" for s, e in failures]
        super().__init__(f"{len(failures)} run(s) failed (the others are cached):\n" + "\n".join(lines))


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: a module-level function and its config."""

    fn: Callable
    config: Any
    name: str | None = None

    def label(self) -> str:
        text = f"{self.name or run_name(self.fn)} {self.config!r}"
        return text if len(text) <= 300 else text[:297] + "..."


def grid(fn: Callable, base: Any, *, name: str | None = None, **axes: Iterable) -> list[RunSpec]:
    """The Cartesian product of ``axes`` (dataclass field -> values) applied to ``base``.

    >>> grid(train, TrainConfig(), method=["FB", "VC-FB"], seed=[0, 1])  # doctest: +SKIP
    """
    keys = list(axes)
    specs = []
    for values in itertools.product(*(list(axes[k]) for k in keys)):
        specs.append(RunSpec(fn, dataclasses.replace(base, **dict(zip(keys, values))), name))
    return specs


def _limit_threads() -> None:
    """One BLAS/torch thread per worker: workers already use every core between them."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def execute(spec: RunSpec, root: str, limit_threads: bool = False) -> dict:
    """Worker entry point: compute (or load) one run into the results root."""
    if limit_threads:
        _limit_threads()
    return cached_run(spec.fn, spec.config, store=root, name=spec.name)


# --------------------------------------------------------------------------------------
# Executors (all expose ``submit(fn, *args) -> concurrent.futures.Future``)
# --------------------------------------------------------------------------------------
class SerialExecutor(cf.Executor):
    """Runs each call immediately in the calling process."""

    def submit(self, fn, /, *args, **kwargs):
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as err:  # noqa: BLE001 - handed to the caller via the future
            fut.set_exception(err)
        return fut


class SubmititExecutor(cf.Executor):
    """concurrent.futures facade over ``submitit.AutoExecutor``.

    ``cluster=None`` lets submitit pick Slurm when available; ``"local"`` runs jobs as
    local subprocesses and ``"debug"`` runs them in this process (both for testing).
    Extra keyword arguments go to ``update_parameters`` (e.g. ``slurm_partition``,
    ``timeout_min``, ``gpus_per_node``).
    """

    def __init__(self, folder: str | os.PathLike, cluster: str | None = None, **parameters):
        import submitit

        self._executor = submitit.AutoExecutor(folder=str(folder), cluster=cluster)
        if parameters:
            self._executor.update_parameters(**parameters)
        self._waiters = cf.ThreadPoolExecutor(max_workers=32)

    def submit(self, fn, /, *args, **kwargs):
        job = self._executor.submit(fn, *args, **kwargs)
        return self._waiters.submit(job.result)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._waiters.shutdown(wait=wait, cancel_futures=cancel_futures)


class RayExecutor(cf.Executor):
    """concurrent.futures facade over Ray tasks (one CPU each unless told otherwise)."""

    _lock = threading.Lock()

    def __init__(self, address: str | None = None, num_cpus_per_task: float = 1,
                 num_gpus_per_task: float = 0, **init_kwargs):
        import ray

        with self._lock:
            if not ray.is_initialized():
                address = address or os.environ.get("RAY_ADDRESS")
                init_kwargs.setdefault("include_dashboard", False)
                init_kwargs.setdefault("log_to_driver", False)
                ray.init(address=address, **init_kwargs)
                self._owns_ray = True
            else:
                self._owns_ray = False
        self._ray = ray
        self._options = {"num_cpus": num_cpus_per_task, "num_gpus": num_gpus_per_task}

    def submit(self, fn, /, *args, **kwargs):
        remote = self._ray.remote(fn).options(**self._options)
        return remote.remote(*args, **kwargs).future()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if self._owns_ray:
            self._ray.shutdown()


def make_executor(kind: str = "local", *, max_workers: int | None = None,
                  folder: str | os.PathLike | None = None, **kwargs) -> cf.Executor:
    """Build the executor called ``kind`` (one of :data:`EXECUTORS`)."""
    if kind == "serial":
        return SerialExecutor()
    if kind == "local":
        return cf.ProcessPoolExecutor(
            max_workers=max_workers or os.cpu_count() or 1,
            mp_context=multiprocessing.get_context("spawn"),
        )
    if kind == "submitit":
        return SubmititExecutor(folder or Path("results") / "submitit", **kwargs)
    if kind == "ray":
        return RayExecutor(**kwargs)
    raise UnknownExecutorError(f"unknown executor {kind!r}; valid executors are: {', '.join(EXECUTORS)}")


def run_grid(specs: Sequence[RunSpec], *, executor: str | cf.Executor = "local",
             store: RunStore | str | os.PathLike | None = None, progress: bool = True,
             max_workers: int | None = None, desc: str = "runs") -> list[dict]:
    """Results of ``specs``, in order, computing the missing ones on ``executor``.

    Finished runs are read from the store without touching the executor. If some runs
    fail, the rest still complete (and are cached) before :class:`SweepError` is raised.
    """
    if isinstance(executor, str) and executor not in EXECUTORS:
        raise UnknownExecutorError(
            f"unknown executor {executor!r}; valid executors are: {', '.join(EXECUTORS)}")
    store = store if isinstance(store, RunStore) else RunStore(store)
    results: list[dict | None] = [store.load(s.name or run_name(s.fn), s.config) for s in specs]
    todo = [i for i, r in enumerate(results) if r is None]
    if not todo:
        return results  # type: ignore[return-value]

    owned = isinstance(executor, str)
    if owned and executor == "local" and (len(todo) == 1 or (max_workers or os.cpu_count() or 1) == 1):
        executor = "serial"  # no point paying for a process pool
    pool = make_executor(executor, max_workers=max_workers) if owned else executor
    limit = not isinstance(pool, SerialExecutor)
    failures: list[tuple[RunSpec, BaseException]] = []
    try:
        futures = {pool.submit(execute, specs[i], str(store.root), limit): i for i in todo}
        bar = _progress(len(futures), desc, progress)
        for fut in cf.as_completed(futures):
            i = futures[fut]
            try:
                results[i] = fut.result()
            except Exception as err:  # noqa: BLE001 - collected and re-raised below
                failures.append((specs[i], err))
            bar.update(1)
        bar.close()
    finally:
        if owned:
            pool.shutdown()
    if failures:
        raise SweepError(failures)
    return results  # type: ignore[return-value]


def _progress(total: int, desc: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, disable=not enabled, leave=False)
