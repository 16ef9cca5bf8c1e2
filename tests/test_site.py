"""The static site: thesis captions, chapter status, pages, and (marker ``browser``) every
page loaded in headless Chromium."""

import os
import re
import shutil
import time
from pathlib import Path

import pytest

from thesislib import regenerate as RG
from thesislib import site as S
from thesislib.executed import clean_notebook, write_notebook

from sitecheck import Chromium, find_chromium

REPO = RG.REPO_ROOT
SCREENSHOTS = REPO / "_build" / "site-screenshots"
THESIS_TEX = next((p for p in (REPO.parent / "shared" / "thesis.tex", REPO / "shared" / "thesis.tex")
                   if p.is_file()), None)


def _artefact(number, kind):
    return next(a for a in S.load_artefacts() if a["number"] == number and a["kind"] == kind)


@pytest.mark.skipif(THESIS_TEX is None, reason="thesis.tex (../shared/) is not beside the checkout")
def test_thesis_artefacts_csv_is_up_to_date_with_the_thesis():
    rows = S.parse_thesis(THESIS_TEX.read_text(encoding="utf-8"))
    assert rows == S.load_artefacts(), "run: python -m thesislib site --captions-from ../shared/thesis.tex"


def test_committed_artefacts_carry_the_thesis_numbers():
    assert _artefact("2.2", "figure")["label"] == "fig: offline RL trajectory stitching"
    assert _artefact("5.2", "figure")["label"] == "fig: chapter5/emissions"
    assert _artefact("5.1", "table")["label"] == "table: chapter5/results"
    assert _artefact("E.4", "figure")["label"] == "fig: reward curves"
    assert _artefact("5", "chapter")["caption"] == "With No Prior Data"


def test_parse_thesis_numbers_figures_tables_and_appendices():
    tex = r"""\frontmatter
\chapter{Preface}
\begin{figure}\caption{not numbered: front matter}\end{figure}
\mainmatter
\chapter{One}\label{chapter: one}
% \begin{figure}\caption{a comment}\label{fig: commented}\end{figure}
\begin{figure}[t]\centering\caption{\textbf{First.} With {braces}.}\label{fig: one/first}\end{figure}
\begin{table}\caption{\label{table: one/t} A table.}\end{table}
\begin{wrapfigure}{l}{0.5\textwidth}\caption{Second}\label{fig: second}\end{wrapfigure}
\chapter*{Unnumbered}
\chapter{Two}
\begin{figure*}\caption[short]{Long}\label{fig: two}\end{figure*}
\appendix
\chapter{Extra}
\begin{figure}\caption{In the appendix}\label{fig: app}\end{figure}
"""
    rows = {(r["kind"], r["number"]): r for r in S.parse_thesis(tex)}
    assert rows[("chapter", "1")]["caption"] == "One" and rows[("chapter", "1")]["label"] == "chapter: one"
    assert rows[("figure", "1.1")]["label"] == "fig: one/first"
    assert rows[("figure", "1.1")]["caption"] == r"\textbf{First.} With {braces}."
    assert rows[("table", "1.1")]["label"] == "table: one/t" and rows[("table", "1.1")]["caption"] == "A table."
    assert rows[("figure", "1.2")]["label"] == "fig: second"
    assert rows[("figure", "2.1")]["caption"] == "Long"
    assert rows[("figure", "A.1")]["label"] == "fig: app"
    assert not any(r["label"] == "fig: commented" or "front matter" in r["caption"] for r in rows.values())
    assert len([r for r in rows.values() if r["kind"] == "chapter"]) == 3


def test_latex_captions_become_html():
    got = S.latex_to_html(r"\textbf{BC $\leftrightarrow$ RL.} ``Stitch'' 5\% of $\pi_{\beta}$ < 1 & more "
                          r"\citep{kumar2020, fu2020}, see Figure~\ref{fig: x} and {\color{Blue}{blue}} \textit{it}",
                          {"fig: x": "2.3"})
    assert got == ("<strong>BC ↔ RL.</strong> “Stitch” 5% of π<sub>β</sub> &lt; 1 &amp; more "
                   '<span class="cite">[kumar2020, fu2020]</span>, see Figure&nbsp;2.3 and blue <em>it</em>')


