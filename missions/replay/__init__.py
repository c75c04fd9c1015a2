"""The paper replay: fly Section V's scenarios, measure the claims, redraw the figures, write the report.

Rooms: :mod:`.runs` (what became of each scenario), :mod:`.flights` (flying
them through a transport into an output folder), :mod:`.claims`,
:mod:`.figures`, :mod:`.report` (the report assembled on :mod:`missions.report`),
:mod:`.cli` (``dscquad replay``).
"""

from missions.replay.cli import main

__all__ = ["main"]
