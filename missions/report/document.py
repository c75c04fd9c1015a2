"""The document model: a report is a list of :data:`Block` values (headings, paragraphs, lists, tables, images).

Every report of dscquad (the replay, compare, the realism ladder, a sweep) is
built as such a list and rendered by :mod:`missions.report.render`, to
Markdown with figures linked relatively and to one self-contained HTML page.

Text may hold inline math between ``$`` signs in a small TeX subset
(:mod:`missions.report.inline_math`), and a paragraph Markdown's ``**bold**``
and ```code``` marks.

>>> from missions.report.render import render_markdown
>>> print(render_markdown([Heading(2, "Claims"), Table(["claim", "holds"], [["lag", "yes"]])]))
## Claims
<BLANKLINE>
| claim | holds |
|---|---|
| lag | yes |
<BLANKLINE>
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Link:
    text: str
    href: str


Cell = str | Link | tuple[Link, ...]


@dataclass(frozen=True)
class Heading:
    level: int
    text: str


@dataclass(frozen=True)
class Paragraph:
    """Text with Markdown's ``**bold**`` and ```code``` marks."""

    text: str


@dataclass(frozen=True)
class BulletList:
    items: Sequence[Cell]


@dataclass(frozen=True)
class Table:
    headers: Sequence[str]
    rows: Sequence[Sequence[Cell]]


@dataclass(frozen=True)
class Image:
    path: str
    """Relative to the output folder."""
    alt: str


@dataclass(frozen=True)
class Preformatted:
    text: str


Block = Heading | Paragraph | BulletList | Table | Image | Preformatted
