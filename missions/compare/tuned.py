"""``dscquad compare --realistic --tuned DIR``: every controller on every realistic rung with its preset gains
and with the gains ``dscquad tune`` found (docs/tuning.md), side by side.

Where the gains come from: ``DIR/<tuned-rung>-<controller>/gains.toml`` (DSC also ``DIR/<tuned-rung>/gains.toml``,
the layout of docs/tuned/), as ``dscquad tune --out`` writes it.  A realistic rung takes the gains tuned on
the rung with its actuators: :data:`TUNED_ON` (the tuner's scenarios, missions/tune/scenarios/, are the
state-level motor-lag rung and the same plus the 4 ms link delay; the mocap, RTK and GPS rungs have the
motor-lag rung's motors and no delay).  A rung and controller with no gains file is flown once, with the
preset, and the table says "not tuned".

The tuned flight is the rung's scenario file with the gains file's tables laid over it (``[gains]`` for
DSC, ``[controller]`` for the others), written into ``OUT/scenarios/tuned/`` and flown at the same seeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.control.registry import label
from dscquad.parameters import ParamError
from dscquad.tomlfile import dumps, read_toml
from missions.compare.measures import Measures
from missions.compare.realistic import BASE
from missions.compare.robustness import folder_name
from missions.compare.seeds import stat, summarize
from missions.controller_choice import DEFAULT_KIND
from missions.report import Block, Heading, Paragraph, Table

#: The tuner's rung (a folder prefix under the tuned DIR) whose gains each realistic rung flies.
TUNED_ON = {
    "2-motor-lag": "motor-lag",
    "3-mocap": "motor-lag",
    "4-rtk": "motor-lag",
    "4b-gps": "motor-lag",
    "5-link-delay": "motor-lag-delay",
}
#: The repository's tuned gains (docs/tuned/), the default of ``--tuned`` given without a folder.
REPO_TUNED_DIR = Path(__file__).resolve().parents[2] / "docs" / "tuned"


@dataclass(frozen=True)
class TunedCase:
    """One realistic rung and controller: its preset flight's key, and the tuned flight's file (None: not tuned)."""

    rung: str
    """The rung's scenario key (its file's stem, e.g. ``noise-2-motor-lag``)."""
    controller: str
    gains: Path | None
    scenario: Path | None

    @property
    def key(self) -> str:
        return self.scenario.stem if self.scenario is not None else ""


def gains_file(tuned_dir: Path, rung_key: str, controller: str) -> Path | None:
    """The gains file a rung and controller fly with (None: none in ``tuned_dir``)."""
    on = TUNED_ON.get(rung_key.removeprefix(f"{BASE}-"))
    if on is None:
        return None
    candidates = [tuned_dir / f"{on}-{folder_name(controller)}" / "gains.toml"]
    if controller == DEFAULT_KIND:  # the DSC gains may also be the rung's own [gains]
        candidates.append(tuned_dir / on / "gains.toml")
    return next((p for p in candidates if p.is_file()), None)


def _laid_over(rung_doc: dict[str, Any], gains_doc: dict[str, Any], gains: Path) -> dict[str, Any]:
    tables = {k: v for k, v in gains_doc.items() if k in ("gains", "controller")}
    if not tables:
        raise ParamError(f"{gains}: no [gains] nor [controller] table (expected dscquad tune's gains.toml)")
    return {**rung_doc, **tables}


def write_tuned(
    out_dir: Path, tuned_dir: Path, rung_paths: Sequence[str], controllers: Sequence[str]
) -> list[TunedCase]:
    """Every rung and controller; the tuned ones' scenario files written into ``out_dir/scenarios/tuned/``."""
    if not tuned_dir.is_dir():
        raise ParamError(f"--tuned {tuned_dir}: no such folder")
    folder = out_dir / "scenarios" / "tuned"
    cases = []
    for path in rung_paths:
        rung = Path(path).stem
        for kind in controllers:
            gains = gains_file(tuned_dir, rung, kind)
            if gains is None:
                cases.append(TunedCase(rung, kind, None, None))
                continue
            doc, _ = read_toml(Path(path))
            gdoc, _ = read_toml(gains)
            folder.mkdir(parents=True, exist_ok=True)
            target = folder / f"{rung}-tuned-{folder_name(kind)}.toml"
            target.write_text(f"# {rung} with the gains of {gains} (dscquad compare --tuned)\n"
                              + dumps(_laid_over(doc, gdoc, gains)), encoding="utf-8")  # fmt: skip
            cases.append(TunedCase(rung, kind, gains, target))
    return cases


HEADERS = [
    "rung",
    "controller",
    "preset: verdict (held on seeds)",
    "preset: max abs e_X / e_Y (mm)",
    "preset: failed criteria",
    "tuned gains",
    "tuned: verdict (held on seeds)",
    "tuned: max abs e_X / e_Y (mm)",
    "tuned: failed criteria",
]


def _cells(measures: Sequence[Measures], kind: str, key: str) -> list[str]:
    s = summarize(measures, kind, key)
    ex = stat(measures, kind, key, lambda m: m.max_m.get("x", float("nan"))).text(".3g", 1e3)
    ey = stat(measures, kind, key, lambda m: m.max_m.get("y", float("nan"))).text(".3g", 1e3)
    return [f"{s.word} ({s.held_text()})", f"{ex} / {ey}", s.failed_text()]


def tuned_rows(cases: Sequence[TunedCase], measures: Sequence[Measures], tuned_dir: Path) -> list[list[str]]:
    rows = []
    for c in cases:
        preset = _cells(measures, c.controller, c.rung)
        if c.scenario is None:
            rows.append([c.rung, label(c.controller), *preset, "not tuned", "not tuned", "-", "-"])
            continue
        try:
            shown = str(c.gains.relative_to(tuned_dir.parent)) if c.gains is not None else "-"
        except ValueError:
            shown = str(c.gains)
        rows.append([c.rung, label(c.controller), *preset, f"`{shown}`", *_cells(measures, c.controller, c.key)])
    return rows


def _shown(path: Path) -> str:
    """A folder relative to the repository when it is in it (docs/tuned), else as given."""
    try:
        return str(path.resolve().relative_to(REPO_TUNED_DIR.parents[1]))
    except ValueError:
        return str(path)


def tuned_blocks(cases: Sequence[TunedCase], measures: Sequence[Measures], tuned_dir: Path) -> list[Block]:
    if not cases:
        return []
    return [
        Heading(2, "Preset gains beside tuned gains"),
        Paragraph(
            "Every controller on every realistic rung, flown with its preset gains (DSC: the paper's eq. 16; the "
            "others their defaults, docs/controllers.md) and with the gains `dscquad tune` found "
            f"(`{_shown(tuned_dir)}`, docs/tuning.md), at the same seeds. The mocap, RTK and GPS rungs fly the "
            "gains tuned on the state-level motor-lag rung (the same motors), the link-delay rung those tuned with "
            "the 4 ms delay; 'not tuned' where no gains file exists. Max errors: the mean over the seeds +- the 95 % "
            "interval."
        ),
        Table(HEADERS, tuned_rows(cases, measures, tuned_dir)),
    ]


def tuned_json(cases: Sequence[TunedCase], measures: Sequence[Measures], tuned_dir: Path) -> list[dict[str, Any]]:
    return [dict(zip(HEADERS, r)) for r in tuned_rows(cases, measures, tuned_dir)]
