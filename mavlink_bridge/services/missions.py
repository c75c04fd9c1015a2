"""The mission protocol: upload, download, clear, set current (items are coded by :mod:`..mission_codec`).

Upload:   GCS MISSION_COUNT -> we MISSION_REQUEST_INT(0) -> GCS MISSION_ITEM_INT(0) -> ...
          -> we MISSION_ACK(ACCEPTED), or MISSION_ACK(error) for the first bad item.
Download: GCS MISSION_REQUEST_LIST -> we MISSION_COUNT -> GCS MISSION_REQUEST_INT(i)
          -> we MISSION_ITEM_INT(i) ... -> GCS MISSION_ACK.
Clear:    GCS MISSION_CLEAR_ALL -> we MISSION_ACK(ACCEPTED).

As PX4 does (``mavlink_mission.cpp``, notes/px4-gcs.md section 10):

* the request for the expected item is sent again every :data:`RETRY_S`
  (250 ms) until it comes; an item with another seq is ignored (never
  answered at once: a station echoing stale items cannot drive a ping-pong);
* :data:`PROTOCOL_TIMEOUT_S` (5 s) without the expected item ends the upload:
  MISSION_ACK OPERATION_CANCELLED and "Mission upload timed out" (PX4 counts
  any message from the partner as progress, so a station stuck on a stale
  item would hold it for ever; here only the expected item counts);
* one upload at a time: a MISSION_COUNT from another station during an
  upload gets MISSION_ACK ERROR (to that station; PX4 sends it to the
  partner); from the partner before its first item it is a repeat (the
  request was lost: asked again), after it MISSION_ACK ERROR, and the upload
  goes on;
* the last item sent again after the upload ended (its final MISSION_ACK was
  lost) gets MISSION_ACK ACCEPTED again; an earlier item of that upload is a
  late copy and ignored; any other item outside an upload gets ERROR.

Legacy MISSION_ITEM / MISSION_REQUEST (float coordinates) are answered in kind;
a non-finite coordinate is refused with an error ACK like any bad item.
The mission types FENCE and RALLY go through the same upload, download and
clear (``mission_type`` in every message, as PX4): their items are decoded by
:mod:`mavlink_bridge.fence_codec` into the vehicle's geofence and rally points
(docs/geofence.md), and a download returns them as uploaded.  An unknown
mission type is unsupported.

Items become :mod:`dscquad.mission_items` dataclasses; the uploaded MISSION_ITEM_INT
fields are kept as sent so that a download returns exactly what was uploaded.

Dialects (:mod:`mavlink_bridge.dialect`): ArduPilot's missions keep home at
seq 0 (every download starts with it, even of an empty mission; an uploaded
seq 0 is replaced by home) and the vehicle's items follow from seq 1; uploads
are requested with MISSION_REQUEST, which is all DroneKit answers.  There an
item with ``current = 2`` is no upload but a guided goto (DroneKit's
``simple_goto``), ``current = 3`` an altitude change, answered by MISSION_ACK.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from dscquad.mission_items import (
    Mission,
    Waypoint,
)
from mavlink_bridge import mavlink
from mavlink_bridge.fence_codec import MAX_FENCE_ITEMS, MAX_RALLY_ITEMS, check_fence_item, decode_fence, decode_rally
from mavlink_bridge.mission_codec import (
    LOCAL,
    ItemError,
    RawItem,
    decode,
    encode,
    home_item,
    position,
    raw_from_message,
)

if TYPE_CHECKING:
    from mavlink_bridge.endpoint import Endpoint
    from mavlink_bridge.gcs_link import Link, Peer

M = mavlink
MAX_ITEMS = 1000
#: Re-request the expected item after this long without it (PX4 MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT).
RETRY_S = 0.25
#: Cancel an upload after this long without the expected item (PX4 MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT).
PROTOCOL_TIMEOUT_S = 5.0
KNOWN_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY, M.MAV_MISSION_TYPE_ALL)
FENCE, RALLY = M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
MAX_BY_TYPE = {M.MAV_MISSION_TYPE_MISSION: MAX_ITEMS, FENCE: MAX_FENCE_ITEMS, RALLY: MAX_RALLY_ITEMS}


@dataclass
class _Upload:
    peer: Peer
    link: Link
    count: int
    items: list[RawItem] = field(default_factory=list)
    asked_at_s: float = 0.0
    progress_at_s: float = 0.0
    mission_type: int = M.MAV_MISSION_TYPE_MISSION


class MissionService:
    def __init__(self, ep: Endpoint) -> None:
        self.ep = ep
        self.raw: list[RawItem] = []
        self._mission_id = id(ep.vehicle.mission)
        self._upload: _Upload | None = None
        self._accepted_type = M.MAV_MISSION_TYPE_MISSION
        self.stored: dict[int, list[RawItem]] = {FENCE: [], RALLY: []}
        """The fence and rally items as uploaded (what a download returns)."""
        self._accepted: tuple[tuple[tuple[str, int], int, int], int] | None = None  # (partner key, count) of the last

    # -- store -------------------------------------------------------------------
    def _items(self) -> list[RawItem]:
        v = self.ep.vehicle
        if id(v.mission) != self._mission_id:
            # The mission was set by other means than an upload: describe it ourselves.
            self.raw = [encode(i, item, self.ep.origin, v.home) for i, item in enumerate(v.mission.items)]
            self._mission_id = id(v.mission)
        return self.raw

    # -- messages ----------------------------------------------------------------
    def handle(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        t = msg.get_type()
        mission_type = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        off = self.ep.dialect.mission_seq_offset
        if t == "MISSION_COUNT":
            self._on_count(link, peer, msg.count, mission_type, now_s)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM") and msg.current in (2, 3) and self.ep.dialect.guided_items:
            self._guided(link, peer, msg)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(link, peer, msg, now_s)
        elif t == "MISSION_REQUEST_LIST":
            self._on_request_list(link, peer, mission_type)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_request(link, peer, msg.seq, mission_type, t == "MISSION_REQUEST")
        elif t == "MISSION_CLEAR_ALL":
            self._on_clear_all(link, peer, mission_type)
        elif t == "MISSION_SET_CURRENT":
            result = self.ep.vehicle.set_mission_current(max(msg.seq - off, 0))
            if not result.ok:
                self.ep.statustext_result(result)
        elif t == "MISSION_ACK":
            pass  # the end of a download; nothing to do

    def _on_request_list(self, link: Link, peer: Peer, mission_type: int) -> None:
        """A download starts: MISSION_COUNT of the list asked for (ArduPilot's count includes its home item)."""
        off = self.ep.dialect.mission_seq_offset
        n = len(self._items()) + off if mission_type == M.MAV_MISSION_TYPE_MISSION else 0
        n = len(self.stored[mission_type]) if mission_type in self.stored else n
        link.send(M.MAVLink_mission_count_message(peer.sysid, peer.compid, n, mission_type), peer)

    def _on_clear_all(self, link: Link, peer: Peer, mission_type: int) -> None:
        """MISSION_CLEAR_ALL of one list type (or all of them)."""
        if mission_type not in KNOWN_TYPES:
            self._ack(link, peer, M.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL):
            self.ep.vehicle.clear_mission()
            self.raw = []
            self._mission_id = id(self.ep.vehicle.mission)
        for kind in self.stored:
            if mission_type in (kind, M.MAV_MISSION_TYPE_ALL):
                self._store(kind, [])
        self._ack(link, peer, M.MAV_MISSION_ACCEPTED, mission_type)

    def _ack(self, link: Link, peer: Peer, result: int, mission_type: int = M.MAV_MISSION_TYPE_MISSION) -> None:
        link.send(M.MAVLink_mission_ack_message(peer.sysid, peer.compid, result, mission_type), peer)

    def _on_count(self, link: Link, peer: Peer, count: int, mission_type: int, now_s: float) -> None:
        up = self._upload
        if up is not None:
            if peer.key == up.peer.key and not up.items:
                # The partner again, before its first item: our request was lost (or it changed its mind).
                if mission_type == up.mission_type:
                    up.count = count
                    self._request(up, now_s)
                    return
                self._upload = None  # another list type: start over with that one
            else:
                self.ep.statustext(M.MAV_SEVERITY_WARNING, "Mission upload refused: another upload is in progress")
                self._ack(link, peer, M.MAV_MISSION_ERROR, mission_type)
                return
        if mission_type in self.stored:
            if count > MAX_BY_TYPE[mission_type]:
                self._ack(link, peer, M.MAV_MISSION_NO_SPACE, mission_type)
            elif count == 0:
                self._store(mission_type, [])
                self._ack(link, peer, M.MAV_MISSION_ACCEPTED, mission_type)
            else:
                self._upload = _Upload(peer, link, count, asked_at_s=now_s, progress_at_s=now_s,
                                       mission_type=mission_type)  # fmt: skip
                self._request(self._upload, now_s)
            return
        if mission_type != M.MAV_MISSION_TYPE_MISSION:
            self._ack(link, peer, M.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if count > MAX_ITEMS:
            self._ack(link, peer, M.MAV_MISSION_NO_SPACE)
            return
        self._accepted = None
        if count <= self.ep.dialect.mission_seq_offset:  # nothing (or only ArduPilot's home): a clear
            self.ep.vehicle.clear_mission()
            self.raw = []
            self._mission_id = id(self.ep.vehicle.mission)
            self._ack(link, peer, M.MAV_MISSION_ACCEPTED)
            return
        self._upload = _Upload(peer, link, count, asked_at_s=now_s, progress_at_s=now_s)
        self._request(self._upload, now_s)

    def _request(self, up: _Upload, now_s: float) -> None:
        up.asked_at_s = now_s
        seq = len(up.items)
        kind = up.mission_type
        if self.ep.dialect.legacy_mission_requests:
            up.link.send(M.MAVLink_mission_request_message(up.peer.sysid, up.peer.compid, seq, kind), up.peer)
        else:
            up.link.send(M.MAVLink_mission_request_int_message(up.peer.sysid, up.peer.compid, seq, kind), up.peer)

    def _on_item(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        up = self._upload
        if up is None:
            self._on_item_outside_upload(link, peer, msg.seq)
            return
        kind = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        if up.peer.key != peer.key or msg.seq != len(up.items) or kind != up.mission_type:
            return  # another station's, or not the item we asked for: the retry timer asks again
        try:
            raw = raw_from_message(msg)
            if kind == FENCE:
                check_fence_item(raw)
            elif kind == RALLY:
                decode_rally([raw], self.ep.origin, self.ep.vehicle.home)
            elif msg.seq >= self.ep.dialect.mission_seq_offset:  # ArduPilot's seq 0 is home: replaced, not flown
                decode(raw, self.ep.origin, self.ep.vehicle.home)
        except ItemError as exc:
            self._reject(up, msg.seq, exc)
            return
        up.items.append(raw)
        up.progress_at_s = now_s
        if len(up.items) < up.count:
            self._request(up, now_s)
            return
        self._upload = None
        if kind in self.stored:
            self._finish_stored(up)
            return
        v = self.ep.vehicle
        flown = up.items[self.ep.dialect.mission_seq_offset :]
        items = tuple(decode(r, self.ep.origin, v.home) for r in flown)
        start = next((i for i, r in enumerate(flown) if r.current), 0)
        v.set_mission(Mission(items, start))
        self.raw = [r._replace(seq=i) for i, r in enumerate(flown)]
        self._mission_id = id(v.mission)
        self._accepted, self._accepted_type = (peer.key, up.count), M.MAV_MISSION_TYPE_MISSION
        self._ack(link, peer, M.MAV_MISSION_ACCEPTED)
        self.ep.statustext(6, f"Mission of {len(items)} items accepted")

    def _reject(self, up: _Upload, seq: int, exc: ItemError) -> None:
        self._upload = None
        what = {FENCE: "Geofence", RALLY: "Rally points"}.get(up.mission_type, "Mission")
        self.ep.statustext(4, f"{what} rejected: item {seq}: {exc}")
        self._ack(up.link, up.peer, exc.result, up.mission_type)

    def _finish_stored(self, up: _Upload) -> None:
        """A whole fence or rally list arrived: decode it as a whole, then hand it to the vehicle."""
        v = self.ep.vehicle
        items = [r._replace(seq=i) for i, r in enumerate(up.items)]
        try:
            if up.mission_type == FENCE:
                fence = decode_fence(items, self.ep.origin)
            else:
                rally = decode_rally(items, self.ep.origin, v.home)
        except ItemError as exc:
            self._reject(up, len(items) - 1, exc)
            return
        self._store(up.mission_type, items)
        if up.mission_type == FENCE:
            self.ep.statustext(6, f"Geofence of {len(fence)} zones accepted")
        else:
            self.ep.statustext(6, f"{len(rally)} rally points accepted")
        self._accepted, self._accepted_type = (up.peer.key, up.count), up.mission_type
        self._ack(up.link, up.peer, M.MAV_MISSION_ACCEPTED, up.mission_type)

    def _store(self, mission_type: int, items: list[RawItem]) -> None:
        v = self.ep.vehicle
        self.stored[mission_type] = items
        if mission_type == FENCE:
            v.set_geofence(decode_fence(items, self.ep.origin))
        else:
            v.set_rally_points(decode_rally(items, self.ep.origin, v.home))

    def _on_item_outside_upload(self, link: Link, peer: Peer, seq: int) -> None:
        last = self._accepted
        if last is not None and last[0] == peer.key:
            if seq == last[1] - 1:
                self._ack(link, peer, M.MAV_MISSION_ACCEPTED, self._accepted_type)  # the final ACK was lost: again
            return  # an earlier item of the upload just accepted: a late copy
        self._ack(link, peer, M.MAV_MISSION_ERROR)  # no upload in progress

    def _on_request(self, link: Link, peer: Peer, seq: int, mission_type: int, legacy: bool) -> None:
        items = self._items() if mission_type == M.MAV_MISSION_TYPE_MISSION else self.stored.get(mission_type, [])
        off = self.ep.dialect.mission_seq_offset if mission_type == M.MAV_MISSION_TYPE_MISSION else 0
        if off and seq == 0:
            r = home_item(self.ep.origin, self.ep.vehicle.home)
        elif not 0 <= seq - off < len(items):
            self._ack(link, peer, M.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        else:
            r = items[seq - off]
        cur = 1 if seq == self.ep.vehicle.mission_current + off and mission_type == M.MAV_MISSION_TYPE_MISSION else 0
        if legacy:
            if r.frame in LOCAL:
                x, y = r.x * 1e-4, r.y * 1e-4
            else:
                x, y = r.x * 1e-7, r.y * 1e-7
            msg: mavlink.MAVLink_message = M.MAVLink_mission_item_message(
                peer.sysid, peer.compid, seq, r.frame, r.command, cur, r.autocontinue,
                r.param1, r.param2, r.param3, r.param4, x, y, r.z, mission_type,
            )  # fmt: skip
        else:
            msg = M.MAVLink_mission_item_int_message(
                peer.sysid, peer.compid, seq, r.frame, r.command, cur, r.autocontinue,
                r.param1, r.param2, r.param3, r.param4, r.x, r.y, r.z, mission_type,
            )  # fmt: skip
        link.send(msg, peer)

    def _guided(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message) -> None:
        """ArduPilot's guided goto (current = 2) or altitude change (current = 3), in GUIDED only."""
        v = self.ep.vehicle
        result = M.MAV_MISSION_ERROR
        if self.ep.dialect.guided(v) and v.armed and not v.landed:
            try:
                raw = raw_from_message(msg)
                if msg.current == 2:
                    item = decode(raw, self.ep.origin, v.home)
                    if isinstance(item, Waypoint) and v.reposition(item.north_m, item.east_m, item.down_m).ok:
                        result = M.MAV_MISSION_ACCEPTED
                else:  # only the altitude, in the item's frame
                    _, _, d = position(raw.frame, 0, 0, raw.z, self.ep.origin, v.home, optional=True)
                    s = v.last_state
                    if s is not None and d == d and v.reposition(s.north_m, s.east_m, d).ok:
                        result = M.MAV_MISSION_ACCEPTED
            except ItemError as exc:
                result = exc.result
        if result != M.MAV_MISSION_ACCEPTED:
            self.ep.statustext(4, "Guided goto refused: not flying in GUIDED" if result == M.MAV_MISSION_ERROR else
                               "Guided goto refused: bad item")  # fmt: skip
        link.send(M.MAVLink_mission_ack_message(peer.sysid, peer.compid, result, M.MAV_MISSION_TYPE_MISSION), peer)

    # -- timeouts ----------------------------------------------------------------
    def tick(self, now_s: float) -> None:
        up = self._upload
        if up is None:
            return
        if now_s - up.progress_at_s >= PROTOCOL_TIMEOUT_S:
            self._upload = None
            self._ack(up.link, up.peer, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            self.ep.statustext(4, "Mission upload timed out")
        elif now_s - up.asked_at_s >= RETRY_S:
            self._request(up, now_s)
