"""Fault injection on a multi-host mission: the harness behind tests/test_netns.py and
``bench/faults.py``.

Topology (``harness/netlab.py``): a Zenoh router (``fleet router``, the stand-in for
zenohd) in its own network namespace; the base station and every robot each in a
namespace of its own, linked to the router by a veth pair and connected to it in
client mode; an observer session in the test's own namespace, also a client of the
router, that sees every message of the mission on the wire.

One run = one mission with one fault at a random time of the mission (seeded):

- ``kill``: ``kill -9`` of a robot;            ``stop``: SIGSTOP of a robot (never resumed);
- ``cut``: the robot's link goes down for good; ``cut-restore``: down, then up again
  once the base station has declared the robot lost (the robot rejoins);
- ``kill-restart``: ``kill -9`` of a robot, then, once it is declared lost, a new
  process for the same robot (it rejoins where the base station last saw it);
- ``base-kill``: ``kill -9`` of the base station (the recording process).

Issue 11's cases, each with the planner of the seed (``ALGORITHMS[seed % 4]``), so the
replan after the loss must use the robots left whatever the planner:

- ``kill-early``: ``kill -9`` of a robot before the first visit (2 robots for 3 goals);
- ``kill-two``: ``kill -9`` of two robots at once (a 5-goal office, 3 robots left);
- ``cut-early``: a robot's link cut for good before the first visit;
- ``shadow-cut``: a robot recovers (``--recover back``): a scripted obstacle, never
  sensed, shadows it out of coverage on its way (:data:`SHADOW`); when its poses say
  it drives back, its link goes down as its radio would, and comes back up when it
  says it is back at its last connected point. What is measured: from the cut to
  "back" (the lease, then the drive back at the mission's pace) and to its rejoin.

What a run measures: the detection time (robot faults: the ``robot_lost`` event's log
time minus the fault's wall time; base kill: the robots' own "base station lost" lines),
the rejoin time, whether the mission completed (every goal visited that the replan did
not declare unservable), and the messages lost from the log: messages the observer saw
on the network that the log lacks (for a base kill, those seen more than 1 s before it).
"""

from __future__ import annotations

import collections
import contextlib
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fleet.generate import random_office
from fleet.messages import decode
from fleet.planning import PAPER_ALGORITHMS as ALGORITHMS  # the rotation of issue 11's cases: the paper's four
from fleet.recording import read_log
from fleet.scenario import Scenario, scenario_from_dict, scenario_to_dict
from fleet_basestation.launch import die_with_parent
from fleet_robot_agent.run import WALL_ENV

from .netlab import Star
from .procs import Watch, processes_named, reap, wait_listening, wait_scenario

__all__ = ["FAULTS", "FaultRun", "run_fault", "table"]

FAULTS = ("kill", "stop", "cut", "cut-restore", "kill-restart", "base-kill", "kill-early", "kill-two", "cut-early", "shadow-cut")
ROTATE = ("kill-early", "kill-two", "cut-early", "shadow-cut")  # the planner of the seed
PORT = 7447
LEASE_S = 2.0  # the lease every process runs with (transport default, fleet router default)
SCENARIO = (3, 4)  # a small office (goals, seed): 3 robots, ~110 s of mission, first visit at t > 22 s
SCENARIO_TWO = (5, 0)  # 5 robots, first visit at t = 10.6 s
# One robot, one goal 35 m from the base station in line of sight (LoS range ~58 m); at
# t = 12 s a concrete wall appears 3.4 m off the robot's path (never sensed: 3 m range)
# and shadows the goal: behind one wall the range is ~27 m, so the robot is out of
# coverage from x = 28 m on, the last 8 m of its way (fleet.signal.linked on the grid
# with the wall; at 28 m, the old goal, it was only just out under the exact geometry).
SHADOW = {"version": 1, "name": "shadow", "map": {"width": 40.0, "height": 11.0, "resolution": 0.25, "walls": []},
          "base_station": [2.0, 9.0], "goals": [[36.0, 1.0]], "robots": [[4.0, 1.0]],
          "events": [{"time": 12.0, "type": "obstacle", "walls": [[[14.0, 3.8], [14.0, 10.5]]]}]}
