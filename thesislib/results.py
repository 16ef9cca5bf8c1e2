"""Cached, resumable runs.

Every expensive computation in the package is a *run*: a function ``fn(config, ctx)``
applied to a config (usually a frozen dataclass). A run lives in
``<results root>/<name>/<key>/``::

    config.json      the config and the code fingerprint, for people (written first)
    checkpoint.pt    the latest checkpoint, if the run made any (atomic)
    result.json      the result; present only once the run finished (atomic, written last)

**The key follows the code.** ``key`` hashes the run's name, its full config, the package
version and a *code fingerprint* (:func:`code_fingerprint`): the SHA-256 of the source
of the module that defines ``fn`` and of every module of the same package that it
imports, directly or through other such modules (imports inside functions included),
plus any module the run declares with :func:`depends_on`. Editing any of those files,
even a comment, gives new keys, so the next request recomputes instead of returning a
result of the old code; the old folders stay on disk until deleted. Left out are the
modules that cannot change what a run computes: they store, schedule, describe or
display runs (:data:`CODE_NEUTRAL_MODULES`; configs enter the key as values). Code
outside the package (numpy, torch, EnergyPlus) is not fingerprinted: after upgrading it,
pass ``force=True`` or delete the folders. A run defined where no source file exists
(an interactive session) is fingerprinted by its own source only.

``result.json`` is written to a temporary file in the same folder and renamed into
place, so a run killed at any moment leaves either no result or a complete one; a
killed run resumes from ``checkpoint.pt`` the next time it is asked for. Asking for the
same config again returns the stored result without recomputing; ``force=True``
recomputes (and keeps the previous result until the new one is complete).
"""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import enum
import fcntl
import hashlib
import inspect
import json
import math
import os
import sys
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


def run_key(name: str, config: Any, *, code: str) -> str:
    """Hash of the run name, the full config, the package version and ``code`` (the
    fingerprint of the run's source, :func:`code_fingerprint`)."""
    if not isinstance(code, str):
        raise TypeError(f"code must be a fingerprint string (see code_fingerprint), not {type(code).__name__}")
    payload = canonical_json({"name": name, "config": config, "version": __version__, "code": code})
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------
# Code fingerprints
# --------------------------------------------------------------------------------------
#: Modules left out of every fingerprint: they store, schedule, describe or display runs
#: and cannot change what a run computes (configs are hashed as values).
CODE_NEUTRAL_MODULES = frozenset({
    "thesislib", "thesislib.__main__", "thesislib.results", "thesislib.sweep",
    "thesislib.regenerate", "thesislib.report", "thesislib.plotting", "thesislib.presets",
})

_parsed: dict[str, tuple[tuple[int, int, int], str, frozenset[str]]] = {}  # file -> (stat, sha, imports)
_files: dict[str, Path | None] = {}  # module name -> source file


def depends_on(*modules: str) -> Callable[[Callable], Callable]:
    """Declare modules a run depends on that its imports do not reveal (e.g. code it
    loads by name); their sources join its fingerprint::

        @depends_on("thesislib.envs.buildings.energym")
        def run_building(cfg, ctx): ...
    """
    bad = [m for m in modules if not isinstance(m, str) or not m]
    if bad:
        raise TypeError(f"depends_on takes module names (strings), got {bad!r}")

    def mark(fn: Callable) -> Callable:
        fn.__code_deps__ = tuple(getattr(fn, "__code_deps__", ())) + tuple(modules)
        return fn

    return mark


def _module_file(name: str) -> Path | None:
    """The source file of module ``name``, found without importing anything: from the
    loaded module, else beside its loaded top-level package (cached: files stay put)."""
    if name not in _files:
        _files[name] = _find_module_file(name)
    return _files[name]


