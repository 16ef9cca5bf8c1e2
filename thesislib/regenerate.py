"""Regenerate the thesis's figures and tables by executing the chapter notebooks.

Each chapter notebook is a jupytext percent file ``notebooks/chNN_*.py``, paired with
``notebooks/chNN_*.ipynb``. ``regenerate`` runs the ``.py`` (never the ``.ipynb``): it is
converted to ``.ipynb`` and executed by papermill with the run's parameters injected
after its ``parameters`` cell. An ``.ipynb`` edited after its ``.py`` whose cells differ
from it (edited in Jupyter without jupytext) stops ``regenerate`` before any notebook
starts (:class:`StaleNotebookError`), since its edits would be silently ignored. A notebook writes its figures, tables and ``values.json``
into a staging folder; only when it finishes are they moved into ``<out>/chNN/``, so a
failing notebook never erases the figures of an earlier good run, and never stops the
other chapters. The executed notebook itself, cleaned so that unchanged code gives the
same bytes (:mod:`thesislib.executed`), is kept there too as ``chNN_*.ipynb``, with
``run.json`` (preset, wall time).

Where a notebook writes is decided by :func:`notebook_paths`, which every notebook calls
in the cell after its parameters: run directly (Jupyter, papermill or ``nbconvert``
without ``OUT_DIR``) it writes under ``_build/direct/<preset>/chNN/``, never into the
committed ``figures/``; relative paths are taken from the repository root whatever the
working directory. Only ``regenerate --preset default`` (or an explicit ``OUT_DIR``)
writes ``figures/``.

Progress is per run: every sweep of a notebook (:func:`thesislib.sweep.run_grid`)
appends its events to ``<build>/chNN_*.progress.jsonl`` (the kernel gets its path in
``$THESISLIB_PROGRESS_FILE``), and ``regenerate`` prints a line for each on its
terminal (:class:`ProgressEcho`): runs done/total, the run that finished, the one running,
elapsed and ETA, and a "still running" line every minute without one; a sweep read
from the cache is one line.

Warnings that a notebook's code prints (a corrupt cache file moved aside, a checkpoint
that could not be read) are echoed on ``regenerate``'s terminal after the notebook, with
their cell. Ctrl-C stops the notebook's kernel and everything it started (its process
pool, EnergyPlus in the workers) before ``regenerate`` exits.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from .presets import check_preset
from .sweep import EXECUTORS, PROGRESS_ENV, check_slurm, check_submitit_options, format_progress
from .utils import DEVICES

REPO_ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = {
    2: "ch02_background",
    3: "ch03_conservative_fb",
    4: "ch04_fb_memory",
    5: "ch05_pearl",
}


class UnknownChapterError(ValueError):
    pass


class StaleNotebookError(ValueError):
    """A chapter's ``.ipynb`` was edited after its ``.py`` and their cells differ."""


def _cell_sources(path: Path) -> list[str]:
    import jupytext

    return [cell.source for cell in jupytext.read(path).cells]


def paired_notebook_problem(source: str | os.PathLike) -> str | None:
    """Why the jupytext pair of ``source`` (a ``notebooks/chNN_*.py``) cannot be run as it
    is, or None. Only an ``.ipynb`` modified after its ``.py`` whose cells differ is a
    problem: ``regenerate`` would run the ``.py`` and drop the ``.ipynb``'s edits. A
    missing ``.ipynb``, or a ``.py`` newer than its ``.ipynb`` (edited first; the
    ``.ipynb`` only needs a re-sync), is not."""
    py = Path(source)
    ipynb = py.with_suffix(".ipynb")
    if not ipynb.exists() or ipynb.stat().st_mtime <= py.stat().st_mtime:
        return None
    try:
        if _cell_sources(ipynb) == _cell_sources(py):
            return None
    except Exception as err:  # noqa: BLE001 - an unreadable .ipynb is reported, not run around
        return (f"{ipynb} is newer than {py.name} and cannot be read ({type(err).__name__}: {err}); "
                f"regenerate runs {py.name}. Fix or delete the .ipynb, or pair them again with "
                f"'jupytext --sync {py}'.")
    return (f"{ipynb} was edited after {py.name}, its jupytext pair, and their cells differ. "
            f"regenerate runs the .py, so the edits in the .ipynb would be ignored. Copy them into "
            f"the .py with 'jupytext --sync {ipynb}' (the newer file of the pair wins), or discard "
            f"them with 'touch {py} && jupytext --sync {ipynb}', then regenerate again.")