PY = sys.executable
PACE = 10.0  # simulated s per wall s: the mission lasts long enough for a cut link to come back


@dataclass
class FaultRun:
    fault: str
    seed: int
    victim: str
    t_fault_sim: float  # [s] mission time at which the fault was injected
    completed: bool = False  # mission_done and every servable goal visited
    outcome: str = ""
    detect_s: float | None = None
    rejoin_s: float | None = None  # restore (or restart) -> robot_rejoined
    algorithm: str = "dpa-fmm"
    back_s: float | None = None  # shadow-cut: cut -> the robot says it is back at its last connected point
    drive_s: float | None = None  # shadow-cut: the drive back's sim duration / the pace (wall s)
    recoveries: int = 0  # "recovery" events in the log
    unserved: list = field(default_factory=list)  # goals the mission_done event names unvisited
    observed: int = 0  # messages the observer saw that the log must hold
    lost: int = 0  # of those, missing from the log
    base_code: int | None = None
    robot_codes: dict = field(default_factory=dict)
    left_behind: list = field(default_factory=list)
    wall_s: float = 0.0
    events: list = field(default_factory=list)  # (log_time_ns, type, robot, detail)
    log_complete: bool = False


def _recovering(obs: Watch, robot: str) -> bool:
    """Whether the observer has seen a pose of ``robot`` that says it drives back."""
    return any(k.endswith(f"/robot/{robot}/pose") and decode(k, p)["state"] == "recovering" for _, k, p in obs.seen[-400:])


def _spawn(args, out: Path) -> subprocess.Popen:
    f = open(out, "w")
    try:
        # the robots' lines about the link end with their wall time, which detect_s and back_s are measured from
        return subprocess.Popen(args, stdout=f, stderr=subprocess.STDOUT, preexec_fn=die_with_parent, env={**os.environ, WALL_ENV: "1"})
    finally:
        f.close()


@dataclass
class _Mission:
    """The processes of one fault run, on its star network, and the observer."""

    net: Star
    workdir: Path
    mission: str
    base_timeout: float
    base: subprocess.Popen | None = None
    obs: Watch | None = None
    procs: list = field(default_factory=list)
    agents: dict = field(default_factory=dict)

    def start_robot(self, r: str, out: str) -> None:
        self.agents[r] = _spawn(
            self.net.exec_args(r) + [PY, "-m", "fleet_robot_agent", "--id", r, "--mode", "client", "--connect", f"tcp/{self.net.router_ip(r)}:{PORT}",
                                     "--mission", self.mission, "--base-timeout", str(self.base_timeout)],
            self.workdir / out,
        )
        self.procs.append(self.agents[r])


# ---------------------------------------------------------------- the fault kinds


def _kill(m: _Mission, victims: list[str]) -> None:
    for v in victims:
        m.agents[v].kill()


def _stop(m: _Mission, victims: list[str]) -> None:
    os.kill(m.agents[victims[0]].pid, signal.SIGSTOP)


def _cut(m: _Mission, victims: list[str]) -> None:
    m.net.cut(victims[0])


def _kill_base(m: _Mission, victims: list[str]) -> None:
    m.base.kill()


def _restore_when_back(m: _Mission, victim: str) -> int:
    """shadow-cut: its radio is back once it is back where it was connected."""
    said = m.workdir / f"{victim}.txt"
    m.obs.wait_for(lambda: "back at its last connected point" in said.read_text(), 30, [m.base], f"{victim} back")
    t_restore = time.time_ns()
    m.net.restore(victim)
    return t_restore


def _once_lost(m: _Mission, victim: str) -> int:
    """Wait until the base station declares ``victim`` lost, then a second more of mission."""
    others = [p for r, p in m.agents.items() if r != victim] + [m.base]
    m.obs.wait_for(lambda: victim in m.obs.lost_robots, 15, others, f"{victim} declared lost")
    t_end = time.monotonic() + 1.0  # the mission goes on without it for a second
    while time.monotonic() < t_end:
        m.obs.pump(0.05)
    return time.time_ns()


def _restore_once_lost(m: _Mission, victim: str) -> int:
    t_restore = _once_lost(m, victim)
    m.net.restore(victim)
    return t_restore


