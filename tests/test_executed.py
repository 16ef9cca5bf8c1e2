"""The executed notebook kept by regenerate: small, deterministic, replaced only on success."""

import json
import re

import nbformat
import pytest

from thesislib import regenerate as RG
from thesislib.executed import clean_notebook, path_replacements, saved_figures

# a tiny stand-in for a chapter notebook: absolute paths in its output, a saved figure, a
# table, several prints, a warning
FAKE = '''# %% [markdown]
# # A fake chapter
# %% tags=["parameters"]
PRESET = "default"
DEVICE = "auto"
EXECUTOR = "local"
EXECUTOR_OPTIONS = {}
OUT_DIR = None
RESULTS_DIR = None
PROGRESS = True
# %%
import sys, warnings
import matplotlib.pyplot as plt
import pandas as pd
from thesislib.regenerate import notebook_paths
from thesislib.report import Report
OUT_DIR, RESULTS_DIR = notebook_paths(2, PRESET, OUT_DIR, RESULTS_DIR)
report = Report(OUT_DIR, chapter=2, preset=PRESET)
print("writing to", OUT_DIR)
print("results in", RESULTS_DIR, flush=True)
print("python at", sys.prefix)
warnings.warn("a warning with a path " + str(OUT_DIR))
# %%
fig, ax = plt.subplots(figsize=(3, 2))
ax.plot([0, 1, 2], [0, 1, 4])
report.figure(fig, "curve")
# %%
df = pd.DataFrame({"claim": ["a"], "holds": ["yes"]})
report.table(df, "verdicts")
df
# %%
print("wrote", report.write())
'''


def _regenerate(tmp_path, out, build, nb_text=FAKE):
    nb = tmp_path / "notebooks"
    nb.mkdir(exist_ok=True)
    (nb / f"{RG.NOTEBOOKS[2]}.py").write_text(nb_text)
    [outcome] = RG.regenerate(preset="smoke", chapters=[2], executor="serial", out=out, build=build,
                              results=tmp_path / "res", notebooks_dir=nb, progress=False,
                              stream=open("/dev/null", "w"))
    return outcome


@pytest.mark.notebook
def test_executed_notebook_is_kept_deterministic_and_replaced_only_on_success(tmp_path, monkeypatch):
    out_a, out_b = tmp_path / "figs-a", tmp_path / "elsewhere" / "figs-b"
    first = _regenerate(tmp_path, out_a, tmp_path / "build-a")
    assert first.status == "ok", first.message
    kept = out_a / "ch02" / f"{RG.NOTEBOOKS[2]}.ipynb"
    text = kept.read_text()
    # no absolute paths, timestamps, kernel ids or execution metadata
    assert str(tmp_path) not in text and str(RG.REPO_ROOT) not in text
    assert not re.search(r"\d{4}-\d\d-\d\dT\d\d:\d\d", text)
    for word in ("papermill", "start_time", "end_time", "duration", "\"execution\"", "version"):
        assert word not in text, word
    nb = nbformat.read(kept, as_version=4)
    nbformat.validate(nb)
    assert set(nb.metadata) == {"kernelspec", "language_info", "thesislib"}
    assert nb.metadata.thesislib == {"chapter": 2, "preset": "smoke"}
    assert [c.id for c in nb.cells] == [f"cell-{i:03d}" for i in range(len(nb.cells))]
    code = [c for c in nb.cells if c.cell_type == "code"]
    # the injected parameters show the output folder as a placeholder, not the staging path
    injected = next(c for c in code if "injected-parameters" in c.metadata.get("tags", []))
    assert 'OUT_DIR = "<out>/ch02"' in injected.source
    assert 'RESULTS_DIR = "<results>"' in injected.source
    # prints of one cell are one stream output; paths in them replaced
    streams = [o for o in code[2].outputs if o.output_type == "stream" and o.name == "stdout"]
    assert len(streams) == 1
    assert streams[0].text == "writing to <out>/ch02\nresults in <results>\npython at <python>\n"
    # the saved figure is referenced as the file beside the notebook, not embedded
    [ref] = code[3].outputs[-1:]
    assert ref.metadata == {"thesislib": {"figure": "curve"}}
    assert ref.data["text/markdown"] == "![curve](curve.png)"
    assert (out_a / "ch02" / "curve.png").is_file()
    assert "image/png" not in text
    run = json.loads((out_a / "ch02" / "run.json").read_text())
    assert run["preset"] == "smoke" and run["notebook"] == kept.name and run["wall_time_s"] > 0

    # the same code again into another folder, with another build folder and the inline
    # backend (so the kernel embeds the figure this time): the same bytes
    monkeypatch.delenv("MPLBACKEND", raising=False)
    assert _regenerate(tmp_path, out_b, tmp_path / "build-b").status == "ok"
    inline = nbformat.read(tmp_path / "build-b" / f"{RG.NOTEBOOKS[2]}.ipynb", as_version=4)
    assert any("image/png" in o.get("data", {}) for c in inline.cells for o in c.get("outputs", []))
    assert (out_b / "ch02" / kept.name).read_bytes() == kept.read_bytes()

    # a failing notebook leaves the kept one (and its figures) as they were
    failing = _regenerate(tmp_path, out_a, tmp_path / "build-a",
                          FAKE.replace("import sys, warnings", 'raise RuntimeError("on purpose")'))
    assert failing.status == "failed"
    assert kept.read_text() == text
    # a changed notebook replaces it
    changed = _regenerate(tmp_path, out_a, tmp_path / "build-a", FAKE.replace("[0, 1, 4]", "[0, 2, 4]"))
    assert changed.status == "ok"
    assert "[0, 2, 4]" in kept.read_text()


