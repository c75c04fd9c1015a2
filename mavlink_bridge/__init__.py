"""The one place that knows MAVLink.

Importing this package selects the MAVLink 2 dialect for pymavlink: pymavlink
loads MAVLink 1 unless ``MAVLINK20=1`` is set before its first import, and
without it extension fields (``MISSION_CURRENT.total``,
``MISSION_COUNT.mission_type``...) are missing.  Every other module imports
pymavlink only through here (``from mavlink_bridge import mavlink``).
"""

from __future__ import annotations

import os
import sys

if "pymavlink.dialects.v20.common" not in sys.modules and "pymavlink.mavutil" in sys.modules:
    if os.environ.get("MAVLINK20") != "1":  # pragma: no cover - import-order guard
        raise ImportError(
            "pymavlink was imported before mavlink_bridge without MAVLINK20=1; import mavlink_bridge first"
        )
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

__all__ = ["mavlink", "mavutil"]
