"""Choose a controller by kind, check that it fits the interface, and guard its steps.

Kinds: the built-in controllers' (:data:`KINDS`: ``"dsc"``, the paper's cascade, ``"backstepping"``,
``"cf-backstepping"``, ``"pid"``; each registers itself, :mod:`autopilot.control.declaration`), or
``"python:package.module:Class"`` for a user's own class, imported with
:mod:`importlib`, or ``"python:path/to/file.py:Class"`` for a class in a
Python file (relative paths from the working directory; docs/controllers.md
has a copyable example)::

    >>> from dscquad.quadrotor import QuadrotorParams
    >>> ctl = build_controller("pid", QuadrotorParams(), {"pos_xy_p": 2.0})
    >>> type(ctl).__name__, ctl.gains.pos_xy_p
    ('PidController', 2.0)
    >>> build_controller("pid", QuadrotorParams(), {"pos_xy_pp": 2.0})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    dscquad.parameters.ParamError: [controller.gains]: unknown key 'pos_xy_pp'; expected one of [...]

A controller class fits when it has (checked at start-up by
:func:`check_controller_class`, which names what is missing):

* ``kind``: a short name (str) for logs and reports;
* ``Gains``: a frozen dataclass, its gains type; a gains table is loaded into
  it with :func:`dscquad.parameters.load` (unknown, missing, mistyped or
  out-of-range keys are refused, naming the key), no table means ``Gains()``;
* ``signal_names``: a tuple of distinct names of its extra signals;
* ``__init__(model, gains)``, ``reset()``, ``step(state, ref)``,
  ``set_gains(gains)``, ``set_model(model)``, as in :class:`~autopilot.control.base.Controller`.

:func:`guard_step` wraps ``step`` so that an exception, a non-finite command or
signal, or an output that is not a :class:`ControlOutput` for this state
becomes a :class:`ControllerStepError` naming the controller, with a
:class:`StepFailure` saying which.  There is no time budget here (the autopilot
has no wall clock); the process that owns the clock checks that.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import importlib
import importlib.util
import inspect
import math
import pkgutil
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, cast

import autopilot.control as _package
from autopilot.control.base import Controller, ControlOutput
from autopilot.control.declaration import DECLARED, ControllerDeclaration, Role
from dscquad.parameters import load
from dscquad.quadrotor import QuadrotorParams
from dscquad.runtime import Interrupted
from dscquad.types import Reference, VehicleState


def _discover() -> None:
    """Import every module of ``autopilot.control``: each built-in controller registers itself
    (:func:`autopilot.control.declaration.builtin`), so adding one touches its own file only."""
    for module in pkgutil.iter_modules(_package.__path__):
        if module.name != "registry" and not module.name.startswith("_"):
            importlib.import_module(f"{_package.__name__}.{module.name}")


_discover()
#: The built-in declarations, in the order reports list them (each controller's ``order``).
DECLARATIONS: tuple[ControllerDeclaration, ...] = tuple(
    sorted((d for d, _ in DECLARED.values()), key=lambda d: d.order)
)
#: The built-in kinds, in the order reports list them.
KINDS: tuple[str, ...] = tuple(d.kind for d in DECLARATIONS)
#: Prefix of a user's class: ``python:package.module:Class``.
PYTHON_PREFIX = "python:"

_BUILTIN: dict[str, type] = {d.kind: DECLARED[d.kind][1] for d in DECLARATIONS}
_BY_KIND: dict[str, ControllerDeclaration] = {d.kind: d for d in DECLARATIONS}
#: The built-in classes: trusted to return a well-formed ControlOutput (see :func:`is_builtin`).
BUILTIN_CLASSES: frozenset[type] = frozenset(_BUILTIN.values())

#: Methods every controller has, with the positional arguments (after self) each takes.
_METHODS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("__init__", ("model", "gains")),
    ("reset", ()),
    ("step", ("state", "ref")),
    ("set_gains", ("gains",)),
    ("set_model", ("model",)),
)

StepFn = Callable[[VehicleState, Reference], ControlOutput]


class ControllerError(Exception):
    """A controller could not be chosen, built or stepped; ``controller`` names it."""

    def __init__(self, controller: str, message: str) -> None:
        super().__init__(f"controller {controller!r}: {message}")
        self.controller = controller


class ControllerKindError(ControllerError, ValueError):
    """The kind is not one of :data:`KINDS` nor an importable ``python:module:Class``."""


class ControllerInterfaceError(ControllerError, TypeError):
    """The class does not fit the controller interface; the message says exactly what is missing."""


class ControllerCallError(ControllerError, RuntimeError):
    """``reset``, ``set_gains``, ``set_model`` or the constructor raised; ``call`` names which."""

    def __init__(self, controller: str, call: str, exc: BaseException) -> None:
        super().__init__(controller, f"{call} raised {type(exc).__name__}: {exc}")
        self.call = call


def contained(who: str, call: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, any exception but the process's own shutdown signal (:class:`dscquad.runtime.Interrupted`)
    turned into :class:`ControllerCallError` naming the controller and ``call``: a user's ``SystemExit`` or
    ``KeyboardInterrupt`` included, so a controller cannot end the process behind its log's back."""
    try:
        return fn(*args)
    except Interrupted:
        raise
    except BaseException as exc:  # a user's code may raise anything; it becomes a value
        raise ControllerCallError(who, call, exc) from exc