def _base() -> Path:
    """The repository root (a source checkout), else the working directory."""
    return REPO_ROOT if (REPO_ROOT / "pyproject.toml").exists() else Path.cwd()


def notebook_paths(chapter: int, preset: str, out_dir: str | os.PathLike | None = None,
                   results_dir: str | os.PathLike | None = None) -> tuple[Path, Path]:
    """``(out_dir, results_dir)`` for a chapter notebook, as absolute paths.

    ``out_dir`` None (a direct run): ``<repo>/_build/direct/<preset>/chNN``, so running a
    notebook yourself never replaces the committed figures; ``regenerate`` passes its
    staging folder. ``results_dir`` None: ``$THESISLIB_RESULTS``, else ``<repo>/results``.
    A relative path is taken from the repository root, not the working directory (Jupyter
    and ``nbconvert`` run in ``notebooks/``).
    """
    if not isinstance(chapter, int) or isinstance(chapter, bool) or chapter not in NOTEBOOKS:
        raise UnknownChapterError(f"unknown chapter {chapter!r}; chapters are {sorted(NOTEBOOKS)}")
    check_preset(preset)  # raises with the valid names
    base = _base()

    def resolve(path: str | os.PathLike) -> Path:
        path = Path(path).expanduser()
        return (path if path.is_absolute() else base / path).resolve()

    if out_dir is None or str(out_dir) == "":
        out = base / "_build" / "direct" / preset / f"ch{chapter:02d}"
    else:
        out = resolve(out_dir)
    if results_dir is None or str(results_dir) == "":
        results_dir = os.environ.get("THESISLIB_RESULTS") or base / "results"
    return out, resolve(results_dir)


@dataclasses.dataclass
class NotebookOutcome:
    chapter: int
    notebook: str
    status: str  # "ok" | "failed" | "missing"
    wall_time_s: float
    message: str = ""
    executed: Path | None = None
    out_dir: Path | None = None
    warnings: list[str] = dataclasses.field(default_factory=list)


_WARNING = re.compile(r"(?::\d+: |^)(\w*Warning): (.+)$")


def notebook_warnings(executed: str | os.PathLike) -> list[str]:
    """Python warnings printed in an executed notebook's cells (its stderr, which also
    receives the output of its pool workers), as ``cell N: Category: message``."""
    import nbformat

    try:
        nb = nbformat.read(str(executed), as_version=4)
    except (OSError, ValueError):
        return []
    found: list[str] = []
    for index, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []):
            if out.get("output_type") != "stream" or out.get("name") != "stderr":
                continue
            for line in str(out.get("text", "")).splitlines():
                match = _WARNING.search(line.strip())
                if match:
                    text = f"cell {index}: {match.group(1)}: {match.group(2)}"
                    if text not in found:
                        found.append(text)
    return found


# Kernels started by this process, by process id: each is a process-group leader, and its
# pool workers are in its group, so Ctrl-C can end them all together.
_KERNELS: set[int] = set()


def _tracked_kernel_manager():
    """The kernel manager papermill starts kernels with: it records each kernel's process
    id (for :func:`stop_kernels`) and talks to the kernel over local IPC sockets (files in
    Jupyter's runtime folder) instead of TCP ports, which the kernel would report as
    unencrypted network traffic on every start."""
    from jupyter_client.manager import AsyncKernelManager
    from traitlets import default

    class TrackedKernelManager(AsyncKernelManager):
        @default("transport")
        def _transport_default(self):
            return "ipc"

        async def _async_post_start_kernel(self, **kw):
            await super()._async_post_start_kernel(**kw)
            pid = getattr(self.provisioner, "pid", None)
            if pid:
                _KERNELS.add(int(pid))

    return TrackedKernelManager


