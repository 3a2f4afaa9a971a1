"""A tiny document model rendered to Markdown and to self-contained HTML (figures embedded).

The report is built once as blocks, so ``report.md`` and ``report.html`` say exactly the same
thing and their tables hold the same cells. Inline markup: `code` and **bold** only.

Text that comes from a user's file or command line (a measured run's metadata, a path, the
command) is wrapped in :class:`Literal`: it is shown as it is, never read as markup, in both
renderings: HTML-escaped in the HTML, with Markdown's and HTML's special characters escaped in the
Markdown (a ``<script>`` in a CSV comment stays text), and without control characters (an ANSI
escape would recolour a terminal that shows the file).
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field

_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*([^*]+)\*\*")
_ANSI = re.compile(r"\x1b(?:\[[0-?]*[ -/]*[@-~]|\][^\x07\x1b]*(?:\x07|\x1b\\)?|[@-Z\\-_])")
#: escaped in a Markdown literal (it never starts a line, so #, -, + and 1. cannot start a block)
_MD_SPECIAL = re.compile(r"([\\`*_\[\]|~])")
#: at most this many characters of one piece of user text in a report
LITERAL_CHARS = 2000


class Literal(str):
    """User text inside a block: shown as it is, never as markup (see the module docstring)."""


def _clean(text: str) -> str:
    text = _ANSI.sub("", text)
    text = "".join(c if c.isprintable() else "\ufffd" for c in text)
    return text if len(text) <= LITERAL_CHARS else text[:LITERAL_CHARS] + " …"


def _md_literal(text: str) -> str:
    t = _clean(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _MD_SPECIAL.sub(r"\\\1", t)


def _html_literal(text: str) -> str:
    return html.escape(_clean(text), quote=False)


def _pieces(text) -> list:
    return list(text) if isinstance(text, (list, tuple)) else [text]


def _md(text) -> str:
    """A block's text (a string or a list of strings and :class:`Literal` pieces) as Markdown."""
    return "".join(_md_literal(t) if isinstance(t, Literal) else str(t) for t in _pieces(text))


@dataclass
class Document:
    title: str
    blocks: list = field(default_factory=list)

    def heading(self, text: str, level: int = 2):
        self.blocks.append(("h", level, text))

    def para(self, text: str):
        self.blocks.append(("p", text))

    def bullets(self, items: list[str]):
        self.blocks.append(("ul", list(items)))

    def table(self, header: list[str], rows: list[list[str]], caption: str = ""):
        self.blocks.append(("table", list(header), [list(r) for r in rows], caption))

    def figure(self, filename: str, png: bytes, caption: str):
        self.blocks.append(("fig", filename, png, caption))

    # rendering ---------------------------------------------------------------------------------
    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                out += [f"{'#' * b[1]} {_md(b[2])}", ""]
            elif kind == "p":
                out += [_md(b[1]), ""]
            elif kind == "ul":
                out += [f"- {_md(item)}" for item in b[1]] + [""]
            elif kind == "table":
                _, header, rows, caption = b
                if caption:
                    out += [_md(caption), ""]
                out.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
                out.append("|" + "|".join("---" for _ in header) + "|")
                out += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
                out.append("")
            elif kind == "fig":
                _, name, _, caption = b
                out += [f"![{_alt(caption)}]({name})", "", f"*{caption}*", ""]
        return "\n".join(out).rstrip() + "\n"

    def html(self) -> str:
        body = [f"<h1>{_inline(self.title)}</h1>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                body.append(f"<h{b[1]}>{_inline(b[2])}</h{b[1]}>")
            elif kind == "p":
                body.append(f"<p>{_inline(b[1])}</p>")
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b[1]) + "</ul>")
            elif kind == "table":
                _, header, rows, caption = b
                cap = f"<caption>{_inline(caption)}</caption>" if caption else ""
                head = "".join(f"<th>{_inline(h)}</th>" for h in header)
                trs = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in rows)
                body.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>")
            elif kind == "fig":
                _, name, png, caption = b
                data = base64.b64encode(png).decode("ascii")
                body.append(f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(_alt(caption))}">'
                            f"<figcaption>{_inline(caption)} ({html.escape(name)})</figcaption></figure>")
        return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head>\n<body>\n"
                + "\n".join(body) + "\n</body></html>\n")


def _md_cell(text) -> str:
    return "".join(_md_literal(t) if isinstance(t, Literal) else str(t).replace("|", "\\|")
                   for t in _pieces(text)).replace("\n", " ")


def _alt(caption: str) -> str:
    return caption.split(":")[0].replace("*", "").replace("`", "")


def _inline(text) -> str:
    out = []
    for piece in _pieces(text):
        if isinstance(piece, Literal):
            out.append(_html_literal(piece))
            continue
        t = html.escape(str(piece), quote=False)
        t = _CODE.sub(r"<code>\1</code>", t)
        out.append(_BOLD.sub(r"<strong>\1</strong>", t))
    return "".join(out)


_CSS = (
    "body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:62rem;margin:2rem auto;"
    "padding:0 1rem;line-height:1.45;color:#222}"
    "table{border-collapse:collapse;margin:0.8rem 0;font-size:0.9rem}"
    "th,td{border:1px solid #ccc;padding:0.25rem 0.5rem;text-align:left}th{background:#f3f3f3}"
    "caption{caption-side:top;text-align:left;font-style:italic;padding-bottom:0.3rem}"
    "figure{margin:1rem 0}img{max-width:100%}figcaption{font-size:0.9rem;color:#444}"
    "code{background:#f5f5f5;padding:0 0.2rem}"
)
