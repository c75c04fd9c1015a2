"""One report package: the document model, its Markdown and HTML renderings, the figure style, the version stamp.

The replay (:mod:`missions.replay`), compare (:mod:`missions.compare`), the
realism ladder and a sweep's report (:mod:`missions.sweep.report`) are each
built as a list of blocks and written with :func:`write_document`.

Rooms: :mod:`.document` (the blocks), :mod:`.inline_math` (``$...$`` in
text), :mod:`.render` (Markdown, HTML, both written), :mod:`.figures` (the
figure style and helpers, :class:`FigureResult`), :mod:`.versions` (the
software stamp).
"""

from missions.report.document import Block, BulletList, Cell, Heading, Image, Link, Paragraph, Preformatted, Table
from missions.report.figures import (
    FIG_DPI,
    FIG_WIDTH_IN,
    FigureResult,
    blank_figure,
    draw_figure,
    figure_blocks,
    inset,
    legend_above,
    new_figure,
    save_figure,
)
from missions.report.inline_math import math_html, math_text, with_math
from missions.report.render import render_html, render_markdown, write_document
from missions.report.versions import software_blocks, versions

__all__ = [
    "FIG_DPI",
    "FIG_WIDTH_IN",
    "Block",
    "BulletList",
    "Cell",
    "FigureResult",
    "Heading",
    "Image",
    "Link",
    "Paragraph",
    "Preformatted",
    "Table",
    "blank_figure",
    "draw_figure",
    "figure_blocks",
    "inset",
    "legend_above",
    "math_html",
    "math_text",
    "new_figure",
    "render_html",
    "render_markdown",
    "save_figure",
    "software_blocks",
    "versions",
    "with_math",
    "write_document",
]