class StepFailure(enum.Enum):
    """Why a guarded step failed."""

    RAISED = "raised"
    NON_FINITE_COMMAND = "non_finite_command"
    NON_FINITE_SIGNAL = "non_finite_signal"
    BAD_OUTPUT = "bad_output"


class ControllerStepError(ControllerError, RuntimeError):
    """A step raised, or returned a non-finite or malformed output (``failure`` says which)."""

    def __init__(self, controller: str, failure: StepFailure, time_us: int, detail: str) -> None:
        super().__init__(controller, f"step at t = {time_us * 1e-6:.6f} s: {failure.value}: {detail}")
        self.failure = failure
        self.time_us = time_us
        self.detail = detail


def resolve(kind: str) -> type:
    """The controller class for ``kind``, checked with :func:`check_controller_class`."""
    if not isinstance(kind, str):
        raise ControllerKindError(repr(kind), "expected a string kind")
    if kind in _BUILTIN:
        cls = _BUILTIN[kind]
    elif kind.startswith(PYTHON_PREFIX):
        cls = _import_class(kind)
    else:
        raise ControllerKindError(kind, f"unknown kind; expected one of {list(KINDS)} or 'python:package.module:Class'")
    check_controller_class(cls, kind)
    return cls


def _import_class(kind: str) -> type:
    spec = kind[len(PYTHON_PREFIX) :]
    module_name, sep, class_name = spec.rpartition(":")
    if not sep or not module_name or not class_name:
        raise ControllerKindError(kind, "expected 'python:package.module:Class' or 'python:path/to/file.py:Class'")
    try:
        module = _import_file(module_name) if module_name.endswith(".py") else importlib.import_module(module_name)
    except (ControllerKindError, Interrupted):
        raise
    except BaseException as exc:  # the user's module may fail in any way while importing
        raise ControllerKindError(kind, f"cannot import module {module_name!r}: {type(exc).__name__}: {exc}") from exc
    cls = getattr(module, class_name, None)
    if cls is None:
        raise ControllerKindError(kind, f"module {module_name!r} has no attribute {class_name!r}")
    if not inspect.isclass(cls):
        raise ControllerInterfaceError(kind, f"{class_name!r} is a {type(cls).__name__}, not a class")
    return cls


