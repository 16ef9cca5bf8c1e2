"""Sweeps: run grids of run-configs on an existing engine.

Notebooks only ask for results (:func:`run_grid`); the executor decides where they are
computed:

``serial``    in this process (debugging; what ``local`` falls back to for one run)
``local``     a process pool on this machine, one worker per core (the default)
``submitit``  Slurm through `submitit <https://github.com/facebookincubator/submitit>`_
              (an error where there is no Slurm); ``cluster="local"``/``"debug"`` run
              submitit's own local executors, only when asked for
``ray``       a Ray cluster (``RAY_ADDRESS``), or a local Ray instance if none is set

Workers of the ``local`` pool start with one BLAS/OpenMP thread each (the variables are
in their environment before they import numpy or torch: the workers use every core
between them) and exit by themselves when the process that made the pool dies, so a
killed notebook or ``regenerate`` leaves no workers behind.

Every worker computes through :func:`thesislib.results.cached_run`, so finished runs are
stored in the shared results root and a re-run of the sweep only computes what is missing.
What a run prints (a simulator's logs included) goes to ``run.log`` beside its result
(:mod:`thesislib.runlog`), not to the notebook or the terminal.
The results root must therefore be visible to every worker (a shared filesystem on a
cluster).

Progress is per run (:class:`RunProgress`): runs done/total (cached ones counted as
done), the run that finished and the one running, elapsed time and ETA. In Jupyter it is
a bar under the cell; under ``regenerate`` the kernel appends the same events to the
file named by ``$THESISLIB_PROGRESS_FILE`` (:data:`PROGRESS_ENV`) and ``regenerate``
prints a line for each on its terminal (:func:`format_progress`), so every chapter's
sweeps show their progress without the notebooks doing anything.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import dataclasses
import itertools
import json
import multiprocessing
import multiprocessing.context
import os
import shutil
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from .results import RunStore, cached_run, run_name
from .runlog import LOG_FILE, output_to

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


#: Variables that fix the thread count of OpenMP, MKL, OpenBLAS, Accelerate and numexpr;
#: read once, when each library loads.
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
               "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
#: How often (seconds) a local-pool worker checks that the process that started it lives.
PARENT_POLL_S = 0.5

_OPENBLAS_GET = ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_", "openblas_get_num_threads")
_OPENBLAS_SET = ("scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_", "openblas_set_num_threads")


def _openblas_libraries() -> list[ctypes.CDLL]:
    """The OpenBLAS builds loaded in this process (numpy's, scipy's, ...); Linux only."""
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({line.split()[-1] for line in fh if "openblas" in line.lower() and "/" in line})
    except OSError:
        return []
    libs = []
    for path in paths:
        try:
            libs.append(ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY))
        except OSError:
            continue
    return libs


def _get_blas_threads(lib) -> int | None:
    for sym in _OPENBLAS_GET:
        fn = getattr(lib, sym, None)
        if fn is not None:
            return int(fn())
    return None


def _set_blas_threads(lib, n: int) -> None:
    for sym in _OPENBLAS_SET:
        fn = getattr(lib, sym, None)
        if fn is not None:
            fn(n)
            return


def blas_threads() -> int | None:
    """The largest thread count of the OpenBLAS libraries loaded here (None: none found)."""
    counts = [n for n in map(_get_blas_threads, _openblas_libraries()) if n is not None]
    return max(counts) if counts else None


def _limit_threads() -> None:
    """One BLAS/torch thread in this (already running) worker: for executors whose workers
    are started by someone else (submitit, Ray), where the variables come too late for
    libraries already loaded, the loaded OpenBLAS and torch are told directly."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    for lib in _openblas_libraries():
        _set_blas_threads(lib, 1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


@contextlib.contextmanager
def one_thread():
    """Hold torch and the loaded OpenBLAS builds to one thread, then restore their counts.

    The serial executor runs in the caller's process (a notebook kernel), which otherwise
    keeps a thread per core: a run then computes with other thread counts than in a
    local-pool worker (and so with other floating-point reduction orders), and beside any
    other job on the machine its threads wait on each other. Measured here: a walker RND
    collection with two torch threads ran at 17 steps/s while two one-thread workers shared
    the 2 cores, and at 230 steps/s once they finished."""
    torch = sys.modules.get("torch")
    torch_before = torch.get_num_threads() if torch is not None else None
    libs = [(lib, _get_blas_threads(lib)) for lib in _openblas_libraries()]
    try:
        if torch is not None:
            torch.set_num_threads(1)
        for lib, _ in libs:
            _set_blas_threads(lib, 1)
        yield
    finally:
        if torch is not None:
            torch.set_num_threads(torch_before)
        for lib, n in libs:
            if n is not None:
                _set_blas_threads(lib, n)


def execute(spec: RunSpec, root: str, limit_threads: bool = False) -> dict:
    """Worker entry point: compute (or load) one run into the results root. What the run
    prints goes to ``run.log`` in its results folder (:mod:`thesislib.runlog`)."""
    if limit_threads:
        _limit_threads()
    store = RunStore(root)
    with output_to(store.run_dir(spec.fn, spec.config, name=spec.name) / LOG_FILE):
        return cached_run(spec.fn, spec.config, store=store, name=spec.name)


# --------------------------------------------------------------------------------------
# The local pool: one thread per worker from the start, no orphans
# --------------------------------------------------------------------------------------
_spawn_lock = threading.Lock()


class _OneThreadProcess(multiprocessing.context.SpawnProcess):
    """A spawned worker whose environment has :data:`THREAD_VARS` = 1 from its first
    instruction, so numpy and torch load with one thread. (A spawned process inherits
    the parent's environment at start; it is set for the moment of the start only.)"""

    def start(self) -> None:
        with _spawn_lock:
            saved = {var: os.environ.get(var) for var in THREAD_VARS}
            os.environ.update({var: "1" for var in THREAD_VARS})
            try:
                super().start()
            finally:
                for var, value in saved.items():
                    if value is None:
                        os.environ.pop(var, None)
                    else:
                        os.environ[var] = value


class _OneThreadContext(multiprocessing.context.SpawnContext):
    Process = _OneThreadProcess


def _exit_with_parent(parent_pid: int, poll_s: float) -> None:
    while True:
        if os.getppid() != parent_pid:  # re-parented: the process that made the pool died
            os._exit(1)
        time.sleep(poll_s)


def _init_worker(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """Local-pool worker start-up: a watchdog thread that ends the worker as soon as its
    parent is gone (a SIGKILLed notebook kernel cannot shut its pool down), and torch
    held to one thread."""
    threading.Thread(target=_exit_with_parent, args=(parent_pid, poll_s), daemon=True,
                     name="thesislib-parent-watchdog").start()
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def local_pool(max_workers: int | None = None) -> cf.ProcessPoolExecutor:
    """A process pool of one-thread workers that exit when this process dies."""
    pool = cf.ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1,
                                  mp_context=_OneThreadContext(), initializer=_init_worker,
                                  initargs=(os.getpid(),))
    pool._thesislib_one_thread = True  # run_grid: nothing to limit in its workers
    return pool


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


class SlurmUnavailableError(RuntimeError):
    """``--executor submitit`` was asked for Slurm on a machine without it."""


#: submitit options that ``regenerate`` and the notebooks pass through, with their types.
SUBMITIT_OPTIONS: dict[str, type | tuple[type, ...]] = {
    "cluster": str, "slurm_partition": str, "slurm_account": str, "slurm_qos": str,
    "slurm_constraint": str, "timeout_min": int, "gpus_per_node": int, "mem_gb": (int, float),
    "cpus_per_task": int, "folder": str,
}
SUBMITIT_CLUSTERS = ("slurm", "local", "debug")


def check_slurm(options: dict) -> None:
    """Raise unless Slurm jobs can be submitted with ``options`` from this machine: Slurm
    must be here (``sbatch`` on ``PATH``) and a time limit must be given."""
    if shutil.which("sbatch") is None:
        raise SlurmUnavailableError(
            "--executor submitit submits to Slurm, but this machine has no Slurm (sbatch "
            "is not on PATH). Run where Slurm is, use --executor local, or ask for "
            "submitit's local executor explicitly with --slurm-cluster local "
            "(cluster='local' from Python).")
    if options.get("timeout_min") is None:
        raise ValueError(
            "Slurm jobs need a time limit: pass --slurm-time MINUTES (timeout_min= from "
            "Python), longer than the longest run; Slurm's default limit would kill them")


def check_submitit_options(options: dict) -> dict:
    """``options`` if every key is a known submitit option of the right type, else a
    ValueError naming what is wrong and what is allowed."""
    if not isinstance(options, dict):
        raise ValueError(f"executor options must be a JSON object (a dict), not {type(options).__name__}")
    for key, value in options.items():
        if key not in SUBMITIT_OPTIONS:
            raise ValueError(f"unknown submitit option {key!r}; valid options are: {', '.join(SUBMITIT_OPTIONS)}")
        want = SUBMITIT_OPTIONS[key]
        if isinstance(value, bool) or not isinstance(value, want):
            names = " or ".join(t.__name__ for t in (want if isinstance(want, tuple) else (want,)))
            raise ValueError(f"submitit option {key!r} must be {names}, got {value!r}")
        if key in ("timeout_min", "mem_gb", "cpus_per_task") and value <= 0:
            raise ValueError(f"submitit option {key!r} must be positive, got {value!r}")
        if key == "gpus_per_node" and value < 0:
            raise ValueError(f"submitit option 'gpus_per_node' must be 0 or more, got {value!r}")
    if options.get("cluster", "slurm") not in SUBMITIT_CLUSTERS:
        raise ValueError(f"unknown submitit cluster {options['cluster']!r}; valid clusters are: "
                         f"{', '.join(SUBMITIT_CLUSTERS)}")
    return options


class SubmititExecutor(cf.Executor):
    """concurrent.futures facade over ``submitit.AutoExecutor``.

    ``cluster="slurm"`` (or None) submits to Slurm and is an error where there is no
    Slurm (no ``sbatch`` on ``PATH``); it needs ``timeout_min``, because Slurm's default
    time limit would kill long runs part-way. ``"local"`` runs the jobs as local
    subprocesses and ``"debug"`` in this process, only when asked for (tests, trials).
    Extra keyword arguments go to ``update_parameters`` (e.g. ``slurm_partition``,
    ``timeout_min``, ``gpus_per_node``, ``mem_gb``, ``cpus_per_task``).
    """

    def __init__(self, folder: str | os.PathLike, cluster: str | None = None, **parameters):
        import submitit

        cluster = cluster or "slurm"
        if cluster not in SUBMITIT_CLUSTERS:
            raise ValueError(f"unknown submitit cluster {cluster!r}; valid clusters are: "
                             f"{', '.join(SUBMITIT_CLUSTERS)}")
        if cluster == "slurm":
            check_slurm(parameters)
        self._executor = submitit.AutoExecutor(folder=str(folder), cluster=cluster)
        parameters = {k: v for k, v in parameters.items() if v is not None}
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
    """Build the executor called ``kind`` (one of :data:`EXECUTORS`).

    ``folder`` is where submitit keeps its job files (default ``results/submitit``);
    other keyword arguments are submitit options (:data:`SUBMITIT_OPTIONS`) or, for
    ``ray``, Ray's. ``serial`` and ``local`` take none.
    """
    if kind in ("serial", "local") and kwargs:
        raise ValueError(f"executor {kind!r} takes no options, got {sorted(kwargs)}; "
                         "the Slurm options are for --executor submitit")
    if kind == "serial":
        return SerialExecutor()
    if kind == "local":
        return local_pool(max_workers)
    if kind == "submitit":
        check_submitit_options(kwargs)
        folder = kwargs.pop("folder", None) or folder or Path("results") / "submitit"
        return SubmititExecutor(folder, **kwargs)
    if kind == "ray":
        return RayExecutor(**kwargs)
    raise UnknownExecutorError(f"unknown executor {kind!r}; valid executors are: {', '.join(EXECUTORS)}")


#: compute seconds (``result.json``'s ``wall_time_s``) of every run a sweep of this process
#: returned, cached or not, by run folder (each counted once)
_COMPUTE: dict[str, float] = {}


def compute_seconds() -> float:
    """What the runs this process's sweeps returned took to compute, summed over runs
    (cached ones at the time they took when they were made): the run time a regeneration
    from an empty cache spends, where the notebook's own wall time may be a cache read."""
    return float(sum(_COMPUTE.values()))


def _tally(store: RunStore, specs: Sequence[RunSpec]) -> None:
    from .results import RESULT_FILE

    for s in specs:
        d = store.run_dir(s.fn, s.config, name=s.name)
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            _COMPUTE[str(d)] = float(json.loads((d / RESULT_FILE).read_text(encoding="utf-8"))["wall_time_s"])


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
    results: list[dict | None] = [store.load(s.fn, s.config, name=s.name) for s in specs]
    todo = [i for i, r in enumerate(results) if r is None]
    sink = os.environ.get(PROGRESS_ENV) or None
    if not todo:
        if sink and specs:  # regenerate's terminal says the sweep was read from the cache
            RunProgress(len(specs), cached=len(specs), desc=desc, sink=sink, clock=time.monotonic).close()
        _tally(store, specs)
        return results  # type: ignore[return-value]

    owned = isinstance(executor, str)
    if owned and executor == "local" and (len(todo) == 1 or (max_workers or os.cpu_count() or 1) == 1):
        executor = "serial"  # no point paying for a process pool
    pool = make_executor(executor, max_workers=max_workers) if owned else executor
    # local-pool workers start with one thread (their environment); others are told so
    limit = not (isinstance(pool, SerialExecutor) or getattr(pool, "_thesislib_one_thread", False))
    failures: list[tuple[RunSpec, BaseException]] = []
    labels = run_labels(specs)
    serial = isinstance(pool, SerialExecutor)
    slots = 1 if serial else getattr(pool, "_max_workers", None)
    tracker = RunProgress(len(specs), cached=len(specs) - len(todo), desc=desc, slots=slots,
                          bar=progress, sink=sink)

    def collect(i: int, fut: cf.Future) -> None:
        try:
            results[i] = fut.result()
        except Exception as err:  # noqa: BLE001 - collected and re-raised below
            failures.append((specs[i], err))
        tracker.finished(i, ok=results[i] is not None)

    try:
        if serial:  # one run at a time, so the progress names the run being computed
            for i in todo:
                tracker.started(i, labels[i])
                with one_thread():  # as a local-pool worker computes it
                    fut = pool.submit(execute, specs[i], str(store.root), limit)
                collect(i, fut)
        else:
            futures = {}
            for i in todo:
                futures[pool.submit(execute, specs[i], str(store.root), limit)] = i
                tracker.started(i, labels[i])
            for fut in cf.as_completed(futures):
                collect(futures[fut], fut)
    finally:
        tracker.close()
        if owned:
            pool.shutdown()
    _tally(store, specs)
    if failures:
        raise SweepError(failures)
    return results  # type: ignore[return-value]


# --------------------------------------------------------------------------------------
# Progress per run
# --------------------------------------------------------------------------------------
#: The variable that names the file a sweep appends its progress events to (one JSON
#: object a line); ``regenerate`` sets it for the notebook's kernel and prints the events.
PROGRESS_ENV = "THESISLIB_PROGRESS_FILE"
#: Seconds between "still running" events when no run finishes in between.
HEARTBEAT_S = 60.0
#: Longest run label shown in a progress line.
LABEL_CHARS = 100


def format_duration(seconds: float | None) -> str:
    """``42 s``, ``4 min 05 s``, ``2 h 03 min``; ``?`` for None."""
    if seconds is None:
        return "?"
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def run_labels(specs: Sequence[RunSpec]) -> list[str]:
    """Short names for the runs of a grid: the run function's name and the config fields
    whose values differ between the grid's runs (``train method='FB', seed=1``); a
    config that is not a dataclass is shown by its repr, cut to :data:`LABEL_CHARS`."""
    def cut(text: str) -> str:
        return text if len(text) <= LABEL_CHARS else text[:LABEL_CHARS - 3] + "..."

    names = [s.name or getattr(s.fn, "__name__", "run") for s in specs]
    configs = [s.config for s in specs]
    if not configs or not all(dataclasses.is_dataclass(c) and not isinstance(c, type) for c in configs):
        return [cut(f"{n} {c!r}") for n, c in zip(names, configs)]
    fields = [f.name for f in dataclasses.fields(configs[0])]
    values = [{k: getattr(c, k, None) for k in fields} for c in configs]
    varying = [k for k in fields if len({repr(v[k]) for v in values}) > 1]
    return [cut(f"{n} " + ", ".join(f"{k}={v[k]!r}" for k in varying) if varying else n)
            for n, v in zip(names, values)]


def _running_text(running: list[str], slots: int | None) -> str:
    """``running X (+2 more)``; ``running or queued`` where the executor does not say how
    many runs compute at once (submitit, Ray: the cluster's queue decides)."""
    verb = "running" if slots else "running or queued"
    return f"{verb} {running[0]}" + (f" (+{len(running) - 1} more)" if len(running) > 1 else "")


def format_progress(event: dict) -> str:
    """One line for a progress event of :class:`RunProgress` (``regenerate`` prints these)."""
    desc, done, total = event["desc"], event["done"], event["total"]
    cached, failed = event.get("cached", 0), event.get("failed", 0)
    kind = event["event"]
    if kind == "start":
        todo = total - cached
        at_once = f", {event['slots']} at a time" if event.get("slots") and todo > 1 else ""
        return (f"{desc}: {total} run(s), {cached} cached, {todo} to compute{at_once}" if todo
                else f"{desc}: {total}/{total} run(s) cached")
    extras = ", ".join(x for x in (f"{cached} cached" if cached else "",
                                   f"{failed} failed" if failed else "") if x)
    counts = f"{desc}: {done}/{total} runs" + (f" ({extras})" if extras else "")
    if kind == "end" and done < total:  # interrupted
        return f"{desc}: stopped at {done}/{total} runs after {format_duration(event['elapsed_s'])}"
    if kind == "end":
        return f"{counts} in {format_duration(event['elapsed_s'])}"
    line = f"{counts}, elapsed {format_duration(event['elapsed_s'])}, ETA {format_duration(event.get('eta_s'))}"
    if kind == "finish":
        line += f"; {'failed' if event.get('ok') is False else 'finished'} {event['last']}"
    running = event.get("running") or []
    if running:
        line += "; " + _running_text(running, event.get("slots"))
    return line


def _tqdm():
    """tqdm's widget bar in Jupyter where ipywidgets is installed (``tqdm.auto``), else its
    text bar (Jupyter redraws it in place; ``tqdm.auto`` would warn about the widget)."""
    try:
        import ipywidgets  # noqa: F401 - what tqdm.auto's widget needs
    except ImportError:
        from tqdm import tqdm
    else:
        from tqdm.auto import tqdm
    return tqdm


class RunProgress:
    """Progress of one sweep, per run: runs done/total (cached runs count as done from the
    start), the run that finished last, the ones running, elapsed time and ETA.

    ``bar``: a tqdm bar (a widget in Jupyter). ``sink``: a file that every event is
    appended to as a JSON line (``regenerate`` prints them). ``slots``: how many runs
    compute at once (the pool's workers; None: every submitted run may be running), so
    ``running`` names the first ``slots`` unfinished runs in submission order, the ones
    a process pool works on. The ETA is elapsed / runs computed x runs left (unknown
    until a run finishes). Without a clock given, a daemon thread refreshes the bar every
    second and sends a ``tick`` event after :data:`HEARTBEAT_S` without one.
    """

    def __init__(self, total: int, *, cached: int = 0, desc: str = "runs", slots: int | None = None,
                 bar: bool = False, sink: str | os.PathLike | None = None,
                 clock: Callable[[], float] | None = None, heartbeat_s: float = HEARTBEAT_S):
        self.total, self.cached, self.desc, self.slots = total, cached, desc, slots
        self.done, self.failed, self.last = cached, 0, ""
        self._running: dict[Any, str] = {}  # started, unfinished, in submission order
        self._clock = clock or time.monotonic
        self._start = self._clock()
        self._sink = Path(sink) if sink else None
        self._heartbeat_s = heartbeat_s
        self._last_event = self._start
        self._lock = threading.RLock()
        self._bar = None
        if bar:
            tqdm = _tqdm()
            self._bar = tqdm(total=total, initial=cached, desc=desc, leave=False,
                             bar_format="{desc} |{bar}| {n_fmt}/{total_fmt} runs{postfix}")
        self._stop = threading.Event()
        self._ticker = None
        self._emit("start")
        if clock is None and (self._bar is not None or self._sink is not None):
            self._ticker = threading.Thread(target=self._tick_loop, daemon=True, name="thesislib-progress")
            self._ticker.start()

    # -- state --------------------------------------------------------------------------
    def elapsed(self) -> float:
        return self._clock() - self._start

    def eta(self) -> float | None:
        computed = self.done - self.cached
        if computed <= 0:
            return None
        return self.elapsed() / computed * (self.total - self.done)

    def running(self) -> list[str]:
        labels = list(self._running.values())
        return labels if self.slots is None else labels[:self.slots]

    def snapshot(self, event: str) -> dict:
        eta = self.eta()
        return {"event": event, "desc": self.desc, "done": self.done, "total": self.total,
                "cached": self.cached, "failed": self.failed, "slots": self.slots,
                "elapsed_s": round(self.elapsed(), 1), "eta_s": None if eta is None else round(eta, 1),
                "running": self.running(), "last": self.last}

    # -- updates ------------------------------------------------------------------------
    def started(self, key: Any, label: str) -> None:
        with self._lock:
            self._running[key] = label
            self._show()

    def finished(self, key: Any, ok: bool = True) -> None:
        with self._lock:
            self.last = self._running.pop(key, str(key))
            self.done += 1
            self.failed += not ok
            event = self.snapshot("finish")
            event["ok"] = ok
            self._write(event)
            if self._bar is not None:
                self._bar.update(1)
            self._show()

    def tick(self) -> None:
        """A "still running" event (also sent by the ticker thread)."""
        with self._lock:
            self._emit("tick")

    def close(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=2)
        with self._lock:
            self._emit("end")
            if self._bar is not None:
                self._bar.close()

    def __enter__(self) -> "RunProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- output -------------------------------------------------------------------------
    def _emit(self, kind: str) -> None:
        self._write(self.snapshot(kind))
        self._show()

    def _write(self, event: dict) -> None:
        self._last_event = self._clock()
        if self._sink is None:
            return
        try:  # one short append per event; progress never stops a sweep
            with open(self._sink, "a") as fh:
                fh.write(json.dumps(event) + "\n")
        except OSError:
            pass

    def _show(self) -> None:
        if self._bar is None:
            return
        text = f"elapsed {format_duration(self.elapsed())}, ETA {format_duration(self.eta())}"  # tqdm adds ", "
        running = self.running()
        if running:
            text += "; " + _running_text(running, self.slots)
        self._bar.set_postfix_str(text, refresh=True)

    def _tick_loop(self) -> None:
        while not self._stop.wait(1.0):
            with self._lock:
                if self._clock() - self._last_event >= self._heartbeat_s:
                    self._emit("tick")
                else:
                    self._show()