@pytest.mark.parametrize("chapter, name, kind, number", [
    (5, "emissions_temperature", "figure", "5.2"), (5, "load_shifting", "figure", "5.3"),
    (5, "system_id", "figure", "5.4"), (5, "daily_reward", "figure", "E.4"),
    (5, "results", "table", "5.1"), (5, "agent_decomposition", "table", "5.2"),
    (2, "trajectory_stitching", "figure", "2.2"), (2, "offline_continuum", "figure", "2.3"),
    (3, "overestimation", "figure", "3.2"), (3, "maze_coverage", "figure", "B.1"), (3, "didactic", "figure", "3.3"),
    (3, "all_task_performance", "figure", "3.4"), (3, "dataset_domain_performance", "figure", "3.5"), (3, "dataset_size_performance", "figure", "3.6"),
    (2, "value_iteration", "figure", None), (2, "memory", "figure", None),  # no such thesis figure
])
def test_outputs_are_matched_to_thesis_labels(chapter, name, kind, number):
    found = S.thesis_artefact(chapter, name, kind, S.load_artefacts())
    assert (found["number"] if found else None) == number


def test_readme_figures_table_names_existing_outputs():
    rows = S.readme_figures_table((REPO / "README.md").read_text(encoding="utf-8"))
    named = {(r["chapter"], r["name"]) for r in rows if r["name"]}
    assert {(2, "value_iteration"), (5, "results"), (5, "load_shifting")} <= named
    for chapter, name in named:
        folder = REPO / "figures" / f"ch{chapter:02d}"
        if (folder / "values.json").is_file():
            assert (folder / f"{name}.png").is_file() or (folder / f"{name}.csv").is_file(), (chapter, name)


def test_verdicts_csv_with_and_without_the_kind_column(tmp_path):
    old, new = tmp_path / "old.csv", tmp_path / "new.csv"
    old.write_text(",claim,holds,evidence\na.b,it holds,yes,e\nc.d,it fails,NO,f\n")
    new.write_text(',kind,claim,holds,evidence,rule\na.b,claim,x,yes,e,\nc.d,check,y,NO,f,"r, s"\n')
    assert [(v["key"], v["kind"], v["holds"]) for v in S.read_verdicts(old)] == [
        ("a.b", "claim", True), ("c.d", "claim", False)]
    assert [(v["kind"], v["holds"], v["rule"]) for v in S.read_verdicts(new)] == [
        ("claim", True, ""), ("check", False, "r, s")]


def test_verdicts_csv_with_the_verdict_column(tmp_path):
    """Today's files carry the state itself; older ones have it read from the evidence."""
    states = tmp_path / "states.csv"
    states.write_text("\n".join([",kind,claim,verdict,evidence,rule", "a,claim,x,holds,e,r", "b,claim,y,does not hold,f,r",
                                 "c,claim,z,not decided,g; not decided (fails by the comparison alone),r"]) + "\n")
    assert [(v["key"], v["holds"], v["state"]) for v in S.read_verdicts(states)] == [
        ("a", True, "holds"), ("b", False, "does not hold"), ("c", False, "not decided")]
    old = tmp_path / "old.csv"
    old.write_text(",kind,claim,holds,evidence,rule\nc,claim,z,NO,g; not decided (fails by the comparison alone),r\n")
    assert [v["state"] for v in S.read_verdicts(old)] == ["not decided"]


def _figures_with_an_executed_notebook(dest: Path) -> Path:
    """The committed figures/, plus (where none is committed yet) a Chapter 2 notebook
    "executed" without a kernel: its source with the references to its saved figures that
    regenerate's cleaning adds."""
    import jupytext

    shutil.copytree(REPO / "figures", dest)
    ch02 = dest / "ch02"
    target = ch02 / f"{RG.NOTEBOOKS[2]}.ipynb"
    if not target.exists():
        nb = jupytext.read(REPO / "notebooks" / f"{RG.NOTEBOOKS[2]}.py")
        clean_notebook(nb, figures_dir=ch02, replacements=[], chapter=2, preset="default")
        write_notebook(nb, target)
    return dest


@pytest.fixture(scope="module")
def built_site(tmp_path_factory):
    base = tmp_path_factory.mktemp("site")
    figures = _figures_with_an_executed_notebook(base / "figures")
    start = time.perf_counter()
    out = S.build_site(base / "site", figures=figures)
    return out, figures, time.perf_counter() - start