def _import_file(path_text: str) -> Any:
    """The module of a Python file (relative paths from the working directory), imported once per path.

    It is registered in ``sys.modules`` under a name made from the file's absolute path, so that a
    second build, pickling and ``inspect`` find it again.
    """
    path = Path(path_text).expanduser().resolve()
    if not path.is_file():
        raise ControllerKindError(f"python:{path_text}", f"no such file {str(path)!r}")
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    name = f"dscquad_user_controller_{path.stem.replace('-', '_')}_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ControllerKindError(f"python:{path_text}", f"{str(path)!r} is not a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def declaration_of(kind: str) -> ControllerDeclaration | None:
    """The declaration of the built-in ``kind``; None for a user's class."""
    return _BY_KIND.get(kind)


def with_role(role: Role) -> tuple[str, ...]:
    """The built-in kinds that play ``role`` in the paper's claims, in :data:`KINDS` order."""
    return tuple(d.kind for d in DECLARATIONS if d.role is role)


def has_batch_twin(kind: str) -> bool:
    """Whether the sweep's batch engine can fly ``kind`` (its declaration says it has a batch twin)."""
    d = _BY_KIND.get(kind)
    return d is not None and d.batch_twin


def scalar_path_note(kind: str) -> str:
    """The line a sweep prints for a controller without a batch twin ('' when it has one)."""
    if has_batch_twin(kind):
        return ""
    return f"controller {label(kind)!r} has no batch twin: its runs fly on the scalar path (one by one)"


def is_builtin(kind: str) -> bool:
    """``kind`` is one of :data:`KINDS` (not a user's ``python:`` class)."""
    return kind in _BUILTIN


def label(kind: str) -> str:
    """A short name of ``kind`` for messages: a file kind's path shortened to the file name.

    >>> label("pid"), label("python:/home/me/ctl/my_controller.py:MyController")
    ('pid', 'python:my_controller.py:MyController')
    """
    if not kind.startswith(PYTHON_PREFIX):
        return kind
    module_name, sep, class_name = kind[len(PYTHON_PREFIX) :].rpartition(":")
    if sep and module_name.endswith(".py"):
        return f"{PYTHON_PREFIX}{Path(module_name).name}:{class_name}"
    return kind


def check_controller_class(cls: type, name: str | None = None) -> None:
    """Raise :class:`ControllerInterfaceError` naming the first way ``cls`` does not fit the interface."""
    who = name if name is not None else getattr(cls, "__qualname__", repr(cls))
    if not inspect.isclass(cls):
        raise ControllerInterfaceError(who, f"expected a class, got {type(cls).__name__}")
    _check_kind_attr(cls, who)
    _check_gains_type(cls, who)
    _check_signal_names(cls, who)
    for method, args in _METHODS:
        _check_method(cls, who, method, args)


def _check_kind_attr(cls: type, who: str) -> None:
    kind = getattr(cls, "kind", None)
    if not isinstance(kind, str) or not kind:
        raise ControllerInterfaceError(who, "missing class attribute 'kind' (a non-empty str naming the controller)")


def _check_gains_type(cls: type, who: str) -> None:
    gains_type = getattr(cls, "Gains", None)
    if gains_type is None:
        raise ControllerInterfaceError(who, "missing class attribute 'Gains' (the controller's gains dataclass)")
    if not (inspect.isclass(gains_type) and dataclasses.is_dataclass(gains_type)):
        raise ControllerInterfaceError(who, f"'Gains' = {gains_type!r} is not a dataclass")
    params: Any = getattr(gains_type, "__dataclass_params__", None)
    if params is None or not params.frozen:
        raise ControllerInterfaceError(who, f"'Gains' ({gains_type.__name__}) is a dataclass but not frozen=True")


