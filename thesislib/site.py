"""A static site of the reproduction, readable without running anything.

``python -m thesislib site`` (or ``make site``) writes ``_build/site/``: ``index.html``
with every chapter of :data:`thesislib.regenerate.NOTEBOOKS` and its status (the preset its
figures were made at, the executed notebook kept or not, the claims of the thesis that hold
and fail, the wall time of the run), the README's figures table with links into the
pages, and one page per chapter, ``chNN/index.html``: its verdicts (✔ / ✘), every
figure beside the thesis's figure number and caption, its tables, and the executed
notebook ``figures/chNN/chNN_*.ipynb`` rendered by nbconvert (the notebook's source
only, marked so, where it has not been executed and kept yet). Each chapter's files from
``figures/chNN/`` are copied beside its page.

Nothing is fetched: nbconvert's ``lab`` template without its require.js, MathJax and
mermaid scripts (formulas show as TeX), and a small style sheet. The thesis's figure and
table numbers and captions come from ``thesislib/reference/thesis_artefacts.csv``,
extracted from ``thesis.tex`` by :func:`write_thesis_artefacts` (``python -m thesislib
site --captions-from thesis.tex``); an output is matched to a thesis label by name (the
words of ``load_shifting`` are those of ``fig: chapter5/load-shifting``) or through
:data:`THESIS_LABELS`.
"""

from __future__ import annotations

import csv
import html
import io
import json
import os
import re
import shutil
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from .analysis import STATES, state_of  # noqa: F401  (STATES: the three states a verdict is shown in)
from .regenerate import NOTEBOOKS, REPO_ROOT

SITE_DIR = REPO_ROOT / "_build" / "site"
ARTEFACTS_CSV = Path(__file__).resolve().parent / "reference" / "thesis_artefacts.csv"
ARTEFACT_COLUMNS = ("label", "kind", "number", "chapter", "caption")

# outputs whose names do not carry the words of their thesis label: (chapter, output) -> label
THESIS_LABELS = {
    (5, "daily_reward"): "fig: reward curves",
    (3, "maze_coverage"): "fig: exorl-dataset-heatmap",
}

# ---------------------------------------------------------------------------------------
# The thesis: chapters, figure and table numbers, captions


_FLOATS = {"figure": "figure", "figure*": "figure", "wrapfigure": "figure",
           "table": "table", "table*": "table", "longtable": "table", "sidewaystable": "table"}
_TOKEN = re.compile(r"\\(mainmatter|appendix|chapter|begin|end|caption|label)\b(\*?)")


def _group(text: str, i: int) -> tuple[str, int]:
    """The brace group starting at (or after whitespace from) ``text[i]``: its content and
    the index after it."""
    while i < len(text) and text[i].isspace():
        i += 1
    if i >= len(text) or text[i] != "{":
        return "", i
    depth, j = 0, i
    while j < len(text):
        ch = text[j]
        if ch == "\\":
            j += 2
            continue
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
            if depth == 0:
                return text[i + 1:j], j + 1
        j += 1
    return text[i + 1:], len(text)


def _strip_comments(tex: str) -> str:
    return "\n".join(re.sub(r"(?<!\\)%.*", "", line) for line in tex.splitlines())