def test_site_shows_every_chapter_its_figures_captions_and_verdicts(built_site):
    site, figures, seconds = built_site
    assert seconds < 60
    index = (site / "index.html").read_text(encoding="utf-8")
    for number in RG.NOTEBOOKS:  # every chapter, with its status, whether or not it has a notebook
        assert f'id="status-ch{number:02d}"' in index
    assert "notebook not written yet" in index or all(
        (REPO / "notebooks" / f"{stem}.py").exists() for stem in RG.NOTEBOOKS.values())
    # the README's figures table links into the pages
    assert 'href="ch05/index.html#fig-load_shifting"' in index
    assert 'href="ch02/index.html#fig-value_iteration"' in index
    ch02 = (site / "ch02" / "index.html").read_text(encoding="utf-8")
    ch05 = (site / "ch05" / "index.html").read_text(encoding="utf-8")
    # each figure once as an anchor, beside its thesis number and caption where it has one
    for name in S.chapters(figures, REPO / "notebooks", S.load_artefacts())[0].figures:
        assert ch02.count(f'id="fig-{name}"') == 1, name
        assert (site / "ch02" / f"{name}.png").is_file()
    assert re.search(r'id="fig-trajectory_stitching".*?Thesis Figure 2\.2.*?Trajectory stitching in offline RL',
                     ch02, re.S)
    assert re.search(r'id="fig-emissions_temperature".*?Thesis Figure 5\.2.*?Energym performance', ch05, re.S)
    assert re.search(r'id="table-results".*?Thesis Table 5\.1', ch05, re.S)
    # the verdict tables: one ✔ / ✘ / – per row of verdicts.csv, in its state
    for page, chapter in ((ch02, "ch02"), (ch05, "ch05")):
        states = [v["state"] for v in S.read_verdicts(figures / chapter / "verdicts.csv")]
        assert states
        assert page.count("✔ holds</td>") == states.count("holds")
        assert page.count("✘ does not hold</td>") == states.count("does not hold")
        assert page.count("– not decided</td>") == states.count("not decided")
    # the notebook itself: prose and code from the executed notebook
    assert "Chapter 2 — Background, demonstrated" in ch02 and "jp-CodeCell" in ch02
    assert "value_iteration_demo" in ch02
    # nothing to fetch
    for page in S.site_pages(site):
        text = page.read_text(encoding="utf-8")
        assert not re.search(r"""<(script|link|img|iframe)[^>]+(src|href)=["']?(https?:)?//""", text), page


def test_the_readme_links_into_the_site_resolve(built_site):
    site, _, _ = built_site
    links = re.findall(r"\]\(_build/site/([^)#]+)#([^)]+)\)", (REPO / "README.md").read_text(encoding="utf-8"))
    assert len(links) >= 10
    for path, anchor in links:
        assert (site / path).is_file(), path
        assert f'id="{anchor}"' in (site / path).read_text(encoding="utf-8"), (path, anchor)


