"""MAVSDK 4 flies three sorties: a client for tests/test_gcs_clients.py, run in its own process.

    python tests/mavsdk4_sorties.py grpc|native API_PORT

``grpc``: MAVSDK-Python 4 (PyPI ``mavsdk-grpc``, module ``mavsdk_grpc``, a bundled ``mavsdk_server``).  Its
generated protobuf modules register the same file names as MAVSDK-Python 3's (``action/action.proto``...), so
the two cannot be imported in one process: the test process keeps 3.x, this one 4.
``native``: MAVSDK 4's native binding (PyPI ``mavsdk`` >= 4, its asyncio API), which installs the module
``mavsdk`` as 3.x does: run with its folder first on ``PYTHONPATH``.

For each sortie: wait until armable with a global position, arm, take off, wait for 2.2 m relative altitude,
land, then print ``landed N`` when telemetry says not in air and ``disarmed N`` when the vehicle disarmed
itself.  Every wait is bounded: one that runs out prints ``timeout N WHAT`` and the script exits 1.
"""

from __future__ import annotations

import asyncio
import sys
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

WAIT_S = 60.0


async def _first(stream: AsyncIterator[Any], ok: Callable[[Any], bool]) -> None:
    """Read ``stream`` until ``ok`` holds for a value, then close it."""
    try:
        async for value in stream:
            if ok(value):
                return
    finally:
        aclose = getattr(stream, "aclose", None)
        if aclose is not None:
            await aclose()


async def _sorties(telemetry: Any, action: Any, streams: dict[str, Callable[[], AsyncIterator[Any]]]) -> int:
    for sortie in (1, 2, 3):
        steps: list[tuple[str, Callable[[], Awaitable[Any]]]] = [
            ("armable", lambda: _first(streams["health"](), lambda h: h.is_armable and h.is_global_position_ok)),
            ("arm", action.arm),
            ("takeoff", action.takeoff),
            ("climb", lambda: _first(streams["position"](), lambda p: p.relative_altitude_m > 2.2)),
            ("land", action.land),
            ("landed", lambda: _first(streams["in_air"](), lambda in_air: not in_air)),
            ("disarmed", lambda: _first(streams["armed"](), lambda armed: not armed)),
        ]
        for what, step in steps:
            try:
                await asyncio.wait_for(step(), WAIT_S)
            except TimeoutError:
                print(f"timeout {sortie} {what}", flush=True)
                return 1
            if what in ("landed", "disarmed"):
                print(f"{what} {sortie}", flush=True)
    return 0


async def fly_grpc(api_port: int, grpc_port: int) -> int:
    import mavsdk_grpc  # type: ignore[import-untyped]  # (no py.typed; 3.x is covered by mypy's override)

    drone = mavsdk_grpc.System(port=grpc_port)
    await drone.connect(system_address=f"udpin://127.0.0.1:{api_port}")
    try:
        await asyncio.wait_for(_first(drone.core.connection_state(), lambda s: s.is_connected), WAIT_S)
        t = drone.telemetry
        streams = {"health": t.health, "position": t.position, "in_air": t.in_air, "armed": t.armed}
        return await _sorties(t, drone.action, streams)
    finally:
        drone._stop_mavsdk_server()


async def fly_native(api_port: int) -> int:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{api_port}")
        system = await mavsdk.first_autopilot(timeout_s=WAIT_S)
        if system is None:
            print("timeout 0 connect", flush=True)
            return 1
        t = TelemetryAsync(system)
        streams = {
            "health": t.subscribe_health,
            "position": t.subscribe_position,
            "in_air": t.subscribe_in_air,
            "armed": t.subscribe_armed,
        }
        return await _sorties(t, ActionAsync(system), streams)


if __name__ == "__main__":
    api, port = sys.argv[1], int(sys.argv[2])
    sys.exit(asyncio.run(fly_grpc(port, int(sys.argv[3])) if api == "grpc" else fly_native(port)))
