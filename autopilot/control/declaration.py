"""What a built-in controller says about itself, in its own module, and how it registers.

A built-in controller class is decorated with :func:`builtin`::

    @builtin(ControllerDeclaration(kind="pid", title="PX4 v1.14's cascade ...", colour="tab:orange",
                                   param_prefix="PID", order=40))
    class PidController: ...

and that is all it takes: :mod:`autopilot.control.registry` imports every
module of ``autopilot.control`` once and knows the classes that registered
(by kind, in ``order``).  The facts other rooms need come from here:

* the vehicle's parameter names (``param_prefix``, :mod:`autopilot.vehicle.gain_params`);
* the comparison's table, colours and claims (``title``, ``colour``, ``terms``, ``role``,
  :mod:`missions.compare`);
* the sweep's gain paths (``sweep_section`` and ``sweepable``, :mod:`missions.sweep.paths`) and its
  engine (``batch_twin``: a controller without one flies every run on the scalar path).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar


class Role(enum.Enum):
    """What a built-in controller is to the paper's claims (docs/compare.md)."""

    SUBJECT = "subject"
    """The controller the claims are about (the paper's DSC cascade)."""
    TERMS_BASELINE = "terms_baseline"
    """The baseline claim 1 (DSC removes the explosion of terms) is judged against: integrator backstepping."""
    BASELINE = "baseline"
    """Claims 2 and 3 are judged against it."""


@dataclass(frozen=True)
class ControllerDeclaration:
    """A built-in controller's facts, declared next to its class."""

    kind: str
    """The name scenarios, ``--controller`` and logs use (the class's ``kind``)."""
    title: str
    """One line saying what it is (the comparison's table)."""
    colour: str
    """Its matplotlib colour in the comparison's figures."""
    param_prefix: str
    """The prefix of its gains as vehicle parameters (``DSC_X_LAM``; PX4 names where its Gains give them)."""
    order: int
    """Where it comes in :data:`autopilot.control.registry.KINDS` (and in reports): lower first."""
    terms: str = "-"
    """The expanded term count of the derivative its law needs, as the comparison shows it."""
    role: Role = Role.BASELINE
    batch_twin: bool = False
    """A batch twin flies its sweep runs together (:mod:`missions.sweep.batch`); False: the scalar path."""
    sweep_section: str = ""
    """The section of its sweep paths (``pid.pos_xy_p``); '' means the kind."""
    sweepable: tuple[str, ...] | None = None
    """The gains a sweep may vary, as dotted field paths of its Gains (``x.k1``); None: every gain."""

    @property
    def section(self) -> str:
        return self.sweep_section or self.kind


C = TypeVar("C", bound=type)

#: kind -> (declaration, class), filled as the controllers' modules are imported.
DECLARED: dict[str, tuple[ControllerDeclaration, type]] = {}


class DeclarationError(TypeError):
    """A built-in controller's declaration does not fit its class (a programming error, raised at import)."""


def builtin(declaration: ControllerDeclaration) -> Callable[[C], C]:
    """Register the decorated class as the built-in controller ``declaration.kind``; the class keeps it
    as ``declaration``.  Refused: a kind that is not the class's ``kind``, or one already registered."""

    def register(cls: C) -> C:
        kind = getattr(cls, "kind", None)
        if kind != declaration.kind:
            raise DeclarationError(f"{cls.__qualname__}: declares kind {declaration.kind!r} but its kind is {kind!r}")
        known = DECLARED.get(kind)
        if known is not None and known[1] is not cls:
            raise DeclarationError(f"{cls.__qualname__}: kind {kind!r} is already {known[1].__qualname__}'s")
        cls.declaration = declaration  # type: ignore[attr-defined]  # read through registry.declaration_of
        DECLARED[kind] = (declaration, cls)
        return cls

    return register
