"""What a base-station process says: each message it publishes goes on the Zenoh bus and
into the log under its term; its own lines go to the log's /log topic (foxglove.Log); an
active base station serves the scenario and holds its token."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

from fleet.messages import encode, key_for, schema_for_kind
from fleet.recording import Recorder
from fleet.transport import Bus

from .fence import Fence
from .node import BaseStation

__all__ = ["DIE_ENV", "Outlet", "die_hook_from_env"]

DIE_ENV = "FLEET_TEST_DIE"  # test hook: "tick=T,after=J" or "seq=S,after=J" (Outlet._maybe_die)


def die_hook_from_env(standby: bool) -> dict | None:
    """$FLEET_TEST_DIE parsed (a test hook, see :meth:`Outlet._maybe_die`; never set outside
    tests); a standby ignores it."""
    hook = os.environ.get(DIE_ENV, "") if not standby else ""
    return {k: int(v) for k, v in (kv.split("=") for kv in hook.split(","))} if hook else None


class Outlet:
    """The process's output side, once the log and the bus are open.

    State: the mission, the node (its scenario message; its tick, for the test hook), the
    bus, the recorder and ``rec`` (the recorder teed to the live views: what every message
    goes to), the fence (whose term every message carries), the test hook, and
    ``sent_already`` (after a takeover, the replica's check that the primary sent an output
    before it went: it must not go out twice).
    """

    def __init__(self, mission: str, node: BaseStation, bus: Bus, recorder: Recorder, rec, log_path: Path, fence: Fence, die_hook: dict | None):
        self.mission = mission
        self.node = node
        self.bus = bus
        self.recorder = recorder
        self.rec = rec
        self.log_path = log_path
        self.fence = fence
        self.die_hook = die_hook
        self.sent_already: Callable[[str, dict], bool] | None = None

    def publish(self, items) -> None:
        """Put each (kind, robot, message) on the bus and into the log."""
        for kind, robot, obj in items:
            if self.die_hook is not None:
                self._maybe_die(kind, obj)
            if self.sent_already is not None and self.sent_already(kind, obj):
                continue
            key = key_for(self.mission, kind, robot)
            data = encode(schema_for_kind(kind), {**obj, "term": self.fence.term})
            self.bus.put(key, data)
            self.rec.write(key, schema_for_kind(kind), data, time.time_ns())

    def record(self, key: str, schema: str, payload: bytes, log_ns: int) -> None:
        """A message received (a robot's, the primary's) into the log as it came."""
        self.rec.write(key, schema, payload, log_ns)

    def log(self, level: int, text: str) -> None:
        """A line of the base station's own on the log's /log topic (foxglove.Log)."""
        now = time.time_ns()
        obj = {"timestamp": {"sec": now // 10**9, "nsec": now % 10**9}, "level": level, "message": text[:4000], "name": "basestation", "file": "basestation/outlet.py", "line": 0}
        self.rec.write("/log", "foxglove.Log", encode("foxglove.Log", obj), now)

    def scenario(self) -> bytes:
        """The scenario message under the current term (a standby's: of term 1, the bytes the primary's is)."""
        return encode("fleet.Scenario", {**self.node.scenario_msg(), "term": self.fence.term})

    def serve(self) -> None:
        """What an active base station offers: the scenario to late joiners, its token."""
        scen = self.scenario()
        self.bus.queryable(key_for(self.mission, "scenario"), lambda: scen)
        self.bus.token(key_for(self.mission, "alive"))

    def recording_failed(self) -> str:
        return (f"recording to {self.log_path} failed ({self.recorder.failure}); what it holds up to then is readable "
                f"(fleet recover {self.log_path} -o FIXED.mcap)")

    def _maybe_die(self, kind: str, obj: dict) -> None:
        """Test hook ($FLEET_TEST_DIE, harness/failover.py): SIGKILL itself in the middle of
        a step, ``tick=T,after=J`` (J messages out once the clock is at T) or ``seq=S,after=J``
        (J messages out once plan S is being sent): a primary dying mid-tick or mid-plan-round."""
        hook = self.die_hook
        assert hook is not None
        if "seq" in hook and kind == "plan" and int(obj["seq"]) >= hook["seq"]:
            hook["armed"] = True
        if "tick" in hook and self.node.tick >= hook["tick"]:
            hook["armed"] = True
        if hook.get("armed"):
            if hook["after"] <= 0:
                os.kill(os.getpid(), signal.SIGKILL)
            hook["after"] -= 1