def _restart_once_lost(m: _Mission, victim: str) -> int:
    t_restore = _once_lost(m, victim)
    m.start_robot(victim, f"{victim}-restarted.txt")  # a new process, same robot
    return t_restore


def _one(rng: random.Random, robots: list[str]) -> str:
    return rng.choice(robots)


@dataclass(frozen=True)
class _Kind:
    """One fault kind: what is done to whom, when, and what follows it."""

    inject: Callable[[_Mission, list[str]], None]
    window: tuple[float, float] = (1.0, 40.0)  # [s] of mission time the fault is drawn from
    # A robot whose link is cut for good gives up after base_timeout; one that will be
    # restored must hold on longer than detection + restore + reconnection.
    base_timeout: float = 60.0
    victim: Callable[[random.Random, list[str]], str] = _one
    then: Callable[[_Mission, str], int] | None = None  # after the fault: the restore's wall time [ns]


# Robot faults early enough that goals are left to replan; the base station late enough
# that over a second of mission is on the wire before it dies; issue 11's before the first visit.
_KINDS = {
    "kill": _Kind(_kill),
    "stop": _Kind(_stop),
    "cut": _Kind(_cut, base_timeout=4.0),
    "cut-restore": _Kind(_cut, then=_restore_once_lost),
    "kill-restart": _Kind(_kill, then=_restart_once_lost),
    "base-kill": _Kind(_kill_base, window=(15.0, 60.0), base_timeout=4.0, victim=lambda rng, robots: "base"),
    "kill-early": _Kind(_kill, window=(1.0, 5.0)),
    "kill-two": _Kind(_kill, window=(1.0, 8.0), victim=lambda rng, robots: ",".join(sorted(rng.sample(robots, 2)))),
    "cut-early": _Kind(_cut, window=(1.0, 5.0), base_timeout=4.0),
    "shadow-cut": _Kind(_cut, base_timeout=10.0, victim=lambda rng, robots: "r0", then=_restore_when_back),
}
assert tuple(_KINDS) == FAULTS


def _scenario(fault: str) -> Scenario:
    if fault == "shadow-cut":
        return scenario_from_dict(dict(SHADOW, robots=[[4.0, 1.0], [3.0, 1.0]]))  # r1 is left to try again
    # Fault timings were laid out on the tree layout's offices (see test_runtime.FAULT_LAYOUT).
    return random_office(*(SCENARIO_TWO if fault == "kill-two" else SCENARIO), layout="tree")


# ---------------------------------------------------------------- one run


def run_fault(fault: str, seed: int, workdir: Path, timeout: float = 150.0) -> FaultRun:
    """One mission with one ``fault`` (see the module's docstring), everything cleaned up."""
    if fault not in FAULTS:
        raise ValueError(f"fault {fault!r}: not one of {FAULTS}")
    kind = _KINDS[fault]
    rng = random.Random(f"{fault}-{seed}")
    scn = _scenario(fault)
    robots = [f"r{i}" for i in range(len(scn.robots))]
    victim = kind.victim(rng, robots)
    run = FaultRun(fault, seed, victim, round(rng.uniform(*kind.window) * 2) / 2, algorithm=ALGORITHMS[seed % len(ALGORITHMS)] if fault in ROTATE else "dpa-fmm")
    workdir.mkdir(parents=True, exist_ok=True)
    scn_path = workdir / "scenario.yaml"
    scn_path.write_text(yaml.safe_dump(scenario_to_dict(scn)))
    mission = f"fault-{fault}-{seed}-{uuid.uuid4().hex[:6]}"
    log = workdir / f"{mission}.mcap"
    t_wall = time.monotonic()
    with contextlib.ExitStack() as stack:
        m = _start(stack, Star(["base", *robots, "obs"], root_hosts=("obs",)), run, scn_path, log, mission, kind.base_timeout, timeout, workdir)
        for r in robots:
            m.start_robot(r, f"{r}.txt")
        _wait_for_the_fault(m, run)
        t_fault = time.time_ns()
        kind.inject(m, run.victim.split(","))
        t_restore = kind.then(m, run.victim) if kind.then is not None else None
        seen = _wait_for_the_end(m, run, timeout)
    run.left_behind = processes_named(mission)
    run.wall_s = time.monotonic() - t_wall
    ev = _read_the_log(run, read_log(log), seen, {r: (workdir / f"{r}.txt") for r in robots}, t_fault, t_restore, workdir)
    _outcome(run, ev, len(scn.goals))
    return run