def _gone(pid: int) -> bool:
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)  # our child: reap it if it has exited
        if done:
            return True
    except ChildProcessError:
        pass
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def stop_kernels(grace_s: float = 3.0) -> None:
    """End every kernel this process started and its process group (its pool workers):
    SIGTERM, then SIGKILL after ``grace_s``."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in list(_KERNELS):
            try:
                os.killpg(pid, sig)
            except ProcessLookupError:
                _KERNELS.discard(pid)
            except PermissionError:  # pragma: no cover - not ours any more
                _KERNELS.discard(pid)
        deadline = time.monotonic() + grace_s
        while _KERNELS and time.monotonic() < deadline:
            for pid in list(_KERNELS):
                if _gone(pid):
                    _KERNELS.discard(pid)
            time.sleep(0.05)
        if not _KERNELS:
            return


class ProgressEcho:
    """Print the progress events a notebook's sweeps append to ``path`` (JSON lines, see
    :class:`thesislib.sweep.RunProgress`) on ``stream``, as they arrive, from a thread;
    through ``tqdm.write`` so that papermill's cell bar is redrawn below them."""

    def __init__(self, path: Path, stream, *, prefix: str = "[thesislib]   ", poll_s: float = 0.5):
        self.path, self.stream, self.prefix, self.poll_s = Path(path), stream, prefix, poll_s
        self._offset = 0
        self._last: dict = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="thesislib-progress-echo")

    def __enter__(self) -> "ProgressEcho":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.poll()  # what arrived since the last poll

    def _loop(self) -> None:
        while not self._stop.wait(self.poll_s):
            self.poll()

    def poll(self) -> None:
        """Print the complete lines written since the last call."""
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self._offset)
                data = fh.read()
        except OSError:
            return
        end = data.rfind(b"\n") + 1  # a line being written is read next time
        self._offset += end
        for raw in data[:end].splitlines():
            try:
                event = json.loads(raw)
                line = format_progress(event)
            except (ValueError, KeyError, TypeError, AttributeError):
                continue
            last, self._last = self._last, event
            if (event.get("event") == "end" and last.get("desc") == event.get("desc")
                    and last.get("done") == last.get("total") == event.get("total")):
                continue  # the line before already said all runs are done
            self._print(self.prefix + line)

    def _print(self, text: str) -> None:
        from tqdm import tqdm

        tqdm.write(text, file=self.stream)
        self.stream.flush()


def default_out(preset: str) -> Path:
    """``figures/`` for the ``default`` preset (those figures are committed); other presets
    write under ``_build/`` so they never replace the committed figures by accident."""
    return REPO_ROOT / "figures" if preset == "default" else REPO_ROOT / "_build" / f"figures-{preset}"


def available_chapters(notebooks_dir: Path | None = None) -> list[int]:
    nb_dir = Path(notebooks_dir or REPO_ROOT / "notebooks")
    return [c for c, stem in NOTEBOOKS.items() if (nb_dir / f"{stem}.py").exists()]


def _replace_dir(staging: Path, target: Path) -> None:
    """Move ``staging`` to ``target``; the old ``target`` is removed only afterwards."""
    target.parent.mkdir(parents=True, exist_ok=True)
    old = target.with_name(f".{target.name}.old")
    if old.exists():
        shutil.rmtree(old)
    if target.exists():
        os.replace(target, old)
    try:
        os.replace(staging, target)
    except OSError:
        if old.exists() and not target.exists():
            os.replace(old, target)
        raise
    if old.exists():
        shutil.rmtree(old)


def _keep_executed_notebook(executed: Path, staging: Path, target: Path, *, chapter: int, stem: str,
                            preset: str, results: Path, wall_time_s: float) -> None:
    """Write the cleaned executed notebook (:mod:`thesislib.executed`: no timestamps, kernel
    ids or absolute paths) and ``run.json`` (preset, wall time) into ``staging``."""
    from .executed import keep_executed
    from .results import atomic_write_json

    def shown(path: Path, placeholder: str) -> str:
        try:
            return path.resolve().relative_to(REPO_ROOT).as_posix()
        except ValueError:
            return placeholder

    replacements = [(staging, shown(target, f"<out>/{target.name}")), (target, shown(target, f"<out>/{target.name}")),
                    (results, shown(results, "<results>")), (REPO_ROOT, "<repo>")]
    keep_executed(executed, staging / f"{stem}.ipynb", figures_dir=staging, chapter=chapter, preset=preset,
                  replacements=replacements)
    atomic_write_json(staging / "run.json", {"chapter": chapter, "notebook": f"{stem}.ipynb", "preset": preset,
                                             "wall_time_s": round(wall_time_s, 1)})