def _check_signal_names(cls: type, who: str) -> None:
    names = getattr(cls, "signal_names", None)
    if not isinstance(names, tuple) or not all(isinstance(s, str) and s for s in names):
        raise ControllerInterfaceError(who, "missing class attribute 'signal_names' (a tuple of non-empty str)")
    if len(set(names)) != len(names):
        dup = sorted({s for s in names if names.count(s) > 1})
        raise ControllerInterfaceError(who, f"'signal_names' repeats {dup}")


def _check_method(cls: type, who: str, method: str, args: tuple[str, ...]) -> None:
    wanted = f"{method}(self{''.join(', ' + a for a in args)})"
    fn = getattr(cls, method, None)
    if method == "__init__" and fn is object.__init__:
        fn = None
    if fn is None or not callable(fn):
        raise ControllerInterfaceError(who, f"missing method {wanted}")
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):  # a builtin without a signature: cannot check, accept
        return
    try:
        sig.bind(None, *args)
    except TypeError as exc:
        has = f"{method}({', '.join(sig.parameters)})"
        raise ControllerInterfaceError(who, f"{has} cannot be called as {wanted}: {exc}") from None


def load_gains(cls: Any, table: Mapping[str, Any] | None, source: str = "[controller.gains]") -> Any:
    """The gains of ``cls`` from a table (``dscquad.parameters.load``), or its defaults when ``table`` is None."""
    gains_type = cls.Gains
    if table is not None:
        return load(gains_type, table, source)
    try:
        return gains_type()
    except TypeError as exc:
        raise ControllerInterfaceError(
            getattr(cls, "kind", cls.__qualname__),
            f"{gains_type.__name__}() has no defaults for every field ({exc}); give a {source} table",
        ) from None


def build_controller(
    kind: str, model: QuadrotorParams, gains: Mapping[str, Any] | None = None, source: str = "[controller.gains]"
) -> Controller:
    """A controller of ``kind`` on the nominal ``model``, with ``gains`` loaded into its Gains (None: defaults).

    Raises :class:`ControllerKindError` / :class:`ControllerInterfaceError` for a
    kind or class that cannot be used, :class:`dscquad.parameters.ParamError`
    for a gains table that is wrong (naming the key and ``source``).
    """
    cls = resolve(kind)
    return instantiate(kind, cls, model, load_gains(cls, gains, source))


def instantiate(kind: str, cls: Any, model: QuadrotorParams, gains: Any) -> Controller:
    """``cls(model, gains)`` for a class :func:`resolve` gave, refused with :class:`ControllerInterfaceError`
    if the constructor raises or leaves no ``model`` / ``gains`` attribute."""
    try:
        ctl = cls(model, gains)
    except Interrupted:
        raise
    except BaseException as exc:  # the user's constructor may fail in any way (SystemExit too)
        detail = f"{cls.__name__}(model, gains) raised {type(exc).__name__}: {exc}"
        raise ControllerInterfaceError(kind, detail) from exc
    for attr in ("model", "gains"):
        if not hasattr(ctl, attr):
            raise ControllerInterfaceError(kind, f"instance has no attribute {attr!r} after __init__(model, gains)")
    return cast(Controller, ctl)