def test_the_builder_replaces_only_a_site_it_made(tmp_path):
    precious = tmp_path / "not-a-site"
    precious.mkdir()
    (precious / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not a site built here"):
        S.build_site(precious, figures=tmp_path / "none", notebooks=tmp_path / "none")
    assert (precious / "keep.txt").read_text() == "mine"
    site = S.build_site(tmp_path / "site", figures=tmp_path / "none", notebooks=tmp_path / "none")
    (site / "stale.html").write_text("from an earlier build")
    S.build_site(site, figures=tmp_path / "none", notebooks=tmp_path / "none")
    assert not (site / "stale.html").exists() and (site / "index.html").is_file()


def test_a_new_chapter_appears_without_changes_to_the_site(tmp_path, monkeypatch):
    monkeypatch.setitem(RG.NOTEBOOKS, 9, "ch09_future_work")
    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    (notebooks / "ch09_future_work.py").write_text('# %% [markdown]\n# # Chapter 9 — soon\n# %%\nx = 1\n')
    out = S.build_site(tmp_path / "site", figures=tmp_path / "no-figures", notebooks=notebooks)
    index = (out / "index.html").read_text(encoding="utf-8")
    assert 'id="status-ch09"' in index and "notebook written, not regenerated yet" in index
    assert "Chapter 2" in index and "notebook not written yet" in index  # no source in this folder
    page = (out / "ch09" / "index.html").read_text(encoding="utf-8")
    assert "Chapter 9 — soon" in page and "not kept yet" in page
    assert not (out / "ch02").exists()


# ---------------------------------------------------------------------------------------
# In a browser

@pytest.fixture(scope="module")
def chromium():
    """A headless Chromium; the test is skipped where none is installed, unless
    ``THESISLIB_REQUIRE_BROWSER`` is set (CI installs Debian's ``chromium``)."""
    binary = find_chromium()
    if binary is None:
        message = "no Chromium found (Debian: apt-get install chromium; or set $CHROMIUM)"
        if os.environ.get("THESISLIB_REQUIRE_BROWSER"):
            pytest.fail(message + " and THESISLIB_REQUIRE_BROWSER is set")
        pytest.skip(message)
    with Chromium(binary) as c:
        yield c


@pytest.mark.browser
def test_every_page_renders_in_headless_chromium(chromium, built_site):
    site, figures, _ = built_site
    if SCREENSHOTS.exists():
        shutil.rmtree(SCREENSHOTS)
    pages = list(S.site_pages(site))
    assert len(pages) >= 3
    results = {}
    for page in pages:
        rel = page.relative_to(site).with_suffix("").as_posix().replace("/", "_")
        results[page.relative_to(site).as_posix()] = chromium.check(page, site, SCREENSHOTS / f"{rel}.png")
    problems = {page: r["problems"] for page, r in results.items() if r["problems"]}
    assert not problems
    # every figure of a chapter is an image that decoded (beside the notebook's own images)
    ch02 = S.chapters(figures, REPO / "notebooks", S.load_artefacts())[0]
    assert results["ch02/index.html"]["images"] >= len(ch02.figures) > 0
    assert results["index.html"]["links"] > len(RG.NOTEBOOKS)
    for page in results:
        shot = SCREENSHOTS / (Path(page).with_suffix("").as_posix().replace("/", "_") + ".png")
        assert shot.stat().st_size > 10_000, shot


@pytest.mark.browser
def test_the_browser_check_reports_missing_images_broken_links_and_errors(tmp_path, chromium):
    (tmp_path / "other.html").write_text('<!DOCTYPE html><html><body><p id="here">x</p></body></html>')
    bad = tmp_path / "bad.html"
    bad.write_text('<!DOCTYPE html><html><head><title>bad</title></head><body>'
                   '<img src="missing.png"><a href="other.html#here">ok</a><a href="other.html#gone">x</a>'
                   '<a href="nowhere.html">y</a><a href="#top">z</a>'
                   '<script>throw new Error("boom on purpose")</script></body></html>')
    problems = chromium.check(bad, tmp_path)["problems"]
    text = "\n".join(problems)
    assert "missing image: missing.png" in text
    assert "broken link: other.html#gone: no #gone in other.html" in text
    assert "broken link: nowhere.html: no such file" in text
    assert "broken link: #top: no #top in bad.html" in text
    assert "boom on purpose" in text
    assert "other.html#here" not in text
    good = chromium.check(tmp_path / "other.html", tmp_path)
    assert good["problems"] == []


def test_a_claim_not_decided_is_shown_apart_from_holds_and_fails(tmp_path):
    path = tmp_path / "verdicts.csv"
    path.write_text(',kind,claim,holds,evidence,rule\n'
                    'a,claim,x,yes,P = 0.7 [0.6 0.8],\n'
                    'b,claim,y,NO,P = 0.4 [0.3 0.45],\n'
                    'c,claim,z,NO,"P = 0.4 [0.3, 0.5]; not decided (fails by the comparison alone): the sanity check fails",\n')
    rows = S.read_verdicts(path)
    assert [v["state"] for v in rows] == ["holds", "does not hold", "not decided"]
    page = S.verdict_table(rows, "claim")
    assert page.count("✔ holds</td>") == 1 and page.count("✘ does not hold</td>") == 1
    assert page.count("– not decided</td>") == 1


def test_readme_results_at_a_glance_counts_the_committed_verdicts():
    """Each chapter's row of "Results at a glance" gives the claim counts of its committed
    ``figures/chNN/verdicts.csv``: a regeneration that moves a verdict must move the row."""
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Results at a glance", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| (\d) \| (\d+) of (\d+) \| (\d+) \| (\d+) \|", section, flags=re.M)
    assert {int(r[0]) for r in rows} == {2, 3, 4, 5}, rows
    for chapter, holds, total, fails, undecided in rows:
        path = REPO / "figures" / f"ch{int(chapter):02d}" / "verdicts.csv"
        states = [v["state"] for v in S.read_verdicts(path) if v["kind"] == "claim"]
        counted = (states.count("holds"), len(states), states.count("does not hold"), states.count("not decided"))
        assert tuple(map(int, (holds, total, fails, undecided))) == counted, (chapter, counted)
