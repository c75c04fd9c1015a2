"""The sweep's report on the document model: report.md and report.html carry the table's counts, margins and runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from missions.report import Image, Paragraph, render_markdown
from missions.sweep import loads_spec, read_results, run_sweep
from missions.sweep.report import report_blocks, write_report

#: Two taus, one the paper's and one far past the stability edge, over a drawn mass: 2 completed, 2 diverged.
SPEC = """
[sweep]
name = "report-tau"
description = "the paper's tau and one past the edge"
base = "noise"
seed = 9
samples = 2
trace_hz = 10.0

[fixed]
scenario.duration_s = 4.0

[criteria]
pass_max_error_xy_m = 0.02
diverged_error_m = 1.0

[[axis]]
param = "gains.tau_s"
values = [0.1, 2.0]

[[axis]]
param = "plant.mass_scale"
dist = "uniform"
low = 0.9
high = 1.3

[[axis]]
param = "noise.seed"
dist = "integers"
low = 0
high = 1000000
"""


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sweep-report")
    run_sweep(loads_spec(SPEC, "report-tau"), out, workers=1, progress=False)
    write_report(loads_spec(SPEC, "report-tau"), out)
    return out


def _headings(text: str, pattern: str) -> list[str]:
    return re.findall(pattern, text, flags=re.M)


def test_sweep_report_md_and_html_have_the_same_sections_and_figures(swept: Path) -> None:
    md = (swept / "report.md").read_text(encoding="utf-8")
    page = (swept / "report.html").read_text(encoding="utf-8")
    sections = _headings(md, r"^#{1,3} (.+)$")
    assert sections == [
        "Sweep report: report-tau",
        "What varied",
        "Margins",
        "Pass rate by Monte Carlo parameter",
        "Figures",
        "Tracking error distributions",
        "Pass/fail map: gains.tau_s x plant.mass_scale",
        "Stability edge along tau",
        "Trajectory envelope (2 runs)",
        "Worst completed runs",
        "Diverged and failed runs (first 10)",
    ]
    assert _headings(page, r"<h[123]>([^<]+)</h[123]>") == sections
    for png in ("errors.png", "map.png", "tau.png", "envelope.png"):
        assert (swept / png).stat().st_size > 10_000, png
        assert f"]({png})" in md
    assert page.count('src="data:image/png;base64,') == 4


def test_sweep_report_counts_and_runs_are_the_results_table(swept: Path) -> None:
    spec = loads_spec(SPEC, "report-tau")
    rows = read_results(swept, {p: spec.info(p) for p in spec.params})
    outcomes = [r["outcome"] for r in rows]
    assert outcomes.count("completed") == 2 and outcomes.count("diverged") == 2
    md = (swept / "report.md").read_text(encoding="utf-8")
    n_pass = sum(bool(r["passed"]) for r in rows)
    assert f"| 4 | 4 | 2 | 2 | 0 | {n_pass} |" in md
    worst = max(r["max_xy_m"] for r in rows if r["outcome"] == "completed")
    assert f"worst {worst:.4g} m." in md
    for r in rows:
        if r["outcome"] == "diverged":
            assert f"- {r['run_id']} (gains.tau_s = 2, " in md and r["detail"] in md
    assert "max \\|e_XY\\| m |" in md  # the worst runs' header, its bars escaped in the table
    assert "Stable (no run diverged) for 0.1 to 0.1 s (diverges at 2)" in md


def test_a_sweep_report_without_results_says_so_and_draws_nothing(tmp_path: Path) -> None:
    spec = loads_spec(SPEC, "report-tau")
    blocks = report_blocks(spec, [], tmp_path)
    assert not [b for b in blocks if isinstance(b, Image)]
    assert Paragraph("(No results yet.)") in blocks
    md = render_markdown(blocks)
    assert "**Incomplete:** 4 runs are not in the table yet; rerun the sweep." in md
    assert "## Margins" not in md and "## Worst completed runs" not in md
    assert not list(tmp_path.iterdir())
