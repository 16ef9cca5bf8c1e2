"""Where a run's own output goes: ``run.log`` in its results folder.

Simulators talk a lot. Sinergym logs every step of building its model (coloured
``[MODEL] (INFO)`` lines) and draws a "Simulation Progress" bar per episode, EnergyPlus
writes from C++, and pyenergyplus's source makes Python print a ``SyntaxWarning`` when it
is compiled. None of it says anything about the run's numbers, and with a few dozen
building runs it buries the progress lines of ``regenerate``.

So a sweep computes each run inside :func:`output_to`: the run's standard output and
error (file descriptors 1 and 2, so output from compiled code and from every library is
included) go to ``run.log`` (:data:`LOG_FILE`) beside the run's ``result.json``. The log
records events as ``==== <time> <event>`` lines (:func:`event`): each attempt's start, its
checkpoints and resumption (:class:`~thesislib.results.RunContext`), and its end, finished
with its wall time or failed with the error; a progress bar's redraws (``\r`` frames) are
reduced to their last frame when the run ends. Progress bars the run leaves open are closed when it ends,
so that their last frame goes to the log too, not to the terminal when the process exits. Python warnings raised during the run are written there
too and, unless :func:`is_noise` says they are known noise, also to the error stream the
run would have written to, so a warning that matters is still seen (``regenerate``
repeats the notebook's warnings after it).
"""

from __future__ import annotations

import contextlib
import datetime
import os
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

#: The file, in a run's results folder, that receives what the run prints.
LOG_FILE = "run.log"

#: Warnings that are noise: (category, package the warning's source file is in).
#: pyenergyplus 25.2's ``func.py`` has the string ``"cf7368216c\\ (No\\ OpenGL)"``, an
#: invalid escape sequence that Python reports whenever it compiles the file.
NOISE: tuple[tuple[type[Warning], str], ...] = ((SyntaxWarning, "pyenergyplus"),)

# Text streams on file descriptors 1 and 2, made once per process and never closed: a
# library that keeps a reference to sys.stdout or sys.stderr taken during a run (a
# logging handler, a progress bar) writes to whatever the descriptor points at later.
_fd_streams: dict[int, object] = {}


def _fd_stream(fd: int):
    if fd not in _fd_streams:
        _fd_streams[fd] = open(fd, "w", buffering=1, encoding="utf-8", errors="replace", closefd=False)
    return _fd_streams[fd]


def _open_bars() -> set:
    """The tqdm progress bars open in this process (none if tqdm is not loaded)."""
    tqdm = sys.modules.get("tqdm")
    return set(tqdm.tqdm._instances) if tqdm is not None else set()


def is_noise(category: type[Warning], filename: str) -> bool:
    """Whether a warning of ``category`` raised from ``filename`` is listed in :data:`NOISE`."""
    parts = Path(filename).parts
    return any(issubclass(category, noisy) and package in parts for noisy, package in NOISE)


def event(path: str | os.PathLike, text: str) -> None:
    """Append ``==== <time> <text>`` to the log at ``path`` (a run's events: started,
    checkpoint, resumed, finished, failed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stamp = datetime.datetime.now().isoformat(timespec="seconds")
    with open(path, "ab", buffering=0) as log:
        log.write(f"==== {stamp} {text}\n".encode("utf-8", errors="replace"))


@contextlib.contextmanager
def output_to(path: str | os.PathLike) -> Iterator[Path]:
    """Send this process's standard output and error to ``path`` (appended) inside the
    block, with Python warnings that are not noise also shown on the former error stream.

    ``sys.stdout`` and ``sys.stderr`` are pointed at descriptors 1 and 2 for the block, so
    Python-level writes land in the log also where they normally go elsewhere (a Jupyter
    kernel's streams); both are restored, and the descriptors put back, when it ends."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved_streams = sys.stdout, sys.stderr
    saved_fds = {fd: os.dup(fd) for fd in (1, 2)}
    terminal = saved_fds[2]

    def show(message, category, filename, lineno, file=None, line=None):
        text = warnings.formatwarning(message, category, filename, lineno, line)
        sys.stderr.write(text)
        if not is_noise(category, filename):
            sys.stderr.flush()
            os.write(terminal, text.encode("utf-8", errors="replace"))

    bars_before = _open_bars()
    start = path.stat().st_size if path.exists() else 0
    began = time.perf_counter()
    outcome = "run finished"
    try:
        event(path, f"run started (process {os.getpid()})")
        with open(path, "ab", buffering=0) as log:
            for fd in (1, 2):
                os.dup2(log.fileno(), fd)
        sys.stdout, sys.stderr = _fd_stream(1), _fd_stream(2)
        with warnings.catch_warnings():
            warnings.showwarning = show
            yield path
    except BaseException as err:
        outcome = f"run failed: {type(err).__name__}: {err}".splitlines()[0][:500]
        raise
    finally:
        # a bar the run left open (Sinergym's, of an episode it started) would draw its last
        # frame when the process exits, on the terminal: it is closed here, into the log
        for bar in _open_bars() - bars_before:
            with contextlib.suppress(Exception):
                bar.close()
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        sys.stdout, sys.stderr = saved_streams
        for fd, saved in saved_fds.items():
            os.dup2(saved, fd)
            os.close(saved)
        with contextlib.suppress(OSError):
            compact_redraws(path, start)
            event(path, f"{outcome} ({time.perf_counter() - began:.1f} s)")


def compact_redraws(path: str | os.PathLike, start: int = 0) -> None:
    """Keep only the last frame of every line a progress bar redrew with carriage returns
    (``"\r"``) in ``path`` from byte ``start`` on: the log records events, not redraws."""
    path = Path(path)
    with open(path, "r+b") as f:
        f.seek(start)
        tail = f.read()
        if b"\r" not in tail:
            return
        lines = []
        for line in tail.split(b"\n"):
            frames = [fr for fr in line.split(b"\r") if fr.strip()]
            lines.append(frames[-1] if frames else b"")
        f.seek(start)
        f.write(b"\n".join(lines))
        f.truncate()