def _find_module_file(name: str) -> Path | None:
    module = sys.modules.get(name)
    origin = getattr(module, "__file__", None) if module is not None else None
    if origin is None:
        top, _, rest = name.partition(".")
        top_module = sys.modules.get(top)
        roots = list(getattr(top_module, "__path__", []) or [])
        if not rest or not roots:
            return None
        for root in roots:
            base = Path(root, *rest.split("."))
            for candidate in (base.with_suffix(".py"), base / "__init__.py"):
                if candidate.is_file():
                    return candidate
        return None
    return Path(origin) if str(origin).endswith(".py") else None


def _imports_of(name: str, path: Path, tree: ast.AST) -> frozenset[str]:
    """Modules of ``name``'s own top-level package that its source imports."""
    top = name.split(".")[0]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                if node.level - 1 > len(parts) - 1:
                    continue
                base = ".".join(parts[:len(parts) - (node.level - 1)])
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module or ""
            found.add(base)
            # ``from pkg import sub`` imports a module when ``sub`` is one
            found.update(f"{base}.{a.name}" for a in node.names if a.name != "*")
    return frozenset(m for m in found if m == top or m.startswith(top + "."))


def _source_record(name: str) -> tuple[str, frozenset[str]] | None:
    """(sha256 of the file, package modules it imports), cached per file version."""
    path = _module_file(name)
    if path is None:
        return None
    try:
        st = os.stat(path)
    except OSError:
        return None
    stamp = (st.st_mtime_ns, st.st_size, st.st_ino)
    cached = _parsed.get(str(path))
    if cached is not None and cached[0] == stamp:
        return cached[1], cached[2]
    data = path.read_bytes()
    try:
        tree = ast.parse(data)
    except SyntaxError:
        imports: frozenset[str] = frozenset()
    else:
        imports = _imports_of(name, path, tree)
    digest = hashlib.sha256(data).hexdigest()
    _parsed[str(path)] = (stamp, digest, imports)
    return digest, imports


def code_modules(fn: Callable) -> dict[str, str]:
    """Module name -> source SHA-256 of every module in ``fn``'s fingerprint."""
    todo = [fn.__module__, *getattr(fn, "__code_deps__", ())]
    seen: dict[str, str] = {}
    visited: set[str] = set()
    while todo:
        name = todo.pop()
        if name in visited:
            continue
        visited.add(name)
        record = _source_record(name)
        if record is None:
            if name in getattr(fn, "__code_deps__", ()):
                raise ModuleNotFoundError(
                    f"run {run_name(fn)} declares a dependency on {name!r}, which has no source file")
            continue
        digest, imports = record
        if name in CODE_NEUTRAL_MODULES and name != fn.__module__:
            continue  # neither it nor what it imports for its own purposes
        seen[name] = digest
        todo.extend(sorted(imports - visited))
    return dict(sorted(seen.items()))


def code_fingerprint(fn: Callable) -> str:
    """SHA-256 (hex) of the sources a run's results depend on; see the module docstring."""
    modules = code_modules(fn)
    if fn.__module__ not in modules:  # no source file: an interactive definition
        try:
            own = inspect.getsource(fn)
        except (OSError, TypeError):
            code = getattr(fn, "__code__", None)
            own = repr((code.co_code, code.co_consts, code.co_names)) if code is not None else repr(fn)
        modules = {**modules, f"{run_name(fn)} (source)": hashlib.sha256(own.encode()).hexdigest()}
    return hashlib.sha256(canonical_json(modules).encode()).hexdigest()