def parse_thesis(tex: str) -> list[dict]:
    """Every chapter (``kind`` chapter: its title) and every captioned figure and table of
    the main matter and appendices with its number (``2.3``, ``A.1``), label and LaTeX
    caption, in document order."""
    tex = _strip_comments(tex)
    rows: list[dict] = []
    main, appendix, chapter = False, False, 0
    counters = {"figure": 0, "table": 0}
    floats: list[dict] = []  # open float environments
    pos = 0
    while (m := _TOKEN.search(tex, pos)) is not None:
        word, star = m.group(1), m.group(2)
        pos = m.end()
        if word == "mainmatter":
            main = True
        elif word == "appendix":
            appendix, chapter = True, 0
        elif word == "chapter" and main and not star:
            if pos < len(tex) and tex[pos] == "[":
                pos = tex.index("]", pos) + 1
            title, pos = _group(tex, pos)
            chapter += 1
            counters = {"figure": 0, "table": 0}
            number = chr(ord("A") + chapter - 1) if appendix else str(chapter)
            label = re.search(r"\s*\\label\{([^}]*)\}", tex[pos:pos + 200])
            rows.append({"label": label.group(1) if label and tex[pos:pos + 200].lstrip().startswith("\\label")
                         else "", "kind": "chapter", "number": number, "chapter": number, "caption": title})
        elif word in ("begin", "end"):
            env, after = _group(tex, pos)
            env_name = env + ("*" if star else "")
            if env_name in _FLOATS:
                if word == "begin":
                    floats.append({"kind": _FLOATS[env_name], "row": None})
                elif floats:
                    floats.pop()
            pos = after
        elif word == "caption" and floats and main and chapter:
            if pos < len(tex) and tex[pos] == "[":
                pos = tex.index("]", pos) + 1
            caption, pos = _group(tex, pos)
            kind = floats[-1]["kind"]
            counters[kind] += 1
            number = chr(ord("A") + chapter - 1) if appendix else str(chapter)
            inner = re.search(r"\\label\{([^}]*)\}", caption)
            row = {"label": inner.group(1) if inner else "", "kind": kind,
                   "number": f"{number}.{counters[kind]}", "chapter": number,
                   "caption": re.sub(r"\\label\{[^}]*\}", "", caption).strip()}
            rows.append(row)
            floats[-1]["row"] = row
        elif word == "label" and floats:
            label, pos = _group(tex, pos)
            row = floats[-1]["row"]
            if row is not None and not row["label"]:
                row["label"] = label
    return rows


def write_thesis_artefacts(tex_path: str | os.PathLike, csv_path: str | os.PathLike = ARTEFACTS_CSV) -> Path:
    """Extract :func:`parse_thesis` from ``tex_path`` into ``csv_path``."""
    rows = parse_thesis(Path(tex_path).read_text(encoding="utf-8"))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=ARTEFACT_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    Path(csv_path).write_text(buf.getvalue(), encoding="utf-8")
    return Path(csv_path)


