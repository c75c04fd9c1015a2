"""The two renderings of a document (:mod:`missions.report.document`): Markdown and one self-contained HTML page.

Markdown links its figures relatively (the PNGs sit next to it); the HTML page
embeds them as base64 PNGs and fetches nothing.  :func:`write_document` writes
both next to each other.

>>> from missions.report.document import Paragraph, Table
>>> print(render_markdown([Paragraph("a | b"), Table(["x"], [["1 | 2"]])]))
a | b
<BLANKLINE>
| x |
|---|
| 1 \\| 2 |
<BLANKLINE>
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from pathlib import Path

from missions.report.document import Block, BulletList, Cell, Heading, Image, Link, Paragraph, Table
from missions.report.inline_math import MATH, math_html, with_math


def _md_cell(c: Cell) -> str:
    if isinstance(c, tuple):
        return ", ".join(_md_cell(x) for x in c)
    s = f"[{with_math(c.text)}]({c.href})" if isinstance(c, Link) else with_math(str(c))
    return s.replace("|", "\\|").replace("\n", "<br>")


def _html_text(text: str) -> str:
    """Escaped text with its math rendered (math is escaped by :func:`math_html` itself)."""
    parts = MATH.split(text)  # even: text, odd: math
    return "".join(math_html(p) if k % 2 else html.escape(p) for k, p in enumerate(parts))


def _html_cell(c: Cell) -> str:
    if isinstance(c, tuple):
        return ", ".join(_html_cell(x) for x in c)
    if isinstance(c, Link):
        return f'<a href="{html.escape(c.href)}">{_html_text(c.text)}</a>'
    return _html_text(str(c)).replace("\n", "<br>")


def render_markdown(blocks: Sequence[Block]) -> str:
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append("#" * b.level + " " + with_math(b.text))
        elif isinstance(b, Paragraph):
            out.append(with_math(b.text))
        elif isinstance(b, BulletList):
            out.append("\n".join(f"- {_md_cell(i)}" for i in b.items))
        elif isinstance(b, Table):
            lines = ["| " + " | ".join(_md_cell(h) for h in b.headers) + " |"]
            lines.append("|" + "|".join("---" for _ in b.headers) + "|")
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in b.rows]
            out.append("\n".join(lines))
        elif isinstance(b, Image):
            out.append(f"![{with_math(b.alt, plain=True)}]({b.path})")
        else:
            out.append("```\n" + b.text + "\n```")
        out.append("")
    return "\n".join(out)


_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; vertical-align: top; text-align: left; }
th { background: #eee; }
img { max-width: 100%; border: 1px solid #ddd; }
sub, sup { font-size: 0.75em; line-height: 0; }
pre { background: #f6f6f6; padding: 0.5em; overflow-x: auto; }
.bad { color: #b00; font-weight: bold; }
.good { color: #070; font-weight: bold; }
"""


def render_html(blocks: Sequence[Block], out_dir: Path, title: str) -> str:
    """One self-contained page: figures embedded as base64 PNGs, no external resources."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
    ]
    for b in blocks:
        if isinstance(b, Heading):
            parts.append(f"<h{b.level}>{_html_text(b.text)}</h{b.level}>")
        elif isinstance(b, Paragraph):
            text = re.sub(r"`([^`]*)`", r"<code>\1</code>", _html_text(b.text).replace("**", ""))
            cls = ' class="bad"' if b.text.startswith("**INCOMPLETE") else ""
            cls = ' class="good"' if b.text.startswith("**COMPLETE") else cls
            parts.append(f"<p{cls}>{text}</p>")
        elif isinstance(b, BulletList):
            parts.append("<ul>" + "".join(f"<li>{_html_cell(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            head = "".join(f"<th>{_html_text(h)}</th>" for h in b.headers)
            body = "".join("<tr>" + "".join(f"<td>{_html_cell(c)}</td>" for c in row) + "</tr>" for row in b.rows)
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif isinstance(b, Image):
            data = base64.b64encode((out_dir / b.path).read_bytes()).decode("ascii")
            alt = html.escape(with_math(b.alt, plain=True))
            parts.append(f'<figure><img alt="{alt}" src="data:image/png;base64,{data}"></figure>')
        else:
            parts.append(f"<pre>{html.escape(b.text)}</pre>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_document(blocks: Sequence[Block], out_dir: Path, title: str, stem: str = "report") -> tuple[Path, Path]:
    """``<stem>.md`` and ``<stem>.html`` of ``blocks`` in ``out_dir`` (where the figures' relative paths start)."""
    md, page = out_dir / f"{stem}.md", out_dir / f"{stem}.html"
    md.write_text(render_markdown(blocks), encoding="utf-8")
    page.write_text(render_html(blocks, out_dir, title), encoding="utf-8")
    return md, page
