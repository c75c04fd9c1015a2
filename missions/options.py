"""The options that every program flying a scenario shares: ``--sensors`` and ``--controller``."""

from __future__ import annotations

import argparse

from dscquad.types import SensorLevel

SENSORS_HELP = (
    "state: the autopilot gets the 12 states (the paper); hil: it gets what the sensors measure and "
    "estimates (default: the scenario's [sensors] level, state unless it says otherwise)"
)


def add_sensors_option(ap: argparse.ArgumentParser, help: str = SENSORS_HELP) -> None:
    """``--sensors state|hil``: the sensor level, overriding the scenario's ``[sensors] level``."""
    ap.add_argument("--sensors", type=SensorLevel, choices=list(SensorLevel), default=None, help=help)


def add_controller_option(ap: argparse.ArgumentParser) -> None:
    """``--controller KIND``, the same on every program that flies a scenario."""
    ap.add_argument(
        "--controller",
        default=None,
        metavar="KIND",
        help="fly this controller instead of the scenario's: dsc, backstepping, pid, python:module:Class or "
        "python:file.py:Class (docs/controllers.md)",
    )
