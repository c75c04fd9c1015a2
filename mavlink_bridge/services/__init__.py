"""The MAVLink microservices :class:`mavlink_bridge.gcs.GcsEndpoint` serves.

One module each: ``telemetry`` (the streams and their intervals), ``commands``
(COMMAND_LONG / COMMAND_INT), ``params`` (the parameter protocol),
``missions`` (the mission protocol and item codec) and ``offboard``
(SET_POSITION_TARGET_*).  Each works on the endpoint it is given; none owns a
socket or reads a clock.
"""