def run_notebook(chapter: int, *, preset: str, device: str = "auto", executor: str = "local",
                 out: Path, build: Path, results: Path, notebooks_dir: Path | None = None,
                 progress: bool = True, extra_parameters: dict | None = None,
                 executor_options: dict | None = None, stream=None) -> NotebookOutcome:
    """Execute one chapter notebook; never raises for a failure inside the notebook.

    The progress of its sweeps is printed on ``stream`` (default: stdout) per run.
    On KeyboardInterrupt the kernel and its process group are ended before it propagates.
    """
    import jupytext
    import papermill as pm

    if chapter not in NOTEBOOKS:
        raise UnknownChapterError(f"unknown chapter {chapter}; chapters are {sorted(NOTEBOOKS)}")
    stem = NOTEBOOKS[chapter]
    source = Path(notebooks_dir or REPO_ROOT / "notebooks") / f"{stem}.py"
    if not source.exists():
        return NotebookOutcome(chapter, stem, "missing", 0.0,
                               f"{source} does not exist (this chapter's notebook is not written yet)")
    build.mkdir(parents=True, exist_ok=True)
    input_nb = build / f"{stem}.input.ipynb"
    executed = build / f"{stem}.ipynb"
    notebook = jupytext.read(source)
    # a bare percent script has no kernel metadata; papermill needs it
    notebook.metadata.setdefault("kernelspec", {"name": "python3", "display_name": "Python 3",
                                                "language": "python"})
    notebook.metadata.setdefault("language_info", {"name": "python"})
    jupytext.write(notebook, input_nb)
    staging = out / f".staging-ch{chapter:02d}"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    parameters = {"PRESET": preset, "DEVICE": device, "EXECUTOR": executor,
                  "EXECUTOR_OPTIONS": dict(executor_options or {}),
                  "OUT_DIR": str(staging), "RESULTS_DIR": str(results), "PROGRESS": False}
    parameters.update(extra_parameters or {})
    progress_file = build / f"{stem}.progress.jsonl"
    progress_file.write_text("")
    saved_env = os.environ.get(PROGRESS_ENV)
    os.environ[PROGRESS_ENV] = str(progress_file)  # the kernel (started below) inherits it
    start = time.perf_counter()
    try:
        with ProgressEcho(progress_file, stream or sys.stdout):
            pm.execute_notebook(str(input_nb), str(executed), parameters=parameters,
                                kernel_name="python3", cwd=str(REPO_ROOT), progress_bar=progress,
                                log_output=False, kernel_manager_class=_tracked_kernel_manager())
    except KeyboardInterrupt:
        stop_kernels()
        raise
    except pm.PapermillExecutionError as err:
        where = f"cell {err.exec_count} (index {err.cell_index})"
        msg = f"{where}: {err.ename}: {err.evalue}"
        return NotebookOutcome(chapter, stem, "failed", time.perf_counter() - start,
                               msg + f" -- executed notebook kept at {executed}", executed,
                               warnings=notebook_warnings(executed))
    except Exception as err:  # kernel died, bad notebook, ...  # noqa: BLE001
        return NotebookOutcome(chapter, stem, "failed", time.perf_counter() - start,
                               f"{type(err).__name__}: {err}", executed,
                               warnings=notebook_warnings(executed) if executed.exists() else [])
    finally:
        _KERNELS.clear()  # shut down by papermill by now (or just ended above)
        if saved_env is None:
            os.environ.pop(PROGRESS_ENV, None)
        else:
            os.environ[PROGRESS_ENV] = saved_env
    wall = time.perf_counter() - start
    target = out / f"ch{chapter:02d}"
    try:  # the executed notebook, cleaned, becomes an output beside the figures
        _keep_executed_notebook(executed, staging, target, chapter=chapter, stem=stem, preset=preset,
                                results=results, wall_time_s=wall)
    except Exception as err:  # noqa: BLE001
        return NotebookOutcome(chapter, stem, "failed", wall, f"the notebook ran but could not be kept "
                               f"({type(err).__name__}: {err}) -- executed notebook at {executed}",
                               executed, warnings=notebook_warnings(executed))
    _replace_dir(staging, target)
    return NotebookOutcome(chapter, stem, "ok", time.perf_counter() - start, "", executed, target,
                           warnings=notebook_warnings(executed))


