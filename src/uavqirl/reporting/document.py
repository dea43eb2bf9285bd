"""A small document model and its two renderings: Markdown and a self-contained HTML page.

A `Document` is a list of blocks (headings, paragraphs, bullet lists, tables, figures with an
embedded PNG) that the report and the studies build; `to_markdown` and `to_html` render it.
Inline text may use ``code`` in backticks and **bold** in double stars (both renderings keep
them). In HTML, a table cell that starts with a verdict word (`OUTCOMES`) shows it coloured,
and a figure's PNG is embedded as base64, so that the page needs no other file.
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["CONTRADICTED", "INCONCLUSIVE", "NOT_APPLICABLE", "NOT_SUPPORTED", "OUTCOMES",
           "SUPPORTED", "Document", "to_html", "to_markdown"]

SUPPORTED, NOT_SUPPORTED, INCONCLUSIVE = "supported", "not supported", "inconclusive"
CONTRADICTED, NOT_APPLICABLE = "contradicted", "not applicable"
OUTCOMES = (NOT_SUPPORTED, SUPPORTED, CONTRADICTED, INCONCLUSIVE, NOT_APPLICABLE)
"""The verdict words of the report's claims and of the studies, "not supported" first (it
starts with none of the others, but "supported" is in it)."""


@dataclass
class Document:
    """A document as a list of blocks, added in reading order by its methods."""

    blocks: list[tuple[Any, ...]] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        """A heading of ``level`` (1 is the title)."""
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        """A paragraph."""
        self.blocks.append(("p", text))

    def ul(self, items: Iterable[str]) -> None:
        """A bullet list."""
        self.blocks.append(("ul", list(items)))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
        """A table of text cells under ``header``."""
        self.blocks.append(("table", list(header), [list(r) for r in rows]))

    def figure(self, relpath: str, png: bytes, caption: str) -> None:
        """A figure: Markdown links ``relpath``, HTML embeds ``png``."""
        self.blocks.append(("figure", relpath, png, caption))


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def to_markdown(doc: Document) -> str:
    """The document as Markdown (figures link their PNG files)."""
    out: list[str] = []
    for block in doc.blocks:
        kind = block[0]
        if kind == "h":
            out.append("#" * block[1] + " " + block[2])
        elif kind == "p":
            out.append(block[1])
        elif kind == "ul":
            out.append("\n".join(f"- {item}" for item in block[1]))
        elif kind == "table":
            header, rows = block[1], block[2]
            lines = ["| " + " | ".join(_md_cell(c) for c in header) + " |",
                     "|" + "|".join("---" for _ in header) + "|"]
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            out.append("\n".join(lines))
        elif kind == "figure":
            out.append(f"![{block[3]}]({block[1]})\n\n*{block[3]}*")
        out.append("")
    return "\n".join(out)


def _inline_html(text: str) -> str:
    escaped = html.escape(text, quote=False)
    escaped = re.sub(r"`([^`]+)`", r"<code>\1</code>", escaped)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", escaped)


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 72rem;
       margin: 2rem auto; padding: 0 1rem; color: #1b1b1b; line-height: 1.45; }
h1, h2, h3 { line-height: 1.2; }
h2 { border-bottom: 1px solid #ccc; padding-bottom: .2rem; margin-top: 2.2rem; }
table { border-collapse: collapse; margin: .8rem 0; font-size: .86rem; }
th, td { border: 1px solid #bbb; padding: .25rem .45rem; vertical-align: top; }
th { background: #f0f0f0; text-align: left; }
tr:nth-child(even) td { background: #fafafa; }
code { background: #f3f3f3; padding: 0 .2rem; border-radius: 3px; }
figure { margin: 1rem 0; }
figure img { width: min(100%, 40rem); height: auto; border: 1px solid #ddd; }
figcaption { font-size: .86rem; color: #444; max-width: 48rem; }
.supported { color: #006400; font-weight: 600; }
.not-supported { color: #a00000; font-weight: 600; }
.inconclusive { color: #7a5a00; font-weight: 600; }
.contradicted { color: #6a006a; font-weight: 600; }
.not-applicable { color: #555; font-weight: 600; }
"""


def _html_cell(text: str) -> str:
    inner = _inline_html(text)
    for outcome in OUTCOMES:
        if text.startswith(outcome):
            css = outcome.replace(" ", "-")
            return f'<span class="{css}">{html.escape(outcome)}</span>{inner[len(outcome):]}'
    return inner


def to_html(doc: Document, title: str) -> str:
    """The document as one self-contained HTML page titled ``title`` (figures embedded)."""
    out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
           f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style>", "</head>",
           "<body>"]
    for block in doc.blocks:
        kind = block[0]
        if kind == "h":
            out.append(f"<h{block[1]}>{_inline_html(block[2])}</h{block[1]}>")
        elif kind == "p":
            out.append(f"<p>{_inline_html(block[1])}</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in block[1])
                       + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_html(c)}</th>" for c in block[1])
            body = "".join("<tr>" + "".join(f"<td>{_html_cell(c)}</td>" for c in row) + "</tr>"
                           for row in block[2])
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif kind == "figure":
            data = base64.b64encode(block[2]).decode("ascii")
            out.append(f'<figure><img alt="{html.escape(block[3])}" '
                       f'src="data:image/png;base64,{data}">'
                       f"<figcaption>{_inline_html(block[3])}</figcaption></figure>")
    out += ["</body>", "</html>", ""]
    return "\n".join(out)
