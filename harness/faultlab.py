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
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from basestation.launch import die_with_parent
from fleet.generate import random_office
from fleet.messages import decode
from fleet.planning import PAPER_ALGORITHMS as ALGORITHMS  # the rotation of issue 11's cases: the paper's four
from fleet.recording import read_log
from fleet.scenario import scenario_from_dict, scenario_to_dict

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
        return subprocess.Popen(args, stdout=f, stderr=subprocess.STDOUT, preexec_fn=die_with_parent)
    finally:
        f.close()


def run_fault(fault: str, seed: int, workdir: Path, timeout: float = 150.0) -> FaultRun:
    """One mission with one ``fault`` (see the module's docstring), everything cleaned up."""
    if fault not in FAULTS:
        raise ValueError(f"fault {fault!r}: not one of {FAULTS}")
    rng = random.Random(f"{fault}-{seed}")
    if fault == "shadow-cut":
        d = dict(SHADOW, robots=[[4.0, 1.0], [3.0, 1.0]])  # r1 is left to try again
        scn = scenario_from_dict(d)
    else:
        # Fault timings were laid out on the tree layout's offices (see test_runtime.FAULT_LAYOUT).
        scn = random_office(*(SCENARIO_TWO if fault == "kill-two" else SCENARIO), layout="tree")
    robots = [f"r{i}" for i in range(len(scn.robots))]
    # Robot faults early enough that goals are left to replan; the base station late
    # enough that over a second of mission is on the wire before it dies; issue 11's
    # before the first visit.
    lo, hi = {"base-kill": (15.0, 60.0), "kill-early": (1.0, 5.0), "cut-early": (1.0, 5.0), "kill-two": (1.0, 8.0)}.get(fault, (1.0, 40.0))
    victim = "base" if fault == "base-kill" else "r0" if fault == "shadow-cut" else ",".join(sorted(rng.sample(robots, 2))) if fault == "kill-two" else rng.choice(robots)
    run = FaultRun(fault, seed, victim, round(rng.uniform(lo, hi) * 2) / 2, algorithm=ALGORITHMS[seed % len(ALGORITHMS)] if fault in ROTATE else "dpa-fmm")
    victims = run.victim.split(",")
    workdir.mkdir(parents=True, exist_ok=True)
    scn_path = workdir / "scenario.yaml"
    scn_path.write_text(yaml.safe_dump(scenario_to_dict(scn)))
    mission = f"fault-{fault}-{seed}-{uuid.uuid4().hex[:6]}"
    log = workdir / f"{mission}.mcap"
    # A robot whose link is cut for good gives up after base_timeout; one that will be
    # restored must hold on longer than detection + restore + reconnection.
    base_timeout = {"cut": 4.0, "base-kill": 4.0, "cut-early": 4.0, "shadow-cut": 10.0}.get(fault, 60.0)
    t_wall = time.monotonic()
    procs: list[subprocess.Popen] = []
    with contextlib.ExitStack() as stack:
        net = stack.enter_context(Star(["base", *robots, "obs"], root_hosts=("obs",)))
        listen = [a for h in net.hosts for a in ("--listen", f"tcp/{net.router_ip(h)}:{PORT}")]
        router = _spawn(net.exec_args("router") + [PY, "-m", "fleet", "router", *listen], workdir / "router.txt")
        procs.append(router)
        stack.callback(reap, procs)
        wait_listening(PORT, router, 30, host=net.router_ip("obs"))
        base = _spawn(
            net.exec_args("base") + [PY, "-m", "basestation", str(scn_path), "--mode", "client", "--connect", f"tcp/{net.router_ip('base')}:{PORT}",
                                     "--mission", mission, "--log", str(log), "--quiet", "--timeout", str(timeout), "--pace", str(PACE),
                                     "--algorithm", run.algorithm],
            workdir / "base.txt",
        )
        procs.append(base)
        # The observer: a client of the router that sees every message of the mission.
        obs = stack.enter_context(Watch(f"tcp/{net.router_ip('obs')}:{PORT}", mission, keys="**", mode="client"))
        stack.callback(reap, procs)  # (runs before the observer closes: a close waits for stopped peers)
        wait_scenario(obs.bus, mission, 60, alive=[base])
        agents = {}

        def start_robot(r: str, out: str) -> None:
            agents[r] = _spawn(
                net.exec_args(r) + [PY, "-m", "robot_agent", "--id", r, "--mode", "client", "--connect", f"tcp/{net.router_ip(r)}:{PORT}",
                                    "--mission", mission, "--base-timeout", str(base_timeout)],
                workdir / out,
            )
            procs.append(agents[r])

        for r in robots:
            start_robot(r, f"{r}.txt")
        if fault == "shadow-cut":
            # the fault is the robot's own: its first pose that says it drives back
            obs.wait_for(lambda: _recovering(obs, run.victim), 90, procs, f"{run.victim} driving back")
            run.t_fault_sim = obs.sim_time
        else:
            obs.wait_for(lambda: obs.sim_time >= run.t_fault_sim, 90, procs, f"mission time {run.t_fault_sim} s")
        t_fault = time.time_ns()
        t_restore = None
        if fault in ("kill", "kill-restart", "kill-early", "kill-two"):
            for v in victims:
                agents[v].kill()
        elif fault == "stop":
            os.kill(agents[run.victim].pid, signal.SIGSTOP)
        elif fault in ("cut", "cut-restore", "cut-early", "shadow-cut"):
            net.cut(run.victim)
        elif fault == "base-kill":
            base.kill()
        if fault == "shadow-cut":
            # its radio is back once it is back where it was connected
            said = workdir / f"{run.victim}.txt"
            obs.wait_for(lambda: "back at its last connected point" in said.read_text(), 30, [base], f"{run.victim} back")
            t_restore = time.time_ns()
            net.restore(run.victim)
        if fault in ("cut-restore", "kill-restart"):
            others = [p for r, p in agents.items() if r != run.victim] + [base]
            obs.wait_for(lambda: run.victim in obs.lost_robots, 15, others, f"{run.victim} declared lost")
            t_end = time.monotonic() + 1.0  # the mission goes on without it for a second
            while time.monotonic() < t_end:
                obs.pump(0.05)
            t_restore = time.time_ns()
            if fault == "cut-restore":
                net.restore(run.victim)
            else:
                start_robot(run.victim, f"{run.victim}-restarted.txt")  # a new process, same robot
        # The end: the base station finishes (or, killed, the robots leave by themselves).
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            obs.pump(0.05)
            live = [p for r, p in agents.items() if p.poll() is None and not (fault == "stop" and r == run.victim)]
            if base.poll() is not None and not live:
                break
        run.base_code = base.poll()
        run.robot_codes = {r: p.poll() for r, p in agents.items()}
        obs.pump(0.0)
        seen = list(obs.seen)
        outputs = {r: (workdir / f"{r}.txt") for r in robots}
    run.left_behind = processes_named(mission)
    run.wall_s = time.monotonic() - t_wall

    # ---------------------------------------------------------------- what the log says
    lg = read_log(log)
    run.log_complete = lg.complete
    ev = sorted((m.log_time_ns, decode(m.topic, m.data)) for m in lg.messages if m.topic.endswith("/base/event"))
    run.events = [(t, e["type"], e["robot"], e["detail"]) for t, e in ev]
    if fault == "base-kill":
        lost_at = []
        for path in outputs.values():
            m = re.search(r"base station lost at ([0-9.]+)", path.read_text())
            if m:
                lost_at.append(float(m.group(1)) - t_fault / 1e9)
        run.detect_s = max(lost_at) if len(lost_at) == len(robots) else None
        cutoff = t_fault - 1_000_000_000
    else:
        lost = {e["robot"]: t for t, e in reversed(ev) if e["type"] == "robot_lost" and e["robot"] in victims}
        run.detect_s = (max(lost.values()) - t_fault) / 1e9 if len(lost) == len(victims) else None
        back = [t for t, e in ev if e["type"] == "robot_rejoined" and e["robot"] == run.victim]
        if t_restore is not None and back:
            run.rejoin_s = (back[0] - t_restore) / 1e9
        cutoff = None
    run.recoveries = sum(1 for _, e in ev if e["type"] == "recovery")
    if fault == "shadow-cut":
        said = (workdir / f"{run.victim}.txt").read_text()
        m = re.search(r"back at its last connected point .* at ([0-9.]+);", said)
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

    # ---------------------------------------------------------------- completed?
    types = [e["type"] for _, e in ev]
    if fault == "base-kill":
        run.completed = False
        run.outcome = "base station killed: robots left by themselves" if all(c == 4 for c in run.robot_codes.values()) else f"robots ended {run.robot_codes}"
    elif "mission_done" in types:
        unserv = set([e for _, e in ev if e["type"] == "mission_done"][-1].get("unserved", ()))
        run.unserved = sorted(unserv)
        reached = {e["goals"][0] for _, e in ev if e["type"] == "goal_reached"}
        run.completed = set(range(len(scn.goals))) - unserv <= reached
        run.outcome = "completed" if not unserv else f"completed; goals {sorted(unserv)} reported unservable"
        if not run.completed:
            run.outcome = f"done, goals {sorted(set(range(len(scn.goals))) - reached - unserv)} not reached"
    elif "mission_aborted" in types:
        run.outcome = "aborted: " + [e for _, e in ev if e["type"] == "mission_aborted"][-1]["detail"]
    else:
        run.outcome = f"no end event (base exit {run.base_code})"
    return run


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