def test_clean_notebook_without_a_kernel(tmp_path):
    (tmp_path / "a.png").write_bytes(b"png")
    nb = nbformat.v4.new_notebook(metadata={"papermill": {"start_time": "2026-01-01T00:00:00"},
                                            "kernelspec": {"name": "python3", "display_name": "Python 3",
                                                           "language": "python"},
                                            "language_info": {"name": "python", "version": "3.12.9"}})
    cell = nbformat.v4.new_code_cell(f'report.figure(make(x, "b"), "a")\nprint("{tmp_path}/a.png")',
                                     metadata={"execution": {"iopub.status.busy": "t"}, "tags": ["x"]})
    cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text=f"{tmp_path}/a.png\n"),
                    nbformat.v4.new_output("stream", name="stderr", text="warn\n"),
                    nbformat.v4.new_output("stream", name="stderr", text="more\n"),
                    nbformat.v4.new_output("display_data", data={"image/png": "iVBOR",
                                                                 "text/plain": "<Figure size 3x2>"})]
    nb.cells = [nbformat.v4.new_markdown_cell("# t"), cell]
    clean_notebook(nb, figures_dir=tmp_path, replacements=path_replacements([(tmp_path, "<out>")]),
                   chapter=5, preset="default")
    assert nb.metadata == {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
                           "language_info": {"name": "python"}, "thesislib": {"chapter": 5, "preset": "default"}}
    assert cell.metadata == {"tags": ["x"]} and cell.id == "cell-001"
    assert cell.source.endswith('print("<out>/a.png")')
    assert [(o.output_type, o.get("name"), o.get("text")) for o in cell.outputs[:2]] == [
        ("stream", "stdout", "<out>/a.png\n"), ("stream", "stderr", "warn\nmore\n")]
    assert len(cell.outputs) == 3 and cell.outputs[2].metadata == {"thesislib": {"figure": "a"}}


@pytest.mark.parametrize("source, names", [
    ('report.figure(FIG.value_iteration_figure(vi), "a")', ["a"]),
    ("report.figure(fig, name='a')\nreport.figure(fig, \"b\")", ["a", "b"]),
    ('report.figure(fig, "missing")', []),   # no missing.png: not a saved figure
    ("fig = plt.figure(figsize=(3, 2))", []),
])
def test_saved_figures_are_read_from_the_cell(tmp_path, source, names):
    for name in ("a", "b"):
        (tmp_path / f"{name}.png").write_bytes(b"png")
    assert saved_figures(source, tmp_path) == names
