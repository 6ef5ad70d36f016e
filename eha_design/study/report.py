"""A small document model rendered to Markdown and to self-contained HTML.

The study builds its report as a list of blocks (headings, paragraphs, tables, figures, code),
so the same content is written once and rendered twice: Markdown links the figures, HTML
embeds them (base64 PNG), so the HTML file can be mailed on its own.

Examples
--------
>>> doc = Report("Demo")
>>> doc.heading("Numbers").table(["a", "b"], [[1, 2.5]])
Report(title='Demo', blocks=2)
>>> print(doc.markdown().splitlines()[0])
# Demo
"""

from __future__ import annotations

import base64
import html
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

#: A table cell that is a number (right-aligned in HTML; text cells are left-aligned).
_NUMBER = re.compile(r"[-+−]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?( / [-+−]?[\d.eE+-]+)?"
                     r"|[-–∞]|-∞|n/a|> ?\d+(\.\d*)?")
#: A Markdown code span: `text` (no backtick inside, the opening one not escaped).
_CODE_SPAN = re.compile(r"(?<!\\)`([^`]+)`")
#: A Markdown backslash escape after HTML escaping: ``\`` before an ASCII punctuation
#: character or before the entity html.escape made of one (``\&lt;``).
_MD_ESCAPE = re.compile(r"\\(&(?:lt|gt|amp|quot|#x27);|[!-/:-@\[-`{-~])")

__all__ = [
    "fmt",
    "markdown_table",
    "Report",
]


def fmt(value, digits: int = 3) -> str:
    """A number for a table: ``digits`` significant digits, ``inf`` as ∞, None as –."""
    if value is None:
        return "–"
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if math.isinf(value):
        return "∞" if value > 0 else "-∞"
    if math.isnan(value):
        return "n/a"
    return f"{value:.{digits}g}"


def markdown_table(header: list[str], rows: list[list], digits: int = 3) -> str:
    """A Markdown table; numbers to ``digits`` significant digits (:func:`fmt`), ``|`` escaped."""
    def line(cells):
        return "| " + " | ".join(fmt(c, digits).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(header), "|" + "---|" * len(header), *(line(r) for r in rows)])


@dataclass
class Report:
    """An ordered list of blocks with a title."""

    title: str
    blocks: list[tuple] = field(default_factory=list)

    def __repr__(self) -> str:
        return f"Report(title={self.title!r}, blocks={len(self.blocks)})"

    def heading(self, text: str, level: int = 2) -> Report:
        self.blocks.append(("heading", text, level))
        return self

    def paragraph(self, text: str) -> Report:
        self.blocks.append(("paragraph", text))
        return self

    def bullets(self, items: list[str]) -> Report:
        self.blocks.append(("bullets", list(items)))
        return self

    def table(self, header: list[str], rows: list[list], digits: int = 3) -> Report:
        self.blocks.append(("table", list(header), [[fmt(v, digits) for v in r] for r in rows]))
        return self

    def figure(self, path: str | Path, caption: str) -> Report:
        self.blocks.append(("figure", Path(path), caption))
        return self

    def code(self, text: str) -> Report:
        self.blocks.append(("code", text))
        return self

    def extend(self, other: Report) -> Report:
        """Append the blocks of ``other`` (e.g. figures made earlier, placed by their table)."""
        self.blocks.extend(other.blocks)
        return self

    def markdown(self, base: Path | None = None) -> str:
        """Markdown; figure paths relative to ``base`` (the report's folder)."""
        out = [f"# {self.title}", ""]
        for kind, *rest in self.blocks:
            if kind == "heading":
                out += ["#" * rest[1] + " " + rest[0], ""]
            elif kind == "paragraph":
                out += [rest[0], ""]
            elif kind == "bullets":
                out += [f"- {item}" for item in rest[0]] + [""]
            elif kind == "table":
                out += [markdown_table(*rest), ""]
            elif kind == "figure":
                path, caption = rest
                rel = path.relative_to(base) if base is not None else path
                out += [f"![{caption}]({rel.as_posix()})", "", f"*{caption}*", ""]
            elif kind == "code":
                out += ["```", rest[0].rstrip(), "```", ""]
        return "\n".join(out)

    def html(self) -> str:
        """Self-contained HTML (figures embedded as base64 PNG; text HTML-escaped first, then
        Markdown's `code` spans as ``<code>`` and its backslash escapes undone, so that text
        made safe by :func:`eha_design.sanitize.markdown_text` reads as written)."""
        def esc(text) -> str:
            return _MD_ESCAPE.sub(r"\1", _CODE_SPAN.sub(r"<code>\1</code>",
                                                      html.escape(str(text))))

        body = [f"<h1>{esc(self.title)}</h1>"]
        for kind, *rest in self.blocks:
            if kind == "heading":
                body.append(f"<h{rest[1]}>{esc(rest[0])}</h{rest[1]}>")
            elif kind == "paragraph":
                body.append(f"<p>{esc(rest[0])}</p>")
            elif kind == "bullets":
                body.append("<ul>" + "".join(f"<li>{esc(i)}</li>" for i in rest[0]) + "</ul>")
            elif kind == "table":
                header, rows = rest
                head = "".join(f"<th>{esc(h)}</th>" for h in header)
                trs = "".join("<tr>" + "".join(
                    f"<td{' class=num' if _NUMBER.fullmatch(str(c)) else ''}>{esc(str(c))}</td>"
                    for c in r) + "</tr>" for r in rows)
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>")
            elif kind == "figure":
                path, caption = rest
                data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
                body.append(f'<figure><img alt="{html.escape(caption)}" '
                            'src="data:image/png;base64,'
                            f'{data}"/><figcaption>{esc(caption)}</figcaption></figure>')
            elif kind == "code":
                body.append(f"<pre>{html.escape(rest[0])}</pre>")
        style = ("body{font-family:sans-serif;max-width:60em;margin:auto;padding:1em;"
                 "line-height:1.4}table{border-collapse:collapse;margin:1em 0}"
                 "td,th{border:1px solid #bbb;padding:.25em .5em;text-align:left;"
                 "vertical-align:top}td.num{text-align:right;white-space:nowrap}"
                 "th{background:#eee}img{max-width:100%}pre{background:#f6f6f6;padding:.5em;"
                 "overflow-x:auto}figcaption{font-style:italic}"
                 "code{background:#f1f1f1;padding:0 .2em;border-radius:3px}"
                 "figure{margin:1em 0}")
        return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{esc(self.title)}"
                f"</title><style>{style}</style></head><body>{''.join(body)}</body></html>")

    def write(self, out_dir: str | Path, stem: str = "report") -> tuple[Path, Path]:
        """Write ``stem.md`` and ``stem.html`` into ``out_dir``."""
        out_dir = Path(out_dir)
        md, ht = out_dir / f"{stem}.md", out_dir / f"{stem}.html"
        md.write_text(self.markdown(base=out_dir))
        ht.write_text(self.html())
        return md, ht