def regenerate(*, preset: str = "default", chapters: Sequence[int] | None = None,
               device: str = "auto", executor: str = "local", out: str | os.PathLike | None = None,
               build: str | os.PathLike | None = None, results: str | os.PathLike | None = None,
               notebooks_dir: str | os.PathLike | None = None, progress: bool = True,
               stream=None, executor_options: dict | None = None) -> list[NotebookOutcome]:
    """Execute the chapter notebooks and print a summary; see ``python -m thesislib regenerate -h``.

    ``executor_options`` are submitit's (partition, time limit, GPUs, memory, CPUs, cluster;
    :data:`thesislib.sweep.SUBMITIT_OPTIONS`), for ``executor="submitit"`` only.
    """
    stream = stream or sys.stdout
    check_preset(preset)  # raises with the list of valid presets
    if device not in DEVICES:
        raise ValueError(f"unknown device {device!r}; valid devices are: {', '.join(DEVICES)}")
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; valid executors are: {', '.join(EXECUTORS)}")
    from .utils import resolve_device

    resolve_device(device, executor)  # --device cuda without CUDA fails here, before any notebook starts
    executor_options = dict(executor_options or {})
    if executor_options and executor != "submitit":
        raise ValueError(f"executor options {sorted(executor_options)} are for --executor submitit, "
                         f"not {executor!r}")
    check_submitit_options(executor_options)
    if executor == "submitit" and executor_options.get("cluster", "slurm") == "slurm":
        check_slurm(executor_options)  # before any notebook starts
    if chapters is None:
        chapters = available_chapters(notebooks_dir)
    bad = [c for c in chapters if c not in NOTEBOOKS]
    if bad:
        raise UnknownChapterError(f"unknown chapter(s) {bad}; chapters are {sorted(NOTEBOOKS)}")
    out = Path(out).resolve() if out else default_out(preset)
    build = Path(build).resolve() if build else REPO_ROOT / "_build" / preset
    results = Path(results).resolve() if results else Path(
        os.environ.get("THESISLIB_RESULTS", REPO_ROOT / "results")).resolve()
    nb_dir = Path(notebooks_dir) if notebooks_dir else REPO_ROOT / "notebooks"
    stale = [problem for c in chapters if (nb_dir / f"{NOTEBOOKS[c]}.py").exists()
             and (problem := paired_notebook_problem(nb_dir / f"{NOTEBOOKS[c]}.py"))]
    if stale:  # before any notebook starts
        raise StaleNotebookError("\n".join(stale))
    outcomes = []
    for chapter in chapters:
        print(f"[thesislib] chapter {chapter}: {_shown(nb_dir / (NOTEBOOKS[chapter] + '.py'))} "
              f"(preset {preset}; the .py of the jupytext pair is what runs)", file=stream, flush=True)
        outcome = run_notebook(chapter, preset=preset, device=device, executor=executor,
                               out=out, build=build, results=results,
                               notebooks_dir=Path(notebooks_dir) if notebooks_dir else None,
                               progress=progress, executor_options=executor_options, stream=stream)
        outcomes.append(outcome)
        for warning in outcome.warnings:
            print(f"[thesislib]   warning: {warning}", file=stream, flush=True)
        print(f"[thesislib]   -> {outcome.status} in {outcome.wall_time_s:.1f} s"
              + (f" ({len(outcome.warnings)} warning(s) above)" if outcome.warnings else "")
              + (f": {outcome.message}" if outcome.message else ""), file=stream, flush=True)
    print(summary_table(outcomes), file=stream, flush=True)
    return outcomes


def _shown(path: Path) -> str:
    try:
        return path.resolve().relative_to(REPO_ROOT).as_posix()
    except ValueError:
        return str(path)


def summary_table(outcomes: Sequence[NotebookOutcome]) -> str:
    rows = [("notebook", "status", "wall time", "output / message")]
    for o in outcomes:
        rows.append((o.notebook, o.status, f"{o.wall_time_s:.1f} s",
                     str(o.out_dir) if o.status == "ok" else o.message))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = ["", "summary:"]
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r[:3], widths)) + "  " + r[3])
    return "\n".join(lines)