# --------------------------------------------------------------------------------------
# Atomic file writes
# --------------------------------------------------------------------------------------
def current_umask() -> int:
    """The process's umask, read without changing it where the OS allows."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:  # not Linux
        pass
    mask = os.umask(0o022)  # the only portable way to read it
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the new, never half.

    The file gets the permissions ``open()`` would give a new file (``0o666`` less the
    umask, so usually ``0o644``), not mkstemp's private ``0o600``: results and figures on
    a shared cluster filesystem must be readable by the other workers and users.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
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
_TAG = "__thesislib_plain__"


def to_plain_state(obj: Any) -> Any:
    """``obj`` as containers, scalars, strings, bytes and torch tensors only, which
    ``torch.load(weights_only=True)`` reads without unpickling code: numpy arrays become
    their bytes, dtype and shape, numpy generators their ``bit_generator.state``."""
    import torch

    if isinstance(obj, np.generic):  # before float: np.float64 is a float
        return obj.item()
    if obj is None or isinstance(obj, (bool, int, float, complex, str, bytes, torch.Tensor)):
        return obj
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError("cannot checkpoint a numpy array of Python objects; store its items")
        arr = np.ascontiguousarray(obj)
        # the bytes as a uint8 tensor: an empty ``bytes`` object would not load with weights_only
        data = torch.from_numpy(np.frombuffer(arr.tobytes(), dtype=np.uint8).copy())
        return {_TAG: "ndarray", "dtype": arr.dtype.str, "shape": list(obj.shape), "data": data}  # ascontiguousarray makes 0-d 1-d
    if isinstance(obj, np.random.Generator):
        return {_TAG: "generator", "state": to_plain_state(obj.bit_generator.state)}
    if isinstance(obj, np.random.RandomState):
        return {_TAG: "randomstate", "state": to_plain_state(obj.get_state(legacy=False))}
    if isinstance(obj, Mapping):
        if _TAG in obj:
            raise ValueError(f"a checkpointed dict may not use the key {_TAG!r}")
        return {k: to_plain_state(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return tuple(to_plain_state(v) for v in obj)
    if isinstance(obj, list):
        return [to_plain_state(v) for v in obj]
    raise TypeError(
        f"cannot checkpoint a {type(obj).__module__}.{type(obj).__qualname__}: a checkpoint holds "
        "dicts, lists, tuples, numbers, strings, bytes, torch tensors, numpy arrays and numpy "
        "generators (store an object's state_dict() or its arrays instead)")


def from_plain_state(obj: Any) -> Any:
    """Inverse of :func:`to_plain_state`."""
    if isinstance(obj, dict):
        kind = obj.get(_TAG)
        if kind == "ndarray":
            data = obj["data"]
            raw = data.numpy().tobytes() if hasattr(data, "numpy") else bytes(data)
            return np.frombuffer(raw, dtype=np.dtype(obj["dtype"])).reshape(tuple(obj["shape"])).copy()
        if kind == "generator":
            state = from_plain_state(obj["state"])
            bit_generator = getattr(np.random, state["bit_generator"])()
            bit_generator.state = state
            return np.random.Generator(bit_generator)
        if kind == "randomstate":
            rs = np.random.RandomState()
            rs.set_state(from_plain_state(obj["state"]))
            return rs
        return {k: from_plain_state(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return tuple(from_plain_state(v) for v in obj)
    if isinstance(obj, list):
        return [from_plain_state(v) for v in obj]
    return obj


def check_finite(value: float, what: str, step: "int | str", ctx: "RunContext | None" = None) -> float:
    """``value`` as a float, or :class:`NonFiniteError` if it is NaN or infinite, naming
    ``what``, the step and (inside a run) the run and whether its checkpoint is kept."""
    value = float(value)
    if not math.isfinite(value):
        where = f" of run {ctx.name} [{ctx.key}]" if ctx is not None else ""
        at = f"at step {step}" if isinstance(step, int) else f"in steps {step}"
        kept = " (its last checkpoint is kept)" if ctx is not None and ctx.checkpoint_path.exists() else ""
        raise NonFiniteError(
            f"{what} became {value} {at}{where}{kept}; "
            "nothing was stored as a result. Lower the learning rate or check the data, "
            "then run again."
        )
    return value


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
        """Store ``state`` as the resume point at ``step``: nested dicts, lists and tuples
        of numbers, strings, torch tensors, numpy arrays and numpy generators (see
        :func:`to_plain_state`); anything else is refused with a clear error."""
        atomic_torch_save(self.checkpoint_path, {"step": int(step), "state": to_plain_state(state)})
        self._event(f"checkpoint at step {int(step)}")

    def _event(self, text: str) -> None:
        from .runlog import LOG_FILE, event

        with contextlib.suppress(OSError):  # the log is a record; a full disk must not stop the run
            event(self.dir / LOG_FILE, text)

    def resume(self, map_location: Any = "cpu") -> tuple[Any, int] | None:
        """The last checkpoint as ``(state, step)``, or None for a fresh run. It is read
        with ``torch.load(weights_only=True)``, which runs no code from the file; tensors
        land on ``map_location``."""
        if not self.checkpoint_path.exists():
            return None
        import torch

        try:
            ckpt = torch.load(self.checkpoint_path, map_location=map_location, weights_only=True)
            state, step = from_plain_state(ckpt["state"]), int(ckpt["step"])
        except Exception as err:  # a checkpoint is only ever written atomically; be safe anyway
            bad = self.checkpoint_path.with_suffix(f".corrupt-{int(time.time())}")
            os.replace(self.checkpoint_path, bad)
            warnings.warn(f"unreadable checkpoint moved to {bad} ({type(err).__name__}: {err}); "
                          "starting afresh", stacklevel=2)
            return None
        self._event(f"resumed from the checkpoint at step {step}")
        return state, step

    def check_finite(self, value: float, what: str, step: int) -> float:
        """Raise :class:`NonFiniteError` naming the run if ``value`` is NaN or infinite."""
        return check_finite(value, what, step, self)


def _run_function(fn: Any) -> Callable:
    if isinstance(fn, str) or not callable(fn):
        raise TypeError(f"pass the run function itself, not {fn!r}: a run's key includes the "
                        "fingerprint of its code (name= sets the folder name)")
    return fn


class RunStore:
    """A folder of runs keyed by name, config and code (see the module docstring).

    ``run_dir``, ``load`` and ``has`` take the run function (and the ``name`` it was run
    under, if not its qualified name), as :meth:`run` does.
    """

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = Path(root).resolve() if root is not None else default_root()

    def __repr__(self) -> str:
        return f"RunStore({str(self.root)!r})"

    def _dir(self, name: str, config: Any, code: str) -> Path:
        return self.root / name / run_key(name, config, code=code)

    def run_dir(self, fn: Callable, config: Any, *, name: str | None = None) -> Path:
        fn = _run_function(fn)
        return self._dir(name or run_name(fn), config, code_fingerprint(fn))

    def load(self, fn: Callable, config: Any, *, name: str | None = None) -> dict | None:
        """The stored result of ``fn`` on ``config``, or None if it has not finished."""
        return self._load(self.run_dir(fn, config, name=name))

    def has(self, fn: Callable, config: Any, *, name: str | None = None) -> bool:
        return (self.run_dir(fn, config, name=name) / RESULT_FILE).exists()

    @staticmethod
    def _load(run_dir: Path) -> dict | None:
        path = run_dir / RESULT_FILE
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            return None
        try:
            record = json.loads(data.decode("utf-8"))
            return record["result"]
        except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as err:
            bad = path.with_name(f"{RESULT_FILE}.corrupt-{int(time.time())}")
            os.replace(path, bad)
            warnings.warn(f"corrupt result {path} moved to {bad} ({type(err).__name__}: {err}); "
                          "it will be recomputed", stacklevel=3)
            return None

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
        fn = _run_function(fn)
        name = name or run_name(fn)
        code = code_fingerprint(fn)
        run_dir = self._dir(name, config, code)
        if not force and (cached := self._load(run_dir)) is not None:
            return cached
        with self._lock(run_dir):
            # another process may have finished it while we waited for the lock
            if not force and (cached := self._load(run_dir)) is not None:
                return cached
            atomic_write_json(run_dir / CONFIG_FILE,
                              {"name": name, "version": __version__, "code": code,
                               "code_modules": code_modules(fn), "config": config})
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
                "name": name, "key": run_dir.name, "version": __version__, "code": code,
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
