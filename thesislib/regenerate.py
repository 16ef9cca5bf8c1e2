"""Regenerate the thesis's figures and tables by executing the chapter notebooks.

Each chapter notebook is a jupytext percent file ``notebooks/chNN_*.py``. It is
converted to ``.ipynb`` and executed by papermill with the run's parameters injected
after its ``parameters`` cell. A notebook writes its figures, tables and ``values.json``
into a staging folder; only when it finishes are they moved into ``<out>/chNN/``, so a
failing notebook never erases the figures of an earlier good run, and never stops the
other chapters.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .presets import get_preset
from .sweep import EXECUTORS
from .utils import DEVICES

REPO_ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = {
    2: "ch02_background",
    3: "ch03_conservative_fb",
    4: "ch04_memory",
    5: "ch05_pearl",
}


class UnknownChapterError(ValueError):
    pass


@dataclasses.dataclass
class NotebookOutcome:
    chapter: int
    notebook: str
    status: str  # "ok" | "failed" | "missing"
    wall_time_s: float
    message: str = ""
    executed: Path | None = None
    out_dir: Path | None = None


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


def run_notebook(chapter: int, *, preset: str, device: str = "auto", executor: str = "local",
                 out: Path, build: Path, results: Path, notebooks_dir: Path | None = None,
                 progress: bool = True, extra_parameters: dict | None = None) -> NotebookOutcome:
    """Execute one chapter notebook; never raises for a failure inside the notebook."""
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
                  "OUT_DIR": str(staging), "RESULTS_DIR": str(results), "PROGRESS": False}
    parameters.update(extra_parameters or {})
    start = time.perf_counter()
    try:
        pm.execute_notebook(str(input_nb), str(executed), parameters=parameters,
                            kernel_name="python3", cwd=str(REPO_ROOT), progress_bar=progress,
                            log_output=False)
    except pm.PapermillExecutionError as err:
        where = f"cell {err.exec_count} (index {err.cell_index})"
        msg = f"{where}: {err.ename}: {err.evalue}"
        return NotebookOutcome(chapter, stem, "failed", time.perf_counter() - start,
                               msg + f" -- executed notebook kept at {executed}", executed)
    except Exception as err:  # kernel died, bad notebook, ...  # noqa: BLE001
        return NotebookOutcome(chapter, stem, "failed", time.perf_counter() - start,
                               f"{type(err).__name__}: {err}", executed)
    target = out / f"ch{chapter:02d}"
    _replace_dir(staging, target)
    return NotebookOutcome(chapter, stem, "ok", time.perf_counter() - start, "", executed, target)


def regenerate(*, preset: str = "default", chapters: Sequence[int] | None = None,
               device: str = "auto", executor: str = "local", out: str | os.PathLike | None = None,
               build: str | os.PathLike | None = None, results: str | os.PathLike | None = None,
               notebooks_dir: str | os.PathLike | None = None, progress: bool = True,
               stream=None) -> list[NotebookOutcome]:
    """Execute the chapter notebooks and print a summary; see ``python -m thesislib regenerate -h``."""
    stream = stream or sys.stdout
    get_preset(preset)  # raises with the list of valid presets
    if device not in DEVICES:
        raise ValueError(f"unknown device {device!r}; valid devices are: {', '.join(DEVICES)}")
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; valid executors are: {', '.join(EXECUTORS)}")
    if chapters is None:
        chapters = available_chapters(notebooks_dir)
    bad = [c for c in chapters if c not in NOTEBOOKS]
    if bad:
        raise UnknownChapterError(f"unknown chapter(s) {bad}; chapters are {sorted(NOTEBOOKS)}")
    out = Path(out).resolve() if out else default_out(preset)
    build = Path(build).resolve() if build else REPO_ROOT / "_build" / preset
    results = Path(results).resolve() if results else Path(
        os.environ.get("THESISLIB_RESULTS", REPO_ROOT / "results")).resolve()
    outcomes = []
    for chapter in chapters:
        print(f"[thesislib] chapter {chapter}: {NOTEBOOKS[chapter]} (preset {preset})",
              file=stream, flush=True)
        outcome = run_notebook(chapter, preset=preset, device=device, executor=executor,
                               out=out, build=build, results=results,
                               notebooks_dir=Path(notebooks_dir) if notebooks_dir else None,
                               progress=progress)
        outcomes.append(outcome)
        print(f"[thesislib]   -> {outcome.status} in {outcome.wall_time_s:.1f} s"
              + (f": {outcome.message}" if outcome.message else ""), file=stream, flush=True)
    print(summary_table(outcomes), file=stream, flush=True)
    return outcomes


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