def load_artefacts(csv_path: str | os.PathLike = ARTEFACTS_CSV) -> list[dict]:
    path = Path(csv_path)
    if not path.exists():
        return []
    with path.open(encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


_STOP = {"chapter", "fig", "figure", "table", "the", "of", "a", "and", "in"}


def _words(text: str) -> set[str]:
    text = re.sub(r"^(fig|table)\s*:\s*", "", text.lower())
    text = re.sub(r"^chapter\d*/", "", text)
    # the first 8 letters stand for a word: "overestimation" matches "overestimate"
    return {w[:8] for w in re.split(r"[^a-z0-9]+", text) if w and w not in _STOP}


def thesis_artefact(chapter: int, name: str, kind: str, artefacts: list[dict]) -> dict | None:
    """The thesis figure/table an output ``name`` of ``chapter`` reproduces: the one named in
    :data:`THESIS_LABELS`, else the only one of the chapter whose label's words contain the
    output's words or are contained in them (``emissions_temperature`` -> ``fig:
    chapter5/emissions``); None when there is no such single one."""
    by_label = {a["label"]: a for a in artefacts if a["label"]}
    if (chapter, name) in THESIS_LABELS:
        return by_label.get(THESIS_LABELS[(chapter, name)])
    words = _words(name)
    if not words:
        return None
    found = [a for a in artefacts if a["kind"] == kind and a["chapter"] == str(chapter) and a["label"]
             and (words <= _words(a["label"]) or _words(a["label"]) <= words) and _words(a["label"])]
    return found[0] if len(found) == 1 else None


_SYMBOLS = {
    "leftrightarrow": "↔", "rightarrow": "→", "leftarrow": "←", "leadsto": "⇝", "to": "→", "ldots": "…",
    "cdots": "⋯", "pm": "±", "times": "×", "cdot": "·", "leq": "≤", "geq": "≥", "neq": "≠", "approx": "≈",
    "infty": "∞", "in": "∈", "sim": "∼", "sum": "∑", "top": "⊤", "mid": "|", "quad": " ", "colouredS": "§",
    "S": "§", "%": "%", "&": "&", "$": "$", "#": "#", "_": "_", "{": "{", "}": "}", ",": " ", ";": " ",
    " ": " ", "\\": " ", "textbackslash": "\\", "dots": "…", "ell": "ℓ", "nabla": "∇", "partial": "∂",
}
_GREEK = ("alpha beta gamma delta epsilon varepsilon zeta eta theta kappa lambda mu nu xi pi rho sigma tau "
          "upsilon phi varphi chi psi omega Gamma Delta Theta Lambda Xi Pi Sigma Phi Psi Omega").split()
_GREEK_CHARS = "αβγδεεζηθκλμνξπρστυφφχψωΓΔΘΛΞΠΣΦΨΩ"
_SYMBOLS.update(dict(zip(_GREEK, _GREEK_CHARS)))
_WRAP = {"textbf": "strong", "mathbf": "strong", "textit": "em", "emph": "em", "mathit": "em",
         "texttt": "code", "textsc": "span class=\"sc\""}
_CONTENT = {"text", "mathrm", "mathcal", "mathbb", "textrm", "textnormal", "mbox", "hat", "bar", "tilde",
            "operatorname", "underline", "textsf", "tiny", "small", "footnotesize", "url"}


def latex_to_html(tex: str, numbers: dict[str, str] | None = None) -> str:
    """A thesis caption as HTML: text macros become tags, ``\\ref`` the referenced number,
    citations their keys in brackets, formulas text with Unicode symbols and sub/superscripts
    (anything unknown keeps its argument's text)."""
    numbers = numbers or {}
    out: list[str] = []
    i, n = 0, len(tex)
    while i < n:
        ch = tex[i]
        if ch == "\\":
            m = re.match(r"\\([A-Za-z]+|.)", tex[i:])
            name = m.group(1)
            i += m.end()
            if name in ("ref", "autoref", "eqref", "cref", "Cref"):
                label, i = _group(tex, i)
                out.append(html.escape(numbers.get(label, "?")))
            elif name in ("cite", "citep", "citet", "citealt", "citeauthor"):
                if i < n and tex[i] == "[":
                    i = tex.index("]", i) + 1
                keys, i = _group(tex, i)
                out.append(f'<span class="cite">[{html.escape(", ".join(k.strip() for k in keys.split(",")))}]</span>')
            elif name in ("color", "textcolor"):
                _, i = _group(tex, i)  # the colour; what follows is kept
            elif name == "colorbox":
                _, i = _group(tex, i)
                body, i = _group(tex, i)
                out.append(latex_to_html(body, numbers))
            elif name in ("label", "includegraphics", "vspace", "hspace"):
                if i < n and tex[i] == "[":
                    i = tex.index("]", i) + 1
                _, i = _group(tex, i)
            elif name in _WRAP:
                body, i = _group(tex, i)
                tag = _WRAP[name]
                out.append(f"<{tag}>{latex_to_html(body, numbers)}</{tag.split()[0]}>")
            elif name in _CONTENT:
                body, i = _group(tex, i)
                out.append(latex_to_html(body, numbers))
            elif name in _SYMBOLS:
                out.append(html.escape(_SYMBOLS[name]))
            elif len(name) == 1 and not name.isalpha():
                out.append(html.escape(name))
            # any other macro: dropped (its argument, if any, is read as text next)
        elif ch in "_^" and i + 1 < n:
            i += 1
            if tex[i] == "{":
                body, i = _group(tex, i)
            else:
                body, i = tex[i], i + 1
            tag = "sub" if ch == "_" else "sup"
            out.append(f"<{tag}>{latex_to_html(body, numbers)}</{tag}>")
        elif ch in "{}$":
            i += 1
        elif tex.startswith("---", i):
            out.append("—")
            i += 3
        elif tex.startswith("--", i):
            out.append("–")
            i += 2
        elif tex.startswith("``", i):
            out.append("“")
            i += 2
        elif tex.startswith("''", i):
            out.append("”")
            i += 2
        elif ch == "~":
            out.append("&nbsp;")
            i += 1
        else:
            j = i
            while j < n and tex[j] not in "\\_^{}$-`'~":
                j += 1
            j = max(j, i + 1)
            out.append(html.escape(tex[i:j]))
            i = j
    return re.sub(r"\s+", " ", "".join(out)).strip()


# ---------------------------------------------------------------------------------------
# What the repository holds for each chapter


@dataclass
class Chapter:
    number: int
    stem: str
    title: str
    source: Path                     # notebooks/chNN_*.py
    folder: Path                     # figures/chNN
    values: dict = field(default_factory=dict)
    run: dict = field(default_factory=dict)
    verdicts: list[dict] = field(default_factory=list)

    @property
    def slug(self) -> str:
        return f"ch{self.number:02d}"

    @property
    def has_source(self) -> bool:
        return self.source.is_file()

    @property
    def executed(self) -> Path:
        return self.folder / f"{self.stem}.ipynb"

    @property
    def has_executed(self) -> bool:
        return self.executed.is_file()

    @property
    def has_figures(self) -> bool:
        return (self.folder / "values.json").is_file()

    @property
    def has_page(self) -> bool:
        return self.has_source or self.has_figures

    @property
    def preset(self) -> str | None:
        return self.values.get("preset") or self.run.get("preset")

    @property
    def figures(self) -> list[str]:
        names = list(self.values.get("figures", []))
        return [n for n in names if (self.folder / f"{n}.png").is_file()]

    @property
    def tables(self) -> list[str]:
        names = [n for n in self.values.get("tables", []) if n != "verdicts"]
        return [n for n in names if (self.folder / f"{n}.csv").is_file()]

    def count(self, kind: str, holds: bool | str) -> int:
        """Verdicts of ``kind`` in a state (:data:`STATES`; True / False: holds / does not hold)."""
        state = holds if isinstance(holds, str) else ("holds" if holds else "does not hold")
        return sum(1 for v in self.verdicts if v["kind"] == kind and v.get("state") == state)

    @property
    def status(self) -> str:
        if not self.has_source and not self.has_figures:
            return "notebook not written yet"
        if not self.has_figures:
            return "notebook written, not regenerated yet"
        if not self.has_executed:
            return f"figures at {self.preset}; executed notebook not kept yet (it is, from the next regenerate)"
        return f"regenerated at {self.preset}"


def read_verdicts(path: Path) -> list[dict]:
    """``verdicts.csv`` as ``{key, kind, claim, holds, state, evidence, rule}`` rows. The
    state is the file's ``verdict`` column; files from before it have a yes/NO ``holds``
    column, whose state is read from the evidence (:func:`~thesislib.analysis.state_of`),
    and files from before the ``kind`` column hold claims only."""
    if not path.is_file():
        return []
    with path.open(encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for r in rows:
        state = (r.get("verdict") or "").strip()
        holds = state == "holds" if state else str(r.get("holds", "")).strip().lower() in ("yes", "true", "1")
        v = {"key": r.get("") or "", "kind": r.get("kind") or "claim", "claim": r.get("claim", ""),
             "holds": holds, "evidence": r.get("evidence") or "", "rule": r.get("rule") or ""}
        v["state"] = state_of({**v, "state": state or None})
        out.append(v)
    return out


def chapters(figures_dir: Path, notebooks_dir: Path, artefacts: list[dict]) -> list[Chapter]:
    titles = {a["chapter"]: a["caption"] for a in artefacts if a["kind"] == "chapter"}
    found = []
    for number, stem in sorted(NOTEBOOKS.items()):
        folder = figures_dir / f"ch{number:02d}"
        ch = Chapter(number, stem, titles.get(str(number), stem.split("_", 1)[-1].replace("_", " ").title()),
                     notebooks_dir / f"{stem}.py", folder)
        if (folder / "values.json").is_file():
            ch.values = json.loads((folder / "values.json").read_text(encoding="utf-8"))
        if (folder / "run.json").is_file():
            ch.run = json.loads((folder / "run.json").read_text(encoding="utf-8"))
        ch.verdicts = read_verdicts(folder / "verdicts.csv")
        found.append(ch)
    return found


_CODE = re.compile(r"`([^`]+)`")
_LINK = re.compile(r"\[([^\]]*)\]\([^)]*\)")


def readme_figures_table(readme: str) -> list[dict]:
    """The rows of the README's "Figures and tables regenerated" table: ``artefact``,
    ``output`` and ``reproduced`` (Markdown, links removed), and the ``chapter`` and
    ``name`` of the output (None where it is not a chapter's)."""
    section = readme.split("## Figures and tables regenerated", 1)
    if len(section) < 2:
        return []
    lines = [line for line in section[1].split("\n## ", 1)[0].splitlines() if line.startswith("|")]
    if len(lines) < 3:
        return []
    header = lines[0]
    default = re.search(r"figures/ch(\d\d)/", header)
    rows = []
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 3:
            continue
        artefact, output, reproduced = (_LINK.sub(r"\1", c) for c in cells[:3])
        chapter = name = None
        code = _CODE.search(output)
        if code:
            target = code.group(1)
            if m := re.fullmatch(r"figures/ch(\d\d)/([\w.\-]+)", target):
                chapter, name = int(m.group(1)), m.group(2)
            elif "/" not in target and default:
                chapter, name = int(default.group(1)), target
        rows.append({"artefact": artefact, "output": output, "reproduced": reproduced,
                     "chapter": chapter, "name": name})
    return rows


# ---------------------------------------------------------------------------------------
# Rendering


def _md_inline(text: str) -> str:
    from markdown_it import MarkdownIt

    return MarkdownIt("commonmark").renderInline(text)


CSS = """
:root { --ok: #1a7f37; --fail: #cf222e; --muted: #57606a; --line: #d0d7de; }
body.site { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0;
  color: #1f2328; line-height: 1.5; }
.site-nav { background: #24292f; padding: 0.5rem 1rem; }
.site-nav a { color: #fff; margin-right: 1rem; text-decoration: none; }
.site-nav a.current { font-weight: 700; text-decoration: underline; }
.site-main { max-width: 1100px; margin: 0 auto; padding: 1rem 1.5rem 3rem; }
.site-main table.site-table { border-collapse: collapse; margin: 0.5rem 0 1.5rem; width: 100%; font-size: 0.92rem; }
.site-table th, .site-table td { border: 1px solid var(--line); padding: 0.3rem 0.5rem; text-align: left;
  vertical-align: top; }
.site-table th { background: #f6f8fa; }
.verdict { font-weight: 700; white-space: nowrap; }
.verdict.ok { color: var(--ok); }
.verdict.fail { color: var(--fail); }
.verdict.undecided { color: var(--muted, #777); }
.muted { color: var(--muted); }
figure.thesis-figure { margin: 1.5rem 0; padding: 0.75rem; border: 1px solid var(--line); border-radius: 6px; }
figure.thesis-figure img { max-width: min(100%, 960px); height: auto; display: block; margin: 0 auto; }
figure.thesis-figure figcaption { font-size: 0.9rem; margin-top: 0.5rem; }
.sc { font-variant: small-caps; }
.cite { color: var(--muted); }
.status { font-size: 0.95rem; }
.notebook-note { background: #fff8c5; border: 1px solid #d4a72c; padding: 0.5rem 0.75rem; border-radius: 6px; }
.jp-Notebook { padding: 0; }
"""


def _verdict_cell(state: str) -> str:
    return {"holds": '<td class="verdict ok">✔ holds</td>',
            "does not hold": '<td class="verdict fail">✘ does not hold</td>'}.get(
        state, '<td class="verdict undecided">– not decided</td>')


def verdict_table(verdicts: list[dict], kind: str) -> str:
    rows = [v for v in verdicts if v["kind"] == kind]
    if not rows:
        return ""
    out = [f'<table class="site-table verdicts" id="{kind}s"><thead><tr><th>verdict</th><th>'
           f'{"claim of the thesis" if kind == "claim" else "check of the implementation"}</th>'
           "<th>evidence</th><th>key</th></tr></thead><tbody>"]
    for v in rows:
        rule = f'<br><span class="muted">rule: {html.escape(v["rule"])}</span>' if v["rule"] else ""
        state = state_of(v)
        out.append(f"<tr>{_verdict_cell(state)}<td>{html.escape(v['claim'])}{rule}</td>"
                   f"<td>{html.escape(v['evidence'])}</td><td><code>{html.escape(v['key'])}</code></td></tr>")
    out.append("</tbody></table>")
    return "".join(out)


def csv_table(path: Path, table_id: str) -> str:
    with path.open(encoding="utf-8", newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return ""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows[1:])
    return f'<table class="site-table" id="{table_id}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


class Site:
    """Builds the site; see the module docstring and :func:`build_site`."""

    def __init__(self, out: Path, figures_dir: Path, notebooks_dir: Path, readme: Path,
                 artefacts_csv: Path = ARTEFACTS_CSV):
        self.out, self.figures_dir, self.notebooks_dir = out, figures_dir, notebooks_dir
        self.artefacts = load_artefacts(artefacts_csv)
        self.numbers = {a["label"]: a["number"] for a in self.artefacts if a["label"]}
        self.chapters = chapters(figures_dir, notebooks_dir, self.artefacts)
        self.readme_rows = readme_figures_table(readme.read_text(encoding="utf-8")) if readme.is_file() else []

    # -- pieces ---------------------------------------------------------------------------
    def nav(self, current: str, prefix: str) -> str:
        links = [f'<a href="{prefix}index.html"{" class=current" if current == "index" else ""}>'
                 "On Zero-Shot RL — reproduction</a>"]
        for ch in self.chapters:
            if ch.has_page:
                cls = " class=current" if current == ch.slug else ""
                links.append(f'<a href="{prefix}{ch.slug}/index.html"{cls}>Ch. {ch.number}</a>')
        return '<nav class="site-nav">' + "".join(links) + "</nav>"

    def readme_row(self, chapter: int, name: str) -> dict | None:
        return next((r for r in self.readme_rows if r["chapter"] == chapter and r["name"] == name), None)

    def thesis_ref(self, ch: Chapter, name: str, kind: str) -> str:
        art = thesis_artefact(ch.number, name, kind, self.artefacts)
        if art is None:
            return (f'<p class="thesis-ref muted">No {kind} of the thesis has this content'
                    + (" (a demonstration of the text; see the README row below)." if self.readme_row(ch.number, name)
                       else ".") + "</p>")
        return (f'<p class="thesis-ref"><strong>Thesis {kind.capitalize()} {html.escape(art["number"])}</strong> '
                f'<span class="muted">(<code>{html.escape(art["label"])}</code>)</span>: '
                f'{latex_to_html(art["caption"], self.numbers)}</p>')

    def figure_block(self, ch: Chapter, name: str, *, anchor: bool = True) -> str:
        row = self.readme_row(ch.number, name)
        readme = (f'<p class="readme-row"><a href="../index.html#figures-table">README</a> (at <code>default</code>): '
                  f'{_md_inline(row["artefact"])} — reproduced: {_md_inline(row["reproduced"])}</p>') if row else ""
        ident = f' id="fig-{html.escape(name)}"' if anchor else ""
        return (f'<figure class="thesis-figure"{ident}><img src="{html.escape(name)}.png" alt="{html.escape(name)}">'
                f"<figcaption>{self.thesis_ref(ch, name, 'figure')}"
                f'<p class="output">Output <code>figures/{ch.slug}/{html.escape(name)}.png</code> · '
                f'<a href="{html.escape(name)}.pdf">PDF</a></p>{readme}</figcaption></figure>')

    def status_list(self, ch: Chapter) -> str:
        items = [f"<li>Status: <strong>{html.escape(ch.status)}</strong></li>"]
        if ch.has_figures:
            items.append(f"<li>Figures: {len(ch.figures)}, tables: {len(ch.tables)} "
                         f"(<code>figures/{ch.slug}/</code>)</li>")
            items.append(f'<li>Claims of the thesis: <span class="verdict ok">✔ {ch.count("claim", True)} hold</span>, '
                         f'<span class="verdict fail">✘ {ch.count("claim", False)} do not</span>, '
                         f'<span class="verdict undecided">– {ch.count("claim", "not decided")} not decided</span>'
                         + (f'; checks of the implementation: ✔ {ch.count("check", True)}, '
                            f'✘ {ch.count("check", False)}' if any(v["kind"] == "check" for v in ch.verdicts) else "")
                         + "</li>")
        wall = ch.run.get("wall_time_s")
        compute = ch.values.get("runs_compute_s")
        items.append("<li>Wall time of the notebook's execution that made these figures: "
                     + (f"{wall / 60:.1f} min ({wall:.0f} s)" if wall is not None else "not recorded")
                     + (f"; its runs took {compute / 60:.1f} min to compute (summed over runs, cached ones "
                        "at the time they took when made)" if compute else "")
                     + "</li>")
        return '<ul class="status">' + "".join(items) + "</ul>"

    # -- pages ----------------------------------------------------------------------------
    def page(self, title: str, body: str, current: str, prefix: str) -> str:
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
                f"<title>{html.escape(title)}</title><link rel=\"stylesheet\" href=\"{prefix}style.css\"></head>"
                f'<body class="site">{self.nav(current, prefix)}<main class="site-main">{body}</main></body></html>\n')

    def index(self) -> str:
        rows = []
        for ch in self.chapters:
            name = (f'<a href="{ch.slug}/index.html">Chapter {ch.number}: {html.escape(ch.title)}</a>' if ch.has_page
                    else f"Chapter {ch.number}: {html.escape(ch.title)}")
            claims = (f'<span class="verdict ok">✔ {ch.count("claim", True)}</span> / '
                      f'<span class="verdict fail">✘ {ch.count("claim", False)}</span> / '
                      f'<span class="verdict undecided">– {ch.count("claim", "not decided")}</span>'
                      if ch.verdicts else "—")
            wall = ch.run.get("wall_time_s")
            compute = ch.values.get("runs_compute_s")
            rows.append(f'<tr id="status-{ch.slug}"><td>{name}</td><td>{html.escape(ch.status)}</td>'
                        f"<td>{len(ch.figures) if ch.has_figures else '—'}</td><td>{claims}</td>"
                        f"<td>{f'{wall / 60:.1f} min' if wall is not None else 'not recorded'}</td>"
                        f"<td>{f'{compute / 60:.1f} min' if compute else 'not recorded'}</td></tr>")
        table = ('<table class="site-table" id="chapters"><thead><tr><th>chapter</th><th>status</th>'
                 "<th>figures</th><th>claims hold / fail</th><th>wall time (this execution)</th>"
                 "<th>runs' compute (sum)</th></tr></thead><tbody>"
                 + "".join(rows) + "</tbody></table>")
        figures = []
        for r in self.readme_rows:
            output = _md_inline(r["output"])
            ch = next((c for c in self.chapters if c.number == r["chapter"]), None)
            if ch is not None and ch.has_page and r["name"]:
                kind = "fig" if r["name"] in ch.figures else "table" if r["name"] in ch.tables else None
                if kind:
                    output = f'<a href="{ch.slug}/index.html#{kind}-{html.escape(r["name"])}">{output}</a>'
            figures.append(f"<tr><td>{_md_inline(r['artefact'])}</td><td>{output}</td>"
                           f"<td>{_md_inline(r['reproduced'])}</td></tr>")
        readme = ("<h2 id=\"figures-table\">Figures and tables regenerated (the README's table)</h2>"
                  '<table class="site-table" id="readme-figures"><thead><tr><th>thesis artefact / claim</th>'
                  "<th>output</th><th>reproduced</th></tr></thead><tbody>" + "".join(figures) + "</tbody></table>"
                  if figures else "")
        body = ("<h1>On Zero-Shot Reinforcement Learning — the reproduction</h1>"
                "<p>Each chapter's notebook regenerates its figures and tables and checks the thesis's claims. "
                "This site shows them as committed in <code>figures/</code>; a chapter page renders the executed "
                "notebook kept there.</p>" + table + readme)
        return self.page("On Zero-Shot RL — reproduction", body, "index", "")

    def notebook_html(self, ch: Chapter) -> tuple[str, set[str]]:
        """The chapter's notebook as HTML (executed if kept, else its source) and the figures
        it shows."""
        import jinja2
        import jupytext
        import nbformat
        from nbconvert import HTMLExporter

        if ch.has_executed:
            nb = nbformat.read(str(ch.executed), as_version=4)
        else:
            nb = jupytext.read(ch.source)
        shown: set[str] = set()
        for cell in nb.cells:
            for out in cell.get("outputs", []):
                name = out.get("metadata", {}).get("thesislib", {}).get("figure")
                if name and name in ch.figures:
                    out["data"] = {"text/html": self.figure_block(ch, name, anchor=name not in shown),
                                   "text/plain": name}
                    shown.add(name)
        exporter = HTMLExporter(template_name="lab", extra_loaders=[jinja2.DictLoader({"thesislib.html.j2": _TEMPLATE})],
                                template_file="thesislib.html.j2")
        body, _ = exporter.from_notebook_node(nb, resources={"metadata": {"name": f"Chapter {ch.number}: {ch.title}"}})
        return body, shown

    def chapter_page(self, ch: Chapter) -> str:
        prefix = "../"
        body = [f"<h1>Chapter {ch.number}: {html.escape(ch.title)}</h1>", self.status_list(ch)]
        if ch.verdicts:
            body.append('<h2 id="verdicts">Verdicts</h2>' + verdict_table(ch.verdicts, "claim")
                        + verdict_table(ch.verdicts, "check"))
        notebook, shown = self.notebook_html(ch) if ch.has_source or ch.has_executed else ("", set())
        if ch.figures:
            links = "".join(f'<li><a href="#fig-{html.escape(n)}">{html.escape(n)}</a></li>' for n in ch.figures)
            body.append(f'<h2 id="figures">Figures</h2><ul>{links}</ul>')
            body.extend(self.figure_block(ch, n) for n in ch.figures if n not in shown)
            if shown:
                body.append('<p class="muted">The figures not shown here are in the notebook below, where it makes '
                            "them, each beside the thesis's caption (the links above go there).</p>")
        if ch.tables:
            body.append('<h2 id="tables">Tables</h2>')
            for t in ch.tables:
                body.append(f'<section id="table-{html.escape(t)}"><h3>{html.escape(t)} '
                            f'<span class="muted">(<a href="{html.escape(t)}.csv">CSV</a>, '
                            f'<a href="{html.escape(t)}.tex">LaTeX</a>)</span></h3>'
                            f"{self.thesis_ref(ch, t, 'table')}"
                            f"{csv_table(ch.folder / f'{t}.csv', f'csv-{t}')}</section>")
        if notebook:
            note = ("" if ch.has_executed else
                    '<p class="notebook-note">This chapter\'s executed notebook is not kept yet: below is its '
                    "source without outputs. <code>make reproduce</code> keeps it in "
                    f"<code>figures/{ch.slug}/{ch.stem}.ipynb</code>.</p>")
            body.append(f'<h2 id="notebook">The notebook (<code>notebooks/{ch.stem}.py</code>)</h2>{note}')
            body.append("{{notebook}}")
        page = self.page(f"Chapter {ch.number}: {ch.title}", "".join(body), ch.slug, prefix)
        if not notebook:
            return page
        # the notebook page is nbconvert's; the site's header goes inside it
        head, _, tail = page.partition("<main class=\"site-main\">")
        content = tail.rsplit("</main>", 1)[0]
        before, _, after = content.partition("{{notebook}}")
        return notebook.replace("<!--thesislib-nav-->", self.nav(ch.slug, prefix)).replace(
            "<!--thesislib-before-->", before).replace("<!--thesislib-after-->", after)

    def build(self) -> Path:
        if self.out.exists() and any(self.out.iterdir()):
            # only a folder this builder made is replaced (never, say, figures/ by mistake)
            if not ((self.out / "index.html").is_file() and (self.out / "style.css").is_file()) or \
                    self.figures_dir.resolve().is_relative_to(self.out.resolve()):
                raise FileExistsError(f"{self.out} is not empty and is not a site built here; "
                                      "choose an empty or new folder")
            shutil.rmtree(self.out)
        self.out.mkdir(parents=True)
        (self.out / "style.css").write_text(CSS, encoding="utf-8")
        (self.out / "index.html").write_text(self.index(), encoding="utf-8")
        for ch in self.chapters:
            if not ch.has_page:
                continue
            target = self.out / ch.slug
            if ch.folder.is_dir():
                shutil.copytree(ch.folder, target, ignore=shutil.ignore_patterns(".*"))
            target.mkdir(exist_ok=True)
            (target / "index.html").write_text(self.chapter_page(ch), encoding="utf-8")
        return self.out


_TEMPLATE = r"""{%- extends 'lab/index.html.j2' -%}
{%- block html_head_js_requirejs -%}{%- endblock html_head_js_requirejs -%}
{%- block jupyter_widgets -%}{%- endblock jupyter_widgets -%}
{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}
{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}
{%- block html_head_css -%}<link rel="stylesheet" href="../style.css">{%- endblock html_head_css -%}
{%- block body_header -%}
<body class="jp-Notebook site" data-jp-theme-light="true" data-jp-theme-name="JupyterLab Light">
<!--thesislib-nav--><main class="site-main"><!--thesislib-before-->
{%- endblock body_header -%}
{% block body_footer %}<!--thesislib-after--></main></body>{% endblock body_footer %}
"""


def build_site(out: str | os.PathLike | None = None, *, figures: str | os.PathLike | None = None,
               notebooks: str | os.PathLike | None = None, readme: str | os.PathLike | None = None) -> Path:
    """Write the site into ``out`` (default ``_build/site/``) from ``figures`` (default
    ``figures/``: ``chNN/`` folders with values.json, verdicts.csv, the figures and the
    executed notebook), the chapter sources in ``notebooks`` and the README's figures
    table."""
    site = Site(Path(out or SITE_DIR).resolve(), Path(figures or REPO_ROOT / "figures").resolve(),
                Path(notebooks or REPO_ROOT / "notebooks").resolve(), Path(readme or REPO_ROOT / "README.md"))
    return site.build()


def site_pages(site_dir: Path) -> Iterable[Path]:
    """Every HTML page of a built site."""
    return sorted(Path(site_dir).rglob("*.html"))
