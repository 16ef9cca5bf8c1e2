"""A scanner for LaTeX tables: what in a ``.tex`` file would not typeset as the text it
stands for (used by the report and notebook tests)."""

import re

# constructs our escaping produces; anything special left after removing them is raw
_SAFE = [
    r"\\ensuremath\{(?:[^{}]|\{[^{}]*\})*\}",        # \ensuremath{\lambda}, \ensuremath{^\circ}
    r"\\text(?:backslash|asciitilde|asciicircum|less|greater|bar)\{\}",
    r"\\[&%$#_{}]",                                  # \& \% \$ \# \_ \{ \}
    r"\\['`^\"~=.cv]\{[A-Za-z]\}",                   # accents: \'{e}
    r"\\ldots\{\}",
]
_SAFE_RE = re.compile("|".join(_SAFE))
_RAW = re.compile(r"[\\{}%&$#_^~]")
_MULTIROW = re.compile(r"^\\multirow\[t\]\{\d+\}\{\*\}\{(.*)\}$")
_MULTICOL = re.compile(r"^\\multicolumn\{\d+\}\{[lrc]\}\{(.*)\}$")


def text_problems(text: str, where: str) -> list[str]:
    """Raw special characters in a piece of table text (a cell, a label, a caption)."""
    rest = _SAFE_RE.sub("", text)
    return [f"{where}: raw {m.group()!r} in {text!r}" for m in _RAW.finditer(rest)]


def latex_problems(tex: str) -> list[str]:
    """Problems in a pandas booktabs table: non-ASCII characters, rows whose unescaped
    ``&`` split them into the wrong number of cells, and raw special characters in any
    cell or in the caption. An empty list means the table is LaTeX-safe text."""
    problems = [f"non-ASCII {ch!r} (U+{ord(ch):04X})" for ch in sorted(set(tex)) if ord(ch) > 127]
    spec = re.search(r"\\begin\{tabular\}\{([a-z]+)\}", tex)
    if spec is None:
        return problems + ["no tabular"]
    ncols = len(spec.group(1))
    caption = re.search(r"\\caption\{(.*)\}\s*$", tex, re.M)
    if caption:
        problems += text_problems(caption.group(1), "caption")
    body = tex[spec.end():tex.index(r"\end{tabular}")]
    for line in body.splitlines():
        line = line.strip()
        if not line or line in (r"\toprule", r"\midrule", r"\bottomrule") or line.startswith(r"\cline"):
            continue
        if not line.endswith(r"\\"):
            problems.append(f"row without a line end: {line!r}")
            continue
        cells = re.split(r"(?<!\\)&", line[:-2])
        if len(cells) != ncols:
            problems.append(f"{len(cells)} cells where the table has {ncols}: {line!r}")
        for cell in cells:
            cell = cell.strip()
            m = _MULTIROW.match(cell) or _MULTICOL.match(cell)
            problems += text_problems(m.group(1) if m else cell, "cell")
    return problems


_UNESCAPE = [(r"\textbackslash{}", "\\"), (r"\textasciitilde{}", "~"), (r"\textasciicircum{}", "^"),
             (r"\textless{}", "<"), (r"\textgreater{}", ">"), (r"\textbar{}", "|"), (r"\&", "&"),
             (r"\%", "%"), (r"\$", "$"), (r"\#", "#"), (r"\_", "_"), (r"\{", "{"), (r"\}", "}")]


def unescape(text: str) -> str:
    """Inverse of the ASCII part of latex_escape (for round-trip tests)."""
    out, i = [], 0
    while i < len(text):
        for code, ch in _UNESCAPE:
            if text.startswith(code, i):
                out.append(ch)
                i += len(code)
                break
        else:
            out.append(text[i])
            i += 1
    return "".join(out)
