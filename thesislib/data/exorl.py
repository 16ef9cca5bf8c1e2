"""Read and write the ExORL on-disk format (SPEC "ExORL datasets").

A download is laid out as ``<root>/<domain>/<algo>/buffer/*.npz``, one file per episode
named ``<timestamp>_<idx>_<len>.npz`` with keys ``observation, action, reward,
discount, physics``; every array has ``T + 1`` rows and row 0 is a dummy. Files are read
with ``allow_pickle=False``. Point the package at real downloads with the environment
variable ``THESISLIB_EXORL_ROOT`` (or pass ``root=``).
"""

from __future__ import annotations

import io
import os
import re
import time
import zipfile
from pathlib import Path

import numpy as np

from ..results import atomic_write_bytes
from .dataset import DatasetError, OfflineDataset

ROOT_ENV = "THESISLIB_EXORL_ROOT"
KEYS = ("observation", "action", "reward", "discount", "physics")
_NAME = re.compile(r"^(?P<stamp>[^_]+)_(?P<idx>\d+)_(?P<len>\d+)\.npz$")


def exorl_root(root: str | os.PathLike | None = None) -> Path:
    if root is not None:
        return Path(root)
    if ROOT_ENV not in os.environ:
        raise DatasetError(f"no ExORL root given: pass root=... or set ${ROOT_ENV} to the folder "
                           "holding <domain>/<algo>/buffer/*.npz")
    return Path(os.environ[ROOT_ENV])


def buffer_dir(root, domain: str, algo: str) -> Path:
    return exorl_root(root) / domain / algo / "buffer"


def episode_files(root, domain: str, algo: str) -> list[Path]:
    folder = buffer_dir(root, domain, algo)
    if not folder.is_dir():
        raise DatasetError(f"{folder} does not exist: expected an ExORL buffer folder "
                           f"<root>/{domain}/{algo}/buffer/ with one .npz per episode")
    files = sorted(folder.glob("*.npz"), key=lambda p: (int(_NAME.match(p.name)["idx"])
                                                          if _NAME.match(p.name) else -1, p.name))
    if not files:
        raise DatasetError(f"{folder} holds no .npz episode files")
    return files


def read_episode(path: Path, *, obs_dim: int | None = None, action_dim: int | None = None) -> dict:
    """One episode file, checked: keys present, T+1 rows everywhere (and the T in the file
    name), numeric finite values, expected dimensions."""
    try:
        with np.load(path, allow_pickle=False) as f:
            missing = [k for k in KEYS if k not in f.files]
            if missing:
                raise DatasetError(f"{path}: missing key(s) {missing}; an ExORL episode has {list(KEYS)}")
            ep = {k: f[k] for k in KEYS}
    except DatasetError:
        raise
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as err:
        raise DatasetError(f"{path}: unreadable or truncated .npz ({type(err).__name__}: {err})") from None
    rows = {k: len(v) for k, v in ep.items()}
    if len(set(rows.values())) != 1:
        raise DatasetError(f"{path}: arrays disagree on the number of rows: {rows}")
    n = rows["observation"]
    m = _NAME.match(path.name)
    if m and int(m["len"]) != n - 1:
        raise DatasetError(f"{path}: file name says {m['len']} steps, arrays hold {n - 1} (+1 dummy row)")
    for k, v in ep.items():
        if not np.issubdtype(v.dtype, np.number):
            raise DatasetError(f"{path}: {k} has non-numeric dtype {v.dtype}")
        if not np.all(np.isfinite(v)):
            raise DatasetError(f"{path}: {k} contains NaN or infinite values")
    ep["reward"], ep["discount"] = ep["reward"].reshape(n), ep["discount"].reshape(n)
    if obs_dim is not None and ep["observation"].shape[1:] != (obs_dim,):
        raise DatasetError(f"{path}: observation has shape {ep['observation'].shape}, expected (T+1, {obs_dim})")
    if action_dim is not None and ep["action"].shape[1:] != (action_dim,):
        raise DatasetError(f"{path}: action has shape {ep['action'].shape}, expected (T+1, {action_dim})")
    return ep


def load(domain: str, algo: str, *, root=None, max_episodes: int | None = None,
         relabel_task: str | None = None) -> OfflineDataset:
    """An ExORL dataset as :class:`OfflineDataset`. With ``relabel_task`` the stored rewards
    are replaced by that task's rewards computed from the physics states."""
    files = episode_files(root, domain, algo)[:max_episodes]
    first = read_episode(files[0])
    dims = dict(obs_dim=first["observation"].shape[1], action_dim=first["action"].shape[1])
    episodes = [first] + [read_episode(p, **dims) for p in files[1:]]
    data = OfflineDataset.from_episodes(episodes, name=f"exorl/{domain}/{algo}")
    if relabel_task is not None:
        from .relabel import relabel

        data = data.with_reward(relabel(data, relabel_task))
    return data


def write_episode(folder: Path, idx: int, episode: dict) -> Path:
    """Write one episode atomically as ``<timestamp>_<idx>_<len>.npz``."""
    n = len(episode["observation"])
    for k in KEYS:
        if k not in episode:
            raise DatasetError(f"episode {idx} lacks {k!r}")
        if len(episode[k]) != n:
            raise DatasetError(f"episode {idx}: {k} has {len(episode[k])} rows, observation {n}")
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(episode[k]) for k in KEYS})
    path = Path(folder) / f"{time.strftime('%Y%m%dT%H%M%S')}_{idx}_{n - 1}.npz"
    atomic_write_bytes(path, buf.getvalue())
    return path


def existing_indices(folder: Path) -> set[int]:
    if not Path(folder).is_dir():
        return set()
    return {int(m["idx"]) for p in Path(folder).glob("*.npz") if (m := _NAME.match(p.name))}
