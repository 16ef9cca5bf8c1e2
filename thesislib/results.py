"""Cached, resumable runs.

Every expensive computation in the package is a *run*: a function ``fn(config, ctx)``
applied to a config (usually a frozen dataclass). A run is identified by a hash of the
function's qualified name, its full config and the package version, and lives in
``<results root>/<name>/<key>/``::

    config.json      the config, for people (written first)
    checkpoint.pt    the latest checkpoint, if the run made any (atomic)
    result.json      the result; present only once the run finished (atomic, written last)

``result.json`` is written to a temporary file in the same folder and renamed into
place, so a run killed at any moment leaves either no result or a complete one; a
killed run resumes from ``checkpoint.pt`` the next time it is asked for. Asking for the
same config again returns the stored result without recomputing; ``force=True``
recomputes (and keeps the previous result until the new one is complete).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import fcntl
import hashlib
import json
import math
import os
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__

RESULT_FILE = "result.json"
CONFIG_FILE = "config.json"
CHECKPOINT_FILE = "checkpoint.pt"
RESULTS_ENV = "THESISLIB_RESULTS"


class NonFiniteError(FloatingPointError):
    """A loss or metric became NaN/inf during training."""


def default_root() -> Path:
    """Results root: ``$THESISLIB_RESULTS`` if set, else ``./results``."""
    return Path(os.environ.get(RESULTS_ENV, "results")).resolve()


# --------------------------------------------------------------------------------------
# Canonical config -> key
# --------------------------------------------------------------------------------------
def to_jsonable(obj: Any) -> Any:
    """Turn configs and results (dataclasses, numpy, tuples, paths) into JSON types."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"__class__": type(obj).__qualname__,
                **{f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    if hasattr(obj, "item") and callable(obj.item):  # 0-d torch tensors
        return obj.item()
    raise TypeError(f"cannot store a {type(obj).__name__} in a config or result: {obj!r}")


def canonical_json(obj: Any) -> str:
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"))


def run_name(fn: Callable) -> str:
    return f"{fn.__module__}.{fn.__qualname__}"


def run_key(name: str, config: Any) -> str:
    """Hash of the run name, the full config and the package version."""
    payload = canonical_json({"name": name, "config": config, "version": __version__})
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------
# Atomic file writes
# --------------------------------------------------------------------------------------
def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the new, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(to_jsonable(obj), indent=1, sort_keys=True) + "\n").encode())


def atomic_torch_save(path: Path, obj: Any) -> None:
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


# --------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------
@dataclasses.dataclass
class RunContext:
    """What a run function receives besides its config: checkpointing and progress."""

    dir: Path
    name: str
    key: str
    progress: bool = False

    @property
    def checkpoint_path(self) -> Path:
        return self.dir / CHECKPOINT_FILE

    def checkpoint(self, state: Any, step: int) -> None:
        """Store ``state`` (anything ``torch.save`` takes) as the resume point at ``step``."""
        atomic_torch_save(self.checkpoint_path, {"step": int(step), "state": state})

    def resume(self) -> tuple[Any, int] | None:
        """The last checkpoint as ``(state, step)``, or None for a fresh run."""
        if not self.checkpoint_path.exists():
            return None
        import torch

        try:
            ckpt = torch.load(self.checkpoint_path, map_location="cpu", weights_only=False)
        except Exception as err:  # a checkpoint is only ever written atomically; be safe anyway
            bad = self.checkpoint_path.with_suffix(f".corrupt-{int(time.time())}")
            os.replace(self.checkpoint_path, bad)
            warnings.warn(f"unreadable checkpoint moved to {bad} ({err}); starting afresh",
                          stacklevel=2)
            return None
        return ckpt["state"], ckpt["step"]

    def check_finite(self, value: float, what: str, step: int) -> float:
        """Raise :class:`NonFiniteError` naming the run if ``value`` is NaN or infinite."""
        value = float(value)
        if not math.isfinite(value):
            kept = " (its last checkpoint is kept)" if self.checkpoint_path.exists() else ""
            raise NonFiniteError(
                f"{what} became {value} at step {step} of run {self.name} [{self.key}]{kept}; "
                "nothing was stored as a result. Lower the learning rate or check the data, "
                "then run again."
            )
        return value


class RunStore:
    """A folder of runs keyed by config hash."""

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = Path(root).resolve() if root is not None else default_root()

    def __repr__(self) -> str:
        return f"RunStore({str(self.root)!r})"

    def run_dir(self, name: str, config: Any) -> Path:
        return self.root / name / run_key(name, config)

    def load(self, name: str, config: Any) -> dict | None:
        """The stored result of ``(name, config)``, or None if it has not finished."""
        path = self.run_dir(name, config) / RESULT_FILE
        try:
            text = path.read_text()
        except FileNotFoundError:
            return None
        try:
            record = json.loads(text)
            return record["result"]
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            bad = path.with_name(f"{RESULT_FILE}.corrupt-{int(time.time())}")
            os.replace(path, bad)
            warnings.warn(f"corrupt result {path} moved to {bad} ({err}); it will be recomputed",
                          stacklevel=2)
            return None

    def has(self, name: str, config: Any) -> bool:
        return (self.run_dir(name, config) / RESULT_FILE).exists()

    @contextlib.contextmanager
    def _lock(self, run_dir: Path) -> Iterator[None]:
        run_dir.mkdir(parents=True, exist_ok=True)
        with open(run_dir / ".lock", "a") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def run(self, fn: Callable[[Any, RunContext], Mapping], config: Any, *,
            name: str | None = None, force: bool = False, progress: bool = False) -> dict:
        """Return ``fn(config, ctx)``, computing it only if no finished result is stored."""
        name = name or run_name(fn)
        if not force and (cached := self.load(name, config)) is not None:
            return cached
        run_dir = self.run_dir(name, config)
        with self._lock(run_dir):
            # another process may have finished it while we waited for the lock
            if not force and (cached := self.load(name, config)) is not None:
                return cached
            atomic_write_json(run_dir / CONFIG_FILE,
                              {"name": name, "version": __version__, "config": config})
            ctx = RunContext(dir=run_dir, name=name, key=run_dir.name, progress=progress)
            if force:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(ctx.checkpoint_path)
            start = time.perf_counter()
            result = fn(config, ctx)
            if not isinstance(result, Mapping):
                raise TypeError(f"run {name} returned {type(result).__name__}; it must return a dict")
            result = to_jsonable(result)
            atomic_write_json(run_dir / RESULT_FILE, {
                "name": name, "key": run_dir.name, "version": __version__,
                "wall_time_s": time.perf_counter() - start, "result": result,
            })
            with contextlib.suppress(FileNotFoundError):
                os.unlink(ctx.checkpoint_path)  # finished: the result supersedes it
            return result


def cached_run(fn: Callable[[Any, RunContext], Mapping], config: Any, *,
               store: RunStore | str | os.PathLike | None = None, name: str | None = None,
               force: bool = False, progress: bool = False) -> dict:
    """Module-level shortcut for :meth:`RunStore.run`."""
    if not isinstance(store, RunStore):
        store = RunStore(store)
    return store.run(fn, config, name=name, force=force, progress=progress)
