"""missions.report: one document renders to Markdown and to a self-contained HTML page with the same content."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import pytest

from missions.report import (
    Block,
    BulletList,
    Heading,
    Image,
    Link,
    Paragraph,
    Preformatted,
    Table,
    draw_figure,
    figure_blocks,
    render_html,
    render_markdown,
    software_blocks,
    versions,
    write_document,
)

#: The smallest valid PNG (1 x 1, transparent): what the HTML page must embed byte for byte.
PNG_1PX = base64.b64decode(
    "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mNkYPhfDwAChwGA60e6kgAAAABJRU5ErkJggg=="
)


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "dot.png").write_bytes(PNG_1PX)
    return tmp_path


def _doc() -> list[Block]:
    return [
        Heading(1, "Report on $\\tau_\\theta$"),
        Paragraph("**COMPLETE**: see `runs/x` & <this>"),
        Table(["param", "value"], [["a | b", "1"], [Link("results", "results.csv"), "two\nlines"]]),
        BulletList(["first", (Link("f1", "a.csv"), Link("f2", "b.csv"))]),
        Image("figures/dot.png", "the lag of $\\theta_d$"),
        Preformatted("dscquad sweep tau.toml <out>"),
    ]


def test_markdown_has_every_block_in_order_with_tables_links_and_figures(folder: Path) -> None:
    md = render_markdown(_doc())
    assert md.split("\n") == [
        "# Report on τ<sub>θ</sub>",
        "",
        "**COMPLETE**: see `runs/x` & <this>",
        "",
        "| param | value |",
        "|---|---|",
        "| a \\| b | 1 |",
        "| [results](results.csv) | two<br>lines |",
        "",
        "- first",
        "- [f1](a.csv), [f2](b.csv)",
        "",
        "![the lag of θd](figures/dot.png)",
        "",
        "```",
        "dscquad sweep tau.toml <out>",
        "```",
        "",
    ]


def test_html_escapes_text_and_keeps_math_and_code_markup(folder: Path) -> None:
    page = render_html(_doc(), folder, "a <title> & more")
    assert "<title>a &lt;title&gt; &amp; more</title>" in page
    assert "<h1>Report on τ<sub>θ</sub></h1>" in page
    assert '<p class="good">COMPLETE: see <code>runs/x</code> &amp; &lt;this&gt;</p>' in page
    assert "<td>a | b</td>" in page and "<td>two<br>lines</td>" in page
    assert '<a href="results.csv">results</a>' in page
    assert '<li>first</li><li><a href="a.csv">f1</a>, <a href="b.csv">f2</a></li>' in page
    assert "<pre>dscquad sweep tau.toml &lt;out&gt;</pre>" in page
    assert "<this>" not in page


def test_html_embeds_each_figure_and_fetches_nothing(folder: Path) -> None:
    page = render_html(_doc(), folder, "t")
    (data,) = re.findall(r'<img alt="the lag of θd" src="data:image/png;base64,([^"]+)">', page)
    assert base64.b64decode(data) == PNG_1PX
    assert not re.search(r'(src|href)="https?:', page)
    assert "<script" not in page


def test_an_incomplete_status_line_is_marked_bad_in_html(folder: Path) -> None:
    page = render_html([Paragraph("**INCOMPLETE**: 1 of 2 completed")], folder, "t")
    assert '<p class="bad">INCOMPLETE: 1 of 2 completed</p>' in page


def test_write_document_writes_md_and_html_side_by_side(folder: Path) -> None:
    md, page = write_document(_doc(), folder, "t", stem="summary")
    assert (md, page) == (folder / "summary.md", folder / "summary.html")
    assert md.read_text(encoding="utf-8") == render_markdown(_doc())
    assert page.read_text(encoding="utf-8") == render_html(_doc(), folder, "t")


def test_a_missing_input_leaves_a_figure_undrawn_and_a_bug_marks_it_failed(folder: Path) -> None:
    class Missing(Exception):
        pass

    def missing() -> str:
        raise Missing("run nominal FAILED")

    def bug() -> str:
        raise ZeroDivisionError("division by zero")

    drawn = draw_figure("dot", "Dot", "One pixel.", lambda: "figures/dot.png", Missing)
    undrawn = draw_figure("m", "M", "-", missing, Missing)
    broken = draw_figure("b", "B", "-", bug, Missing)
    assert (drawn.path, drawn.error, drawn.failed) == ("figures/dot.png", "", False)
    assert (undrawn.path, undrawn.error, undrawn.failed) == (None, "not drawn: run nominal FAILED", False)
    assert (broken.path, broken.failed) == (None, True)
    assert broken.error == "not drawn: ZeroDivisionError: division by zero"
    md = render_markdown(figure_blocks([drawn, undrawn]))
    assert md.split("\n") == ["### Dot", "", "![Dot](figures/dot.png)", "", "One pixel.", "", "### M", "",
                               "M: not drawn: run nominal FAILED", ""]  # fmt: skip


def test_the_software_stamp_names_python_the_packages_and_the_platform() -> None:
    rows = dict(versions())
    assert {"python", "numpy", "matplotlib", "dscquad", "platform"} <= rows.keys()
    heading, table = software_blocks()
    assert heading == Heading(3, "Software")
    assert isinstance(table, Table) and [tuple(r) for r in table.rows] == versions()
