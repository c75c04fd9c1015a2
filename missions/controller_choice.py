"""A scenario's ``[controller]`` section: which controller flies it, with which gains.

::

    [controller]
    kind = "pid"            # "dsc" (default), "backstepping", "pid", "python:package.module:Class"
                            # or "python:path/to/file.py:Class" (relative to the scenario file)
    preset = "px4-scaled"   # optional: one of the class's named gain sets (``presets``), the base of the gains
    [controller.gains]      # optional: the controller's Gains, key by key (its defaults, or the preset's, otherwise)
    pos_xy_p = 2.0

The ``[gains]`` section stays what it always was: the DSC gains of eq. 16.  A
scenario without ``[controller]`` is flown by the DSC cascade with ``[gains]``,
exactly as before.  For ``kind = "dsc"`` the gains may be given in ``[gains]``
or in ``[controller.gains]``, not in both.  For another kind ``[gains]`` is
still read (it is what ``--controller dsc`` flies) and ``[controller.gains]``
are that kind's gains.

``--controller KIND`` (on ``dscquad run``, ``replay``, ``fly``, ``sweep``,
``autopilot``) replaces the kind with :func:`with_controller`: the same kind
keeps the scenario's gains; another kind flies with its defaults (DSC: the
scenario's ``[gains]``).

Everything is checked when the scenario loads: the kind must resolve to a
class that fits the interface (:func:`autopilot.control.registry.resolve`
says what is missing) and the gains table must load into its ``Gains``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autopilot.control.dsc import DscGains
from autopilot.control.registry import PYTHON_PREFIX, ControllerError, load_gains, resolve
from dscquad.parameters import ParamError, load

DEFAULT_KIND = "dsc"
_KEYS = ("kind", "preset", "gains")


class ControllerChoiceError(ParamError):
    """A controller kind or its gains cannot be used; the message names the kind and what is wrong."""


@dataclass(frozen=True)
class ControllerChoice:
    """The kind and, for a kind other than DSC, its gains table (None: the class's defaults)."""

    kind: str = DEFAULT_KIND
    gains_table: Mapping[str, Any] | None = field(default=None, hash=False)
    """As written in ``[controller.gains]``; loaded into the class's Gains when the controller is built."""

    @property
    def is_dsc(self) -> bool:
        return self.kind == DEFAULT_KIND


def normalize_kind(kind: str, base_dir: Path | None) -> str:
    """``python:file.py:Class`` with the file made absolute (relative to ``base_dir``, default the cwd).

    >>> normalize_kind("pid", None)
    'pid'
    >>> normalize_kind("python:/x/ctl.py:C", Path("/elsewhere"))
    'python:/x/ctl.py:C'
    """
    if not kind.startswith(PYTHON_PREFIX):
        return kind
    module, sep, cls = kind[len(PYTHON_PREFIX) :].rpartition(":")
    if not sep or not module.endswith(".py"):
        return kind
    path = Path(module).expanduser()
    if not path.is_absolute():
        path = (base_dir if base_dir is not None else Path.cwd()) / path
    return f"{PYTHON_PREFIX}{path.resolve()}:{cls}"


def validate(choice: ControllerChoice, where: str) -> None:
    """Resolve the kind and load its gains table; ControllerChoiceError naming ``where`` if either fails."""
    try:
        cls = resolve(choice.kind)
        if not choice.is_dsc:
            load_gains(cls, choice.gains_table, f"{where.rstrip(']')}.gains]")
    except ControllerError as exc:
        raise ControllerChoiceError(f"{where if where.startswith('--') else where + ' kind'}: {exc}") from None
    except ParamError as exc:
        raise ControllerChoiceError(str(exc)) from None


def check_kind(kind: str | None, where: str = "--controller") -> str | None:
    """``kind`` normalised (see :func:`normalize_kind`) and checked to resolve; None stays None."""
    if kind is None:
        return None
    kind = normalize_kind(kind, None)
    validate(ControllerChoice(kind), where)
    return kind


def preset_table(kind: str, preset: Any, gains: Mapping[str, Any] | None, where: str) -> dict[str, Any]:
    """The gains table of ``kind``'s named preset, with the keys of ``gains`` (if any) written over it."""
    try:
        cls = resolve(kind)
    except ControllerError as exc:
        raise ControllerChoiceError(f"{where} kind: {exc}") from None
    presets: Mapping[str, Any] = getattr(cls, "presets", {})
    if not isinstance(preset, str) or preset not in presets:
        raise ParamError(f"{where} preset: {preset!r} is not a preset of {kind!r}; expected one of {sorted(presets)}")
    return merged(dataclasses.asdict(presets[preset]), gains or {})


def merged(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = value
    return out


def parse_controller(
    table: Any, dsc_gains: Any, where: str = "[controller]", base_dir: Path | None = None
) -> tuple[ControllerChoice, DscGains | None]:
    """The ``[controller]`` table (None: absent) -> the choice, and DSC gains it gives (None: see ``[gains]``).

    ``dsc_gains`` is the ``[gains]`` table (None when the scenario has none).
    """
    if table is None:
        return ControllerChoice(), None
    if not isinstance(table, Mapping):
        raise ParamError(f"{where}: expected a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(_KEYS))
    if unknown:
        raise ParamError(f"{where}: unknown key {unknown[0]!r}; expected one of {list(_KEYS)}")
    kind = table.get("kind", DEFAULT_KIND)
    if not isinstance(kind, str) or not kind:
        raise ParamError(f"{where} kind: expected a string such as 'dsc', 'pid' or 'python:module:Class', got {kind!r}")
    gains = table.get("gains")
    if gains is not None and not isinstance(gains, Mapping):
        raise ParamError(f"{where} gains: expected a table ([controller.gains]), got {type(gains).__name__}")
    kind = normalize_kind(kind, base_dir)
    preset = table.get("preset")
    if preset is not None:
        gains = preset_table(kind, preset, gains, where)
    choice = ControllerChoice(kind, None if gains is None else dict(gains))
    validate(choice, where)
    if choice.is_dsc and gains is not None:
        if dsc_gains is not None:
            raise ParamError(f"{where}: the DSC gains are given twice, in [gains] and in [controller.gains]; keep one")
        return dataclasses.replace(choice, gains_table=None), load(DscGains, gains, f"{where.rstrip(']')}.gains]")
    return choice, None
