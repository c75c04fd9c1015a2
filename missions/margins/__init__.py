"""Stability margins of a scenario's controller: every loop linearized from the real objects (docs/margins.md).

The public entry points: :func:`compute_margins` (a scenario and a controller
kind to a :class:`MarginsReport`) and :func:`margins_blocks` (a report as
blocks of missions/report/document.py, for any report's margins section), and
:func:`summary_blocks` (several labelled reports as one compact table: a
ladder's rungs, a comparison's controllers).
"""

from missions.margins.analysis import LoopMargins, MarginsReport, compute_margins
from missions.margins.report import margins_blocks, summary_blocks

__all__ = ["LoopMargins", "MarginsReport", "compute_margins", "margins_blocks", "summary_blocks"]