def guard_step(controller: Controller, name: str | None = None) -> StepFn:
    """``controller.step`` that raises :class:`ControllerStepError` instead of returning garbage.

    Refused: an exception from ``step``; an output that is not a
    :class:`ControlOutput`, echoes another time than the state's, or carries a
    number of signals other than ``len(signal_names)``; any non-finite motor
    speed or U (NON_FINITE_COMMAND); any non-finite attitude signal or extra
    signal (NON_FINITE_SIGNAL).  ``name`` defaults to the controller's ``kind``.
    """
    who = name if name is not None else str(getattr(controller, "kind", type(controller).__name__))
    step = controller.step
    n_signals = len(type(controller).signal_names)
    isfinite = math.isfinite
    output_type = ControlOutput

    def bad(state: VehicleState, failure: StepFailure, detail: str) -> ControllerStepError:
        return ControllerStepError(who, failure, state.time_us, detail)

    # The 500 Hz path: one unpacking of the output (cheaper than attribute access on the named
    # tuples), and one finiteness test per group (a sum is non-finite iff a term is, or two
    # infinities cancel into NaN).
    def guarded(state: VehicleState, ref: Reference) -> ControlOutput:
        try:
            out = step(state, ref)
        except Interrupted:  # the process's own shutdown signal
            raise
        except BaseException as exc:  # any failure of the user's code (SystemExit too) is a value
            raise ControllerStepError(who, StepFailure.RAISED, state.time_us, f"{type(exc).__name__}: {exc}") from exc
        if type(out) is not output_type and not isinstance(out, output_type):
            raise bad(state, StepFailure.BAD_OUTPUT, f"returned {type(out).__name__}")
        command, u1, u2, u3, u4, tb, pb, td, pd, _, signals = out
        t_us, w1, w2, w3, w4 = command
        if t_us != state[0]:
            raise bad(state, StepFailure.BAD_OUTPUT, f"command echoes time_us {t_us}, not {state.time_us}")
        if len(signals) != n_signals:
            raise bad(state, StepFailure.BAD_OUTPUT, f"{len(signals)} signals for {n_signals} signal_names")
        if not isfinite(w1 + w2 + w3 + w4 + u1 + u2 + u3 + u4):
            raise bad(state, StepFailure.NON_FINITE_COMMAND, _non_finite(out, "command"))
        sig = tb + pb + td + pd
        if n_signals:
            sig += sum(signals)
        if not isfinite(sig):
            raise bad(state, StepFailure.NON_FINITE_SIGNAL, _non_finite(out, "signal"))
        return out

    return guarded


def raised(name: str, state: VehicleState, exc: BaseException) -> ControllerStepError:
    """The :class:`ControllerStepError` for an exception a controller's step raised."""
    return ControllerStepError(name, StepFailure.RAISED, state.time_us, f"{type(exc).__name__}: {exc}")


def non_finite_command(name: str, state: VehicleState, out: ControlOutput) -> ControllerStepError:
    """The :class:`ControllerStepError` for a step whose motor command or U is not finite."""
    return ControllerStepError(name, StepFailure.NON_FINITE_COMMAND, state.time_us, _non_finite(out, "command"))


def checked_step(controller: Controller, name: str | None = None) -> StepFn:
    """The step a loop should call: :func:`guard_step` for a user's class; for a built-in one its own
    ``step`` with exceptions and a non-finite motor command turned into :class:`ControllerStepError`
    (the built-ins always return a well-formed :class:`ControlOutput`, so its shape is not checked)."""
    if type(controller) not in BUILTIN_CLASSES:
        return guard_step(controller, name)
    who = name if name is not None else controller.kind
    step = controller.step
    isfinite = math.isfinite

    def checked(state: VehicleState, ref: Reference) -> ControlOutput:
        try:
            out = step(state, ref)
        except Interrupted:
            raise
        except BaseException as exc:  # a value for the runner, naming the controller
            raise raised(who, state, exc) from exc
        c = out[0]
        if not isfinite(c[1] + c[2] + c[3] + c[4]):
            raise non_finite_command(who, state, out)
        return out

    return checked


def _non_finite(out: ControlOutput, group: str) -> str:
    c = out.command
    if group == "command":
        values = dict(zip(c._fields[1:], c.speeds()))
        values.update(u1_n=out.u1_n, u2_n=out.u2_n, u3_n=out.u3_n, u4_nm=out.u4_nm)
    else:
        values = {k: getattr(out, k) for k in ("theta_bar_rad", "phi_bar_rad", "theta_d_rad", "phi_d_rad")}
        values.update({f"signals[{i}]": v for i, v in enumerate(out.signals)})
    bad = [f"{k} = {v!r}" for k, v in values.items() if not math.isfinite(v)]
    return ", ".join(bad)
