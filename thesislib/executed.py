"""The executed chapter notebook, kept beside the figures it made.

``regenerate`` saves each chapter's executed notebook as ``figures/chNN/chNN_*.ipynb``
(with the figures, replaced only when the notebook succeeds), so the reproduction can be
read without running it. :func:`clean_notebook` makes that file small and deterministic:
regenerating unchanged code gives the same bytes.

- Notebook metadata keeps only the kernel's name and language (no papermill timings, no
  Python version, no input/output paths); cell metadata keeps only ``tags``; cell ids are
  numbered (``cell-000``, ...) instead of random.
- Absolute paths in sources and text outputs (the staging folder, the results cache, the
  repository, the Python prefix, the home folder) become relative or placeholders
  (``figures/ch02``, ``<results>``, ``<repo>``, ``<python>``, ``~``); so does the
  kernel's temporary folder in warnings and tracebacks (``<ipykernel>/``).
- Consecutive stream outputs of one stream are merged (how a kernel splits its output
  into messages depends on timing).
- A figure that the cell saved with ``report.figure(fig, "name")`` is shown as a
  reference to ``name.png`` in the same folder (a Markdown image with
  ``metadata.thesislib.figure = name``) instead of an embedded copy; the inline copies of
  those figures are dropped, so the file is the same whichever matplotlib backend the
  kernel had. Other images stay embedded (the inline backend's 110 dpi).
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path

FIGURE_CALL = re.compile(r"""\.figure\((.*),\s*(?:name\s*=\s*)?["']([A-Za-z0-9_.\-]+)["']\s*\)""")
_TEXT_MIMES = ("text/plain", "text/html", "text/markdown", "text/latex")


def saved_figures(source: str, figures_dir: Path) -> list[str]:
    """Names of the figures a cell saves (``<obj>.figure(..., "name")`` calls whose
    ``name.png`` exists in ``figures_dir``), in order."""
    names: list[str] = []
    for line in source.splitlines():
        for match in FIGURE_CALL.finditer(line):
            name = match.group(2)
            if name not in names and (figures_dir / f"{name}.png").is_file():
                names.append(name)
    return names


def figure_reference(name: str):
    """A display output that shows ``name.png`` from the notebook's folder."""
    import nbformat

    return nbformat.v4.new_output(
        "display_data",
        data={"text/markdown": f"![{name}]({name}.png)",
              "text/plain": f"<figure {name}: {name}.png, {name}.pdf>"},
        metadata={"thesislib": {"figure": name}})


def _is_inline_figure(out) -> bool:
    data = out.get("data", {})
    return (out.get("output_type") in ("display_data", "execute_result") and "image/png" in data
            and str(data.get("text/plain", "")).startswith("<Figure"))


# where ipykernel puts a cell's code: a temporary folder named after the kernel's process id
_CELL_FILE = re.compile(r"""[^\s'"]*ipykernel_\d+/""")


def _replace(text, replacements: Sequence[tuple[str, str]]):
    if isinstance(text, list):
        text = "".join(text)
    text = _CELL_FILE.sub("<ipykernel>/", text)
    for old, new in replacements:
        # a whole path only: "/root" is not replaced inside "/rootfs"
        text = re.sub(re.escape(old) + r"(?![^/\\\s'\"),:;\]}>])", lambda _: new, text)
    return text


def path_replacements(pairs: Sequence[tuple[str | os.PathLike, str]]) -> list[tuple[str, str]]:
    """``(absolute path, shown as)`` pairs, also in their resolved form, longest first (so
    a folder inside another is replaced before it); the Python prefix and home folder are
    added."""
    found: dict[str, str] = {}
    extra = [(sys.prefix, "<python>"), (sys.base_prefix, "<python>"), (Path.home(), "~")]
    for path, shown in [*pairs, *extra]:
        for form in (str(path), str(Path(path).resolve())):
            if len(form) > 1 and form not in found:
                found[form] = shown
    return sorted(found.items(), key=lambda kv: -len(kv[0]))


def clean_notebook(nb, *, figures_dir: Path, replacements: Sequence[tuple[str, str]],
                   chapter: int, preset: str):
    """``nb`` (an executed notebook, changed in place and returned) made deterministic;
    see the module docstring. ``figures_dir`` holds the figures the notebook saved."""
    import nbformat

    kernel = nb.metadata.get("kernelspec") or {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata = nbformat.from_dict({
        "kernelspec": {k: kernel[k] for k in ("display_name", "language", "name") if k in kernel},
        "language_info": {"name": nb.metadata.get("language_info", {}).get("name", "python")},
        "thesislib": {"chapter": chapter, "preset": preset},
    })
    nb.nbformat, nb.nbformat_minor = 4, 5
    for index, cell in enumerate(nb.cells):
        cell.id = f"cell-{index:03d}"
        tags = list(cell.get("metadata", {}).get("tags", []))
        cell.metadata = nbformat.from_dict({"tags": tags} if tags else {})
        cell.source = _replace(cell.source, replacements)
        if cell.cell_type != "code":
            cell.pop("outputs", None)
            cell.pop("execution_count", None)
            continue
        outputs = []
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                out.text = _replace(out.get("text", ""), replacements)
                if outputs and outputs[-1].get("output_type") == "stream" and outputs[-1].name == out.name:
                    outputs[-1].text += out.text
                    continue
            elif out.get("output_type") == "error":
                out.traceback = [_replace(line, replacements) for line in out.get("traceback", [])]
                out.evalue = _replace(out.get("evalue", ""), replacements)
            else:
                for mime in _TEXT_MIMES:
                    if mime in out.get("data", {}):
                        out.data[mime] = _replace(out.data[mime], replacements)
            outputs.append(out)
        names = saved_figures(cell.source, figures_dir)
        if names:
            inline = [o for o in outputs if _is_inline_figure(o)]
            if len(inline) in (0, len(names)):  # the saved figures, shown by the inline backend
                outputs = [o for o in outputs if not _is_inline_figure(o)]
            outputs += [figure_reference(name) for name in names]
        cell.outputs = outputs
    return nb


def write_notebook(nb, path: Path) -> Path:
    """Write ``nb`` as nbformat's standard JSON (sorted keys, one-space indent, a final
    newline) through a temporary file."""
    import nbformat

    nbformat.validate(nb)
    text = nbformat.writes(nb, version=4)
    if not text.endswith("\n"):
        text += "\n"
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def keep_executed(executed: Path, target: Path, *, figures_dir: Path, chapter: int, preset: str,
                  replacements: Sequence[tuple[str | os.PathLike, str]]) -> Path:
    """Read papermill's ``executed`` notebook, clean it (:func:`clean_notebook`) and write
    it to ``target``."""
    import nbformat

    nb = nbformat.read(str(executed), as_version=4)
    clean_notebook(nb, figures_dir=Path(figures_dir), replacements=path_replacements(replacements),
                   chapter=chapter, preset=preset)
    return write_notebook(nb, target)
