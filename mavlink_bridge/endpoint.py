"""What the services and the dialects see of the vehicle's ground-station endpoint (a protocol, no behaviour).

:class:`mavlink_bridge.gcs.GcsEndpoint` is the one implementation; the
services (:mod:`mavlink_bridge.services`) and the dialects depend on this
narrow view instead of on the endpoint itself, so that none of them imports
the module that imports them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from autopilot.vehicle import Vehicle
from dscquad.geo import GeoOrigin
from dscquad.vehicle_types import CommandResult
from mavlink_bridge import mavlink
from mavlink_bridge.gcs_link import EndpointStats

if TYPE_CHECKING:
    from mavlink_bridge.dialect import Dialect


class RcChannelsSource(Protocol):
    """What telemetry needs of the stick service (:class:`mavlink_bridge.services.sticks.StickService`): its
    RC_CHANNELS.  Declared here, so that this view does not import the service that imports it."""

    def rc_channels(self, time_boot_ms: int) -> mavlink.MAVLink_message:
        """RC_CHANNELS as the sticks stand (``time_boot_ms``: the vehicle's boot time, ms)."""
        ...


class Endpoint(Protocol):
    vehicle: Vehicle
    origin: GeoOrigin
    stats: EndpointStats
    dialect: Dialect
    metadata: dict[str, bytes]

    @property
    def sticks(self) -> RcChannelsSource:
        """The stick service (read-only here: any object with ``rc_channels`` will do)."""
        ...

    def broadcast(self, msg: mavlink.MAVLink_message) -> None:
        """Send on every link."""

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link (chunked when longer than 50 characters)."""

    def statustext_result(self, result: CommandResult) -> None:
        """The reason of a refused command, as a STATUSTEXT."""
