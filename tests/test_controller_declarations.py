"""A controller is one file (issue 18 §5): each built-in declares its facts next to its class and registers
itself; the vehicle's parameter names, compare's table, colours and claims, and the sweep's gain paths and
engine all read the declaration.  And one parameter descriptor (§4) under the vehicle's, the gains' and the
sweep's parameters."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest

from autopilot.control.backstepping import TERM_COUNTS, BacksteppingController
from autopilot.control.cf_backstepping import CfBacksteppingController
from autopilot.control.declaration import ControllerDeclaration, DeclarationError, Role, builtin
from autopilot.control.dsc import DscController
from autopilot.control.pid import PidController, PidGains
from autopilot.control.registry import (
    DECLARATIONS,
    KINDS,
    declaration_of,
    has_batch_twin,
    resolve,
    scalar_path_note,
    with_role,
)
from autopilot.vehicle.gain_params import gain_params, prefix_for
from autopilot.vehicle.param_registry import RESERVED_NAMES, VehicleParams
from dscquad.parameters import Param, ParamError, ValueKind
from missions.compare.figures import color
from missions.compare.verdicts import DSC, all_verdicts
from missions.sweep import loads_spec, read_results, run_sweep
from missions.sweep.batch import batch_key
from missions.sweep.cli import main as sweep_main
from missions.sweep.paths import PARAMS, base_value, lookup

BUILTINS: dict[str, Any] = {
    "dsc": DscController,
    "backstepping": BacksteppingController,
    "cf-backstepping": CfBacksteppingController,
    "pid": PidController,
}


# -- the declaration --------------------------------------------------------------------------------------------------


def test_every_builtin_controller_registers_itself_with_its_declaration_in_its_own_module() -> None:
    assert KINDS == ("dsc", "backstepping", "cf-backstepping", "pid")  # the declared order
    assert [d.order for d in DECLARATIONS] == sorted(d.order for d in DECLARATIONS)
    for kind, cls in BUILTINS.items():
        decl = declaration_of(kind)
        assert decl is not None and decl.kind == cls.kind == kind
        assert cls.declaration is decl
        assert resolve(kind) is cls
    assert declaration_of("python:mine.py:Mine") is None


def test_the_parameter_prefixes_are_the_declared_ones_and_the_names_on_the_wire_stay() -> None:
    assert {k: prefix_for(c) for k, c in BUILTINS.items()} == {
        "dsc": "DSC",
        "backstepping": "BS",
        "cf-backstepping": "CFB",
        "pid": "PID",
    }
    names = [p.name for p in gain_params(CfBacksteppingController.Gains, "CFB", RESERVED_NAMES)]
    assert names[:2] == ["CFB_X_LAM", "CFB_X_ETA1"]

    class MyDsc(DscController):  # a user's subclass of a built-in, under its own kind
        kind = "my-dsc"

    assert prefix_for(MyDsc) == "MY_DSC" and declaration_of("my-dsc") is None


def test_the_declared_term_counts_are_the_derived_ones() -> None:
    dsc, bs = declaration_of("dsc"), declaration_of("backstepping")
    assert dsc is not None and dsc.terms.startswith(f"{TERM_COUNTS['dsc/theta_d_dot']} ")
    assert bs is not None and bs.terms.startswith(
        f"{TERM_COUNTS['backstepping/nu1_dot']} / {TERM_COUNTS['backstepping/nu1_ddot']:,} "
    )


def test_a_declaration_that_does_not_fit_its_class_is_refused_at_import() -> None:
    class Mine:
        kind = "mine"

    with pytest.raises(DeclarationError, match="declares kind 'other' but its kind is 'mine'"):
        builtin(ControllerDeclaration("other", "t", "red", "MINE", 99))(Mine)

    class Impostor:
        kind = "pid"

    with pytest.raises(DeclarationError, match="kind 'pid' is already PidController's"):
        builtin(ControllerDeclaration("pid", "t", "red", "PID", 99))(Impostor)


# -- compare reads the declarations ------------------------------------------------------------------------------------


def test_compare_colours_are_the_declared_ones_and_a_users_class_gets_another() -> None:
    kinds = [*KINDS, "python:a.py:A"]
    for kind in KINDS:
        decl = declaration_of(kind)
        assert decl is not None and color(kind, kinds) == decl.colour
    assert color("python:a.py:A", kinds) not in {d.colour for d in DECLARATIONS if d.kind != "cf-backstepping"}


def test_compare_claims_are_keyed_on_the_declared_roles() -> None:
    assert DSC == "dsc" and with_role(Role.SUBJECT) == ("dsc",) and with_role(Role.TERMS_BASELINE) == ("backstepping",)
    with_bs = all_verdicts([], [], ["dsc", "backstepping", "pid"])
    assert [(v.claim, v.baseline) for v in with_bs] == [
        ("terms", "backstepping"),
        ("uncertainty", "backstepping"),
        ("uncertainty", "pid"),
        ("noise", "backstepping"),
        ("noise", "pid"),
    ]
    assert [v.claim for v in all_verdicts([], [], ["dsc", "pid"])] == ["uncertainty", "noise"]
    assert all_verdicts([], [], ["pid", "backstepping"]) == []  # no subject: no claim


# -- every controller's gains can be swept ----------------------------------------------------------------------------

_SPEC = """
[sweep]
name = "t-gains"
base = "nominal"
[fixed]
scenario.duration_s = 3.6  # past the metrics window start (3 s)
[[axis]]
param = "{param}"
values = [{a}, {b}]
"""


@pytest.mark.parametrize(
    ("kind", "param", "a", "b"),
    [("pid", "pid.pos_xy_p", 1.0, 3.0), ("backstepping", "backstepping.x.lam", 1.0, 4.0)],
)
def test_a_sweep_varies_a_pid_or_backstepping_gain_and_flies_it(
    tmp_path: Path, kind: str, param: str, a: float, b: float
) -> None:
    spec = loads_spec(_SPEC.format(param=param, a=a, b=b), controller=kind)
    leaf = param.split(".", 1)[1].split(".")
    flown = []
    for task in spec.runs:
        table = task.scenario.controller.gains_table
        assert task.scenario.controller.kind == kind and table is not None
        node = table
        for name in leaf[:-1]:
            node = node[name]
        flown.append(node[leaf[-1]])
        assert batch_key(task) is None  # no batch twin: the scalar path
    assert flown == [a, b]
    result = run_sweep(spec, tmp_path, workers=1, progress=False)
    assert result.computed == 2
    rows = read_results(tmp_path, {param: PARAMS[param]})
    assert sorted(r[param] for r in rows) == [a, b]
    assert all(r["outcome"] == "completed" for r in rows)
    errors = [r["max_xy_m"] for r in rows]
    assert errors[0] != errors[1] and all(math.isfinite(e) for e in errors)  # the gain changed the flight


def test_an_unknown_controller_gain_is_refused_by_name() -> None:
    with pytest.raises(ParamError, match=r"unknown parameter 'pid.pos_xy_pp'; expected one of \['pid.pos_xy_p'"):
        lookup("pid.pos_xy_pp", "[[axis]] #1")
    with pytest.raises(ParamError, match="unknown parameter 'pid.pos_xy_pp'"):
        loads_spec(_SPEC.format(param="pid.pos_xy_pp", a=1.0, b=2.0), controller="pid")


def test_a_gain_out_of_its_declared_range_is_refused_naming_the_path() -> None:
    with pytest.raises(ParamError, match=r"\(pid.pos_xy_p\) values\[1\] = 60.0: expected a number in \[0, 50\] 1/s"):
        loads_spec(_SPEC.format(param="pid.pos_xy_p", a=1.0, b=60.0), controller="pid")


def test_another_controllers_gain_is_refused_for_the_one_that_flies() -> None:
    with pytest.raises(ParamError, match=r"'pid.pos_xy_p' varies the pid gains but the runs are flown by 'dsc'"):
        loads_spec(_SPEC.format(param="pid.pos_xy_p", a=1.0, b=2.0))
    with pytest.raises(ParamError, match=r"'backstepping.x.lam' varies the backstepping gains .* flown by 'pid'"):
        loads_spec(_SPEC.format(param="backstepping.x.lam", a=1.0, b=2.0), controller="pid")


def test_the_nominal_value_of_a_controller_gain_is_its_scenarios_or_its_default() -> None:
    spec = loads_spec(_SPEC.format(param="pid.vel_xy_p", a=1.0, b=2.0), controller="pid")
    assert base_value(spec.base, "pid.vel_xy_p") == PidGains().vel_xy_p
    assert base_value(spec.runs[1].scenario, "pid.vel_xy_p") == 2.0


def test_only_a_controller_with_a_batch_twin_flies_on_the_batch_engine_and_the_sweep_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert [k for k in KINDS if has_batch_twin(k)] == ["dsc"] and scalar_path_note("dsc") == ""
    assert scalar_path_note("pid") == "controller 'pid' has no batch twin: its runs fly on the scalar path (one by one)"
    spec = tmp_path / "spec.toml"
    spec.write_text(_SPEC.format(param="plant.mass_scale", a=1.0, b=1.1), encoding="utf-8")
    args = [str(spec), "--out", str(tmp_path / "out"), "--workers", "1", "--no-progress", "--no-report"]
    assert sweep_main([*args, "--controller", "backstepping"]) in (0, None)
    assert "controller 'backstepping' has no batch twin: its runs fly on the scalar path" in capsys.readouterr().out


# -- one parameter descriptor -----------------------------------------------------------------------------------------


def test_the_vehicle_the_gains_and_the_sweep_share_one_descriptor() -> None:
    gp = {g.name: g for g in gain_params(PidGains, "PID", RESERVED_NAMES)}
    params = VehicleParams(gains=PidGains(), prefix="PID")
    spec = params.spec("MPC_XY_P")
    assert spec.param is gp["MPC_XY_P"].param  # the vehicle serves the gain's own descriptor
    swept = PARAMS["pid.pos_xy_p"].param
    assert isinstance(swept, Param) and (swept.unit, swept.lo, swept.hi) == (spec.unit, spec.lo, spec.hi)
    assert swept.doc == spec.doc == "horizontal position P (MPC_XY_P)"
    assert params.spec("MPC_ACC_DECOUPLE").param.kind is ValueKind.BOOL and params.spec("MPC_ACC_DECOUPLE").integer


@pytest.mark.parametrize(
    ("param", "value", "expected"),
    [
        (Param(ValueKind.FLOAT, "m", 0.0, 2.0, "d"), 1, 1.0),
        (Param(ValueKind.INT, "", 0, 9, "d"), 3.0, 3),
        (Param(ValueKind.BOOL, "", None, None, "d"), True, True),
        (Param(ValueKind.STR, "", None, None, "d", choices=("a", "b")), "b", "b"),
    ],
)
def test_the_descriptor_converts_a_good_value_to_its_kind(param: Param, value: object, expected: object) -> None:
    got = param.convert(value, "x")
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize(
    ("param", "value", "message"),
    [
        (Param(ValueKind.FLOAT, "m", 0.0, 2.0, "d", lo_open=True), 0.0, r"x = 0.0: expected a number in \(0, 2\] m"),
        (Param(ValueKind.FLOAT, "m", 0.0, 2.0, "d"), math.nan, "x: expected a number in"),
        (Param(ValueKind.INT, "", 0, 9, "d"), 2.5, r"x: expected an integer in \[0, 9\], got 2.5"),
        (Param(ValueKind.BOOL, "", None, None, "d"), 1, "x: expected true or false, got 1"),
        (Param(ValueKind.STR, "", None, None, "d", choices=("a",)), "c", r"x: expected one of \['a'\], got 'c'"),
    ],
)
def test_the_descriptor_refuses_a_bad_value_naming_where(param: Param, value: object, message: str) -> None:
    with pytest.raises(ParamError, match=message):
        param.convert(value, "x")


def test_a_declaration_may_limit_the_gains_a_sweep_varies(monkeypatch: pytest.MonkeyPatch) -> None:
    import missions.sweep.paths as paths

    narrowed = [
        d if d.kind != "pid" else dataclasses.replace(d, sweepable=("pos_xy_p", "vel_xy_i")) for d in DECLARATIONS
    ]
    monkeypatch.setattr(paths, "DECLARATIONS", tuple(narrowed))
    pid_paths = [i.path for i in paths._controller_gain_paths() if i.path.startswith("pid.")]
    assert pid_paths == ["pid.pos_xy_p", "pid.vel_xy_i"]
    assert len([p for p in PARAMS if p.startswith("pid.")]) == len(gain_params(PidGains, "PID"))  # None: every gain
