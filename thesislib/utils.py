"""Seeding and device selection, from one place."""

from __future__ import annotations

import random

import numpy as np

DEVICES = ("auto", "cpu", "cuda")


class DeviceUnavailableError(RuntimeError):
    """A device was asked for that this machine does not have (CUDA without a GPU)."""


def seed_everything(seed: int) -> np.random.Generator:
    """Seed Python, numpy's global RNG and torch (CPU and CUDA); return a fresh Generator.

    Code in this package passes the returned generator (or a ``torch.Generator``) around
    explicitly; the global seeds are for third-party code that draws from global state.
    Environments are seeded separately with the same integer (``task_kwargs={'random': seed}``).
    """
    seed = int(seed)
    random.seed(seed)
    np.random.seed(seed % 2**32)
    try:
        import torch

        torch.manual_seed(seed)
        if torch.cuda.is_available():  # pragma: no cover - no GPU in CI
            torch.cuda.manual_seed_all(seed)
    except ImportError:  # pragma: no cover
        pass
    return np.random.default_rng(seed)


def select_device(name="auto"):
    """``"auto"`` picks CUDA when present, else CPU; ``"cuda"`` without a GPU is an error.
    A ``torch.device`` is returned as it is, after the same check."""
    import torch

    if isinstance(name, torch.device):
        if name.type == "cuda" and not torch.cuda.is_available():
            raise DeviceUnavailableError(f"device {str(name)!r} was asked for but torch sees no CUDA GPU; "
                                         "use --device cpu or --device auto")
        return name
    if name not in DEVICES:
        raise ValueError(f"unknown device {name!r}; valid devices are: {', '.join(DEVICES)}")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise DeviceUnavailableError("device 'cuda' was asked for but torch sees no CUDA GPU; "
                                     "use --device cpu or --device auto")
    return torch.device(name)


def resolve_device(name: str = "auto", executor: str = "local") -> str:
    """The device name the runs of a notebook get ("cpu" or "cuda"), resolved where the
    notebook runs: ``select_device(name)`` (so ``"cuda"`` without CUDA is an error here,
    before any run starts). With a remote executor (submitit, ray) ``"cuda"`` is passed on
    unchecked: the workers' machines are the ones that need it, and each run checks
    (:func:`run_device`)."""
    if name == "cuda" and executor in ("submitit", "ray"):
        return "cuda"
    return str(select_device(name))


def run_device(name: str):
    """The ``torch.device`` a run's config names: ``"cpu"`` or ``"cuda"`` (``"cuda:N"``).

    Configs hold a resolved device (``str(select_device(DEVICE))``), not ``"auto"``: the
    device is part of a run's key, so "auto" would let one key stand for numbers from
    different devices. A config that names CUDA fails clearly where there is none."""
    import torch

    if not isinstance(name, str) or not (name == "cpu" or name == "cuda" or name.startswith("cuda:")):
        raise ValueError(f"a run's device must be 'cpu' or 'cuda' (resolve 'auto' with select_device), got {name!r}")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise DeviceUnavailableError(f"this run was configured for device {name!r} but torch sees no CUDA GPU "
                                     "here; run it with --device cpu (a different run: the device is part of its key)")
    return torch.device(name)


# ------------------------------------------------------------------ config checks
def check_choice(owner: str, name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{owner}.{name} must be one of {tuple(choices)}, not {value!r}")


def check_positive(owner: str, **values) -> None:
    for name, value in values.items():
        if not value > 0:
            raise ValueError(f"{owner}.{name} must be positive, not {value!r}")


def check_unit_interval(owner: str, **values) -> None:
    for name, value in values.items():
        if not 0 < value <= 1:
            raise ValueError(f"{owner}.{name} must lie in (0, 1], not {value!r}")