def _start(stack: contextlib.ExitStack, star: Star, run: FaultRun, scn_path: Path, log: Path, mission: str, base_timeout: float, timeout: float, workdir: Path) -> _Mission:
    """The router, the base station and the observer, up and seeing the mission's scenario."""
    net = stack.enter_context(star)
    m = _Mission(net, workdir, mission, base_timeout)
    listen = [a for h in net.hosts for a in ("--listen", f"tcp/{net.router_ip(h)}:{PORT}")]
    router = _spawn(net.exec_args("router") + [PY, "-m", "fleet", "router", *listen], workdir / "router.txt")
    m.procs.append(router)
    stack.callback(reap, m.procs)
    wait_listening(PORT, router, 30, host=net.router_ip("obs"))
    m.base = _spawn(
        net.exec_args("base") + [PY, "-m", "fleet_basestation", str(scn_path), "--mode", "client", "--connect", f"tcp/{net.router_ip('base')}:{PORT}",
                                 "--mission", mission, "--log", str(log), "--quiet", "--timeout", str(timeout), "--pace", str(PACE),
                                 "--algorithm", run.algorithm],
        workdir / "base.txt",
    )
    m.procs.append(m.base)
    # The observer: a client of the router that sees every message of the mission.
    m.obs = stack.enter_context(Watch(f"tcp/{net.router_ip('obs')}:{PORT}", mission, keys="**", mode="client"))
    stack.callback(reap, m.procs)  # (runs before the observer closes: a close waits for stopped peers)
    wait_scenario(m.obs.bus, mission, 60, alive=[m.base])
    return m


def _wait_for_the_fault(m: _Mission, run: FaultRun) -> None:
    if run.fault == "shadow-cut":
        # the fault is the robot's own: its first pose that says it drives back
        m.obs.wait_for(lambda: _recovering(m.obs, run.victim), 90, m.procs, f"{run.victim} driving back")
        run.t_fault_sim = m.obs.sim_time
    else:
        m.obs.wait_for(lambda: m.obs.sim_time >= run.t_fault_sim, 90, m.procs, f"mission time {run.t_fault_sim} s")


