"""A hot replica of the primary base station's node, for a standby base station.

The standby (``fleet basestation --standby``) runs the same deterministic
:class:`fleet_basestation.node.BaseStation` as the primary and feeds it what the primary's
node was fed, in the same places:

- the robots' messages (poses, paths, RSS reports, obstacle reports), as they come;
- the primary's own decisions where they are not the robots' to make: a robot lost or
  back (its ``robot_lost`` / ``robot_rejoined`` event: the moment the primary's node saw
  the token go or come), the mission's start (``mission_start``: every robot joined);
- the clock: the replica takes its step (:meth:`BaseStation.next`: a replan, a refit,
  the next tick or the end) when the primary's step shows (its first plan, refit, plan
  or end event, or clock since the last tick), once its own tick is complete.

What the replica would publish is suppressed and matched against what the primary
published (the payloads without their ``term``): ``unconfirmed`` holds the replica's
outputs the primary has not (yet) sent, ``diverged`` counts the primary's messages the
replica did not produce (0 in a healthy mission: the reducer test). When the primary
goes, the standby publishes ``unconfirmed`` under its new term (the primary died
mid-step: some plans out, some not) and drives the clock on from the replica's state.

Single-router topologies keep this causal: every input the primary acted on reached
the standby before the primary's output did (the router forwards each sample to every
subscriber as it gets it, and each link is FIFO). A step whose tick is not complete yet
here waits, and so do the robots' messages that could depend on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fleet.fencing import term_of
from fleet.messages import encode, schema_for_kind
from fleet.names import mission_robot

from .node import BaseStation

__all__ = ["Replica"]

_STEP_EVENTS = ("plan", "replan", "mission_done")


def _bare(kind: str, obj: dict) -> bytes:
    """The payload of ``obj`` without its term: what the primary and the replica agree on."""
    return encode(schema_for_kind(kind), {k: v for k, v in obj.items() if k != "term"})


@dataclass
class Replica:
    """The standby's copy of the primary's node, and what it has matched so far."""

    node: BaseStation
    term: int = 1  # the highest term the primary published under
    started: bool = False  # mission_start seen
    late: bool = False  # joined after the mission started (a clock or plan before mission_start): it cannot take over
    ended: str | None = None  # "done" or "aborted": the primary ended the mission
    stepped: bool = False  # the replica took the step of the primary's tick under way
    step_due: bool = False  # the primary's step showed, the replica's tick is not complete yet
    held: list = field(default_factory=list)  # the primary's messages waiting for a due step
    early: list = field(default_factory=list)  # robot messages of a tick or plan the replica has not reached
    unconfirmed: list = field(default_factory=list)  # [(kind, robot, obj, bare payload)] not seen from the primary
    unmatched: list = field(default_factory=list)  # [(kind, bare payload)] the primary's, not produced here (yet)
    diverged: int = 0  # the primary's messages the replica did not produce by the primary's next tick
    divergence: list = field(default_factory=list)  # the first few, for the log
    last_primary_ns: int = 0  # receive time of the primary's last message

    # ------------------------------------------------------------------ robots
    def on_robot(self, kind: str, msg: dict) -> None:
        """A robot's decoded message (pose, path, rss, obstacle); outputs are matched later."""
        if self._is_early(kind, msg):
            self.early.append((kind, msg))  # the primary's step it answers has not shown here yet
            return
        self._feed(kind, msg)
        self._try_step()

    def _is_early(self, kind: str, msg: dict) -> bool:
        """A robot's message answering a tick or plan the replica has not reached: samples
        from different sources may come out of order (a pose before the tick it answers)."""
        node = self.node
        if kind in ("pose", "rss"):
            return int(msg["tick"]) > node.tick
        if kind == "path":
            return int(msg["seq"]) > node.seq
        if kind == "obstacle":
            return float(msg["sim_time"]) > max(node.tick, 0) * node.dt + 1e-9
        return False

    def ready(self) -> list:
        """(After a takeover) the robot messages held as early that no longer are, in order:
        the process acts on them as on any."""
        out = [(k, m) for k, m in self.early if not self._is_early(k, m)]
        self.early = [(k, m) for k, m in self.early if self._is_early(k, m)]
        return out

    def _release_early(self) -> None:
        early, self.early = self.early, []
        for kind, msg in early:
            self.on_robot(kind, msg)

    def _feed(self, kind: str, msg: dict) -> None:
        node = self.node
        if kind == "pose":
            self._expect(node.on_pose(msg))
        elif kind == "path":
            node.on_path(msg)
        elif kind == "obstacle":
            self._expect(node.on_obstacle(msg))
        elif kind == "rss":
            node.on_rss(msg)

    # ------------------------------------------------------------------ the primary
    def on_primary(self, kind: str, msg: dict, recv_ns: int = 0) -> None:
        """A message the primary published (its term already checked not stale)."""
        self.term = max(self.term, term_of(msg))
        self.last_primary_ns = max(self.last_primary_ns, recv_ns)
        if self.step_due:
            self.held.append((kind, msg))  # matched once the replica took the step too
            return
        self._on_primary(kind, msg)

    def _on_primary(self, kind: str, msg: dict) -> None:
        node = self.node
        if kind == "scenario":
            return
        if not self.started and (kind in ("clock", "plan", "refit") or (kind == "event" and msg["type"] not in ("mission_start", "robot_lost", "robot_rejoined"))):
            self.late = True  # what the primary's node was fed before is gone: a recorder only
            return
        if kind == "event":
            typ = msg["type"]
            i = None if msg.get("robot") is None else mission_robot(msg["robot"], node.n)
            if typ == "mission_start":
                self.started = True
                node.alive = set(range(node.n))  # the primary starts once every robot joined
                # ... and plans at once, then sends tick 0 (BaseStationProcess._drive)
                self._expect(node.plan_round("initial plan"))
                self._expect(node.next())
                self.stepped = True
                self._release_early()
            elif typ == "robot_lost" and i is not None:
                self._expect(node.on_gone(i))
            elif typ == "robot_rejoined" and i is not None:
                self._expect(node.on_alive(i))
            elif typ == "mission_aborted":
                self.ended = "aborted"
            elif typ in _STEP_EVENTS:
                self._step_shows()
        elif kind in ("plan", "refit", "clock"):
            self._step_shows()
        if self.step_due:
            self.held.append((kind, msg))  # the replica's tick is not complete yet
            return
        self._match(kind, msg)
        if kind == "clock":
            self.stepped = False  # the next step is the next tick's
            if msg.get("stop"):
                self.ended = self.ended or "done"

    def _step_shows(self) -> None:
        if not self.stepped and not self.step_due:
            self.step_due = True
            self._try_step()

    def _try_step(self) -> None:
        node = self.node
        if not self.step_due or not node.tick_complete():
            return
        self.step_due = False
        self.stepped = True
        self._expect(node.next())
        self._release_early()
        held, self.held = self.held, []
        for kind, msg in held:
            if self.step_due:  # (a step shown again among them waits once more)
                self.held.append((kind, msg))
            else:
                self._on_primary(kind, msg)

    # ------------------------------------------------------------------ matching
    def _expect(self, items) -> None:
        for kind, robot, obj in items:
            bare = _bare(kind, obj)
            if (kind, bare) in self.unmatched:  # the primary's came first (its input came late here)
                self.unmatched.remove((kind, bare))
            else:
                self.unconfirmed.append((kind, robot, obj, bare))

    def _match(self, kind: str, msg: dict) -> None:
        bare = _bare(kind, msg)
        for k, (kd, _, _, b) in enumerate(self.unconfirmed):
            if kd == kind and b == bare:
                del self.unconfirmed[k]
                break
        else:
            if kind == "event" and msg["type"] in ("mission_start", "mission_aborted", "takeover"):
                return  # the process's, not the node's
            self.unmatched.append((kind, bare))
        if kind == "clock" and self.unmatched:
            # Everything the primary sent before its tick the replica has produced by now
            # (it took the step once its own tick was complete): what is left is a divergence.
            self.diverged += len(self.unmatched)
            for k, b in self.unmatched[: max(0, 5 - len(self.divergence))]:
                self.divergence.append(f"{k}: {b[:200]!r}")
            self.unmatched = []

    def already_sent(self, kind: str, obj: dict) -> bool:
        """(After a takeover) whether the primary had sent this output already (its input
        came here late): then it must not go out twice. Consumes the match."""
        if not self.unmatched:
            return False
        key = (kind, _bare(kind, obj))
        if key in self.unmatched:
            self.unmatched.remove(key)
            return True
        return False

    def takeover_items(self) -> list:
        """What the primary did not get out: the replica's unconfirmed outputs, in order."""
        out = [(kind, robot, obj) for kind, robot, obj, _ in self.unconfirmed]
        self.unconfirmed = []
        return out
