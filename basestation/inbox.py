"""What comes in from the bus, to the part of the base-station process it is for: a token
(a robot's, the primary's, the standby's), a robot's message (to the node, or to the replica
while a standby follows), another base station's message (to the replica, or the fence)."""

from __future__ import annotations

import time

from fleet.errors import FleetError
from fleet.fencing import term_of
from fleet.messages import STANDBY, MessageError, decode, parse_key, schema_for_kind

from .fence import Fence
from .node import BaseStation, _index
from .outlet import Outlet
from .takeover import Follower

__all__ = ["Inbox"]


class Inbox:
    """Routes each item from the bus; what the node answers goes out through the outlet.

    State: ``last_progress``, the monotonic time of the last pose or path from a robot
    (what ``--stall-timeout`` counts from). The follower is None in a primary.
    """

    def __init__(self, node: BaseStation, outlet: Outlet, fence: Fence, follower: Follower | None):
        self.node = node
        self.outlet = outlet
        self.fence = fence
        self.follower = follower
        self.last_progress = 0.0  # [s]

    def _following(self) -> Follower | None:
        """The follower while the standby has not taken over (the primary's node decides, the
        replica follows); None in a primary and after a takeover."""
        sb = self.follower
        return sb if sb is not None and sb.following else None

    def handle(self, item) -> None:
        """One item from the bus: a token, a message from a robot, or another base station's."""
        if item.kind in ("alive", "gone"):
            self._on_liveliness(item)
        elif "/base/" in item.key:
            self._on_base(item)
        else:
            self._on_message(item)

    def _on_base(self, item) -> None:
        """Another base station's message: the primary's (a standby follows it), an old
        primary's (a lower term: ignored) or a new one's (a higher term: step down)."""
        try:
            _, kind, _ = parse_key(item.key)
            msg = decode(item.key, item.payload)
        except MessageError as e:
            self.node.invalid += 1
            self.outlet.log(3, f"dropped invalid base-station message: {e}")
            return
        t = term_of(msg)
        sb = self._following()
        if sb is not None:
            rep = sb.replica
            if t < rep.term:
                self.fence.count_stale(kind, t, rep.term, self.outlet.log)
                return
            self.outlet.record(item.key, schema_for_kind(kind), item.payload, item.recv_ns)
            sb.primary_seen = True
            rep.on_primary(kind, msg, item.recv_ns)
            return
        self.fence.on_active(kind, t, self.outlet.log)

    def _on_liveliness(self, item) -> None:
        node = self.node
        try:
            _, _, who = parse_key(item.key)
        except MessageError:
            return
        if who == STANDBY:
            self.fence.on_standby_token(item.kind == "alive")
            self.fence.check_cut_off(node, self._following() is not None)
            return
        sb = self._following()
        if who is None:
            if sb is not None and item.kind == "alive":
                sb.primary_seen = True
            if sb is not None and item.kind == "gone":
                sb.primary_went("the primary's token went")
            return
        i = _index(who, node.n)
        if i is None:
            return
        if sb is not None:
            # The primary's node decides when a robot is lost (its robot_lost event);
            # this process's own view counts from a takeover on.
            sb.on_robot_token(i, item.kind == "alive")
            return
        if item.kind == "gone" and self.fence.alone_without(node, i):
            self.fence.check_cut_off(node, False, last=i)
        items = node.on_alive(i) if item.kind == "alive" else node.on_gone(i)
        for _, _, ev in items:
            self.outlet.log(3 if item.kind == "gone" else 2, ev["detail"])
        self.outlet.publish(items)

    def _on_message(self, item) -> None:
        node = self.node
        try:
            _, kind, who = parse_key(item.key)
            schema = schema_for_kind(kind)
        except MessageError as e:
            node.invalid += 1
            self.outlet.log(3, f"dropped message: {e}")
            return
        self.outlet.record(item.key, schema, item.payload, item.recv_ns)
        try:
            msg = decode(item.key, item.payload)
        except MessageError as e:
            node.invalid += 1
            self.outlet.log(3, f"dropped invalid message: {e}")
            return
        sb = self._following()
        if sb is not None:
            try:
                sb.replica.on_robot(kind, msg)
            except (FleetError, ValueError) as e:
                node.invalid += 1
                self.outlet.log(3, f"dropped {kind} message it cannot act on: {e}")
            return
        self.act(kind, msg)

    def act(self, kind: str, msg: dict) -> None:
        """What the node does with a robot's decoded message; what it says goes out."""
        node = self.node
        try:
            if kind == "pose":
                self.outlet.publish(node.on_pose(msg))
                self.last_progress = time.monotonic()
            elif kind == "path":
                node.on_path(msg)
                self.last_progress = time.monotonic()
            elif kind == "obstacle":
                self.outlet.publish(node.on_obstacle(msg))
            elif kind == "rss":
                node.on_rss(msg)
        except (FleetError, ValueError) as e:
            node.invalid += 1
            self.outlet.log(3, f"dropped {kind} message it cannot act on: {e}")