def _wait_for_the_end(m: _Mission, run: FaultRun, timeout: float) -> list:
    """The base station finishes (or, killed, the robots leave by themselves); the exit
    codes go into ``run``; returns what the observer saw."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m.obs.pump(0.05)
        live = [p for r, p in m.agents.items() if p.poll() is None and not (run.fault == "stop" and r == run.victim)]
        if m.base.poll() is not None and not live:
            break
    run.base_code = m.base.poll()
    run.robot_codes = {r: p.poll() for r, p in m.agents.items()}
    m.obs.pump(0.0)
    return list(m.obs.seen)


def _read_the_log(run: FaultRun, lg, seen: list, outputs: dict, t_fault: int, t_restore: int | None, workdir: Path) -> list:
    """Detection, rejoin and drive-back times and the messages lost, from the log, the
    robots' outputs and what the observer saw; returns the log's events
    ((log_time_ns, event dict), in log-time order)."""
    victims = run.victim.split(",")
    run.log_complete = lg.complete
    ev = sorted((m.log_time_ns, decode(m.topic, m.data)) for m in lg.messages if m.topic.endswith("/base/event"))
    run.events = [(t, e["type"], e["robot"], e["detail"]) for t, e in ev]
    if run.fault == "base-kill":
        lost_at = []
        for path in outputs.values():
            m = re.search(r"base station lost at .*\[wall ([0-9.]+)\]", path.read_text())
            if m:
                lost_at.append(float(m.group(1)) - t_fault / 1e9)
        run.detect_s = max(lost_at) if len(lost_at) == len(outputs) else None
        cutoff = t_fault - 1_000_000_000
    else:
        lost = {e["robot"]: t for t, e in reversed(ev) if e["type"] == "robot_lost" and e["robot"] in victims}
        run.detect_s = (max(lost.values()) - t_fault) / 1e9 if len(lost) == len(victims) else None
        back = [t for t, e in ev if e["type"] == "robot_rejoined" and e["robot"] == run.victim]
        if t_restore is not None and back:
            run.rejoin_s = (back[0] - t_restore) / 1e9
        cutoff = None
    run.recoveries = sum(1 for _, e in ev if e["type"] == "recovery")
    if run.fault == "shadow-cut":
        said = (workdir / f"{run.victim}.txt").read_text()
        m = re.search(r"back at its last connected point .*\[wall ([0-9.]+)\]", said)
        run.back_s = float(m.group(1)) - t_fault / 1e9 if m else None
        m = re.search(r"driving back [0-9.]+ m to its last connected point \(([0-9.]+) s at pace ([0-9.]+)\)", said)
        run.drive_s = float(m.group(1)) / float(m.group(2)) if m else None
    # Messages lost from the log: seen by the observer, the base station records them.
    recorded = collections.Counter((m.topic, m.data) for m in lg.messages)
    # (not what came after the log's last record: the base station had stopped, e.g. the
    # hello of a robot whose link came back after the mission's end)
    last = max((m.log_time_ns for m in lg.messages), default=0)
    want = collections.Counter((k, p) for ns, k, p in seen if (cutoff is None or ns < cutoff) and ns <= last)
    run.observed = sum(want.values())
    run.lost = sum((want - recorded).values())
    return ev


def _outcome(run: FaultRun, ev: list, n_goals: int) -> None:
    """Whether the mission completed, and the outcome's words, from its events
    ((log_time_ns, event dict), in log-time order)."""
    types = [e["type"] for _, e in ev]
    if run.fault == "base-kill":
        run.completed = False
        run.outcome = "base station killed: robots left by themselves" if all(c == 4 for c in run.robot_codes.values()) else f"robots ended {run.robot_codes}"
    elif "mission_done" in types:
        unserv = set([e for _, e in ev if e["type"] == "mission_done"][-1].get("unserved", ()))
        run.unserved = sorted(unserv)
        reached = {e["goals"][0] for _, e in ev if e["type"] == "goal_reached"}
        run.completed = set(range(n_goals)) - unserv <= reached
        run.outcome = "completed" if not unserv else f"completed; goals {sorted(unserv)} reported unservable"
        if not run.completed:
            run.outcome = f"done, goals {sorted(set(range(n_goals)) - reached - unserv)} not reached"
    elif "mission_aborted" in types:
        run.outcome = "aborted: " + [e for _, e in ev if e["type"] == "mission_aborted"][-1]["detail"]
    else:
        run.outcome = f"no end event (base exit {run.base_code})"


def table(runs: list[FaultRun]) -> str:
    """The faults table: one row per fault kind."""
    lines = [
        f"{'fault':<12} {'runs':>4} {'completed':>9} {'detect median':>13} {'detect max':>10} {'rejoin max':>10} {'msgs lost':>14} {'left':>4} {'back max (bound)':>17}",
    ]
    for f in FAULTS:
        rs = [r for r in runs if r.fault == f]
        if not rs:
            continue
        det = [r.detect_s for r in rs if r.detect_s is not None]
        rej = [r.rejoin_s for r in rs if r.rejoin_s is not None]
        done = sum(r.completed for r in rs)
        comp = f"{done}/{len(rs)}" if f != "base-kill" else "n/a"
        lines.append(
            f"{f:<12} {len(rs):>4} {comp:>9} "
            f"{(f'{statistics.median(det):.3f} s' if det else '-'):>13} {(f'{max(det):.3f} s' if det else '-'):>10} "
            f"{(f'{max(rej):.2f} s' if rej else '-'):>10} "
            f"{f'{sum(r.lost for r in rs)} / {sum(r.observed for r in rs)}':>14} {sum(len(r.left_behind) for r in rs):>4} {_back(rs):>17}"
        )
    return "\n".join(lines)


def _back(rs: list[FaultRun]) -> str:
    """shadow-cut: the longest cut -> "back" time, and its bound (lease + drive back)."""
    b = [(r.back_s, r.drive_s) for r in rs if r.back_s is not None and r.drive_s is not None]
    if not b:
        return "-"
    worst = max(b)
    return f"{worst[0]:.2f} s ({LEASE_S + worst[1]:.2f} s)"
