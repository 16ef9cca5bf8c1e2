"""thesislib: a literate reproduction of *On Zero-Shot Reinforcement Learning* (Jeen, 2024).

The package is ordinary Python that the chapter notebooks in ``notebooks/`` import.
Start with :mod:`thesislib.presets` (how big a run is), :mod:`thesislib.results`
(cached, resumable runs) and :mod:`thesislib.sweep` (where runs are computed).
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("thesislib")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

__all__ = ["__version__"]
