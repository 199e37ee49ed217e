"""Fault injection on a multi-host mission: the harness behind tests/test_netns.py and
``bench/faults.py``.

Topology (``tests/netlab.py``): a Zenoh router (``fleet router``, the stand-in for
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

from netlab import Star
from procs import Watch, event_goals, processes_named, reap, wait_listening, wait_scenario

from basestation.launch import _die_with_parent
from fleet.generate import random_office
from fleet.messages import decode
from fleet.recording import read_log
from fleet.scenario import scenario_to_dict

__all__ = ["FAULTS", "FaultRun", "run_fault", "table"]

FAULTS = ("kill", "stop", "cut", "cut-restore", "kill-restart", "base-kill")
PORT = 7447
LEASE_S = 2.0  # the lease every process runs with (transport default, fleet router default)
SCENARIO = (3, 4)  # a small office (goals, seed): 3 robots, ~110 s of mission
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
    observed: int = 0  # messages the observer saw that the log must hold
    lost: int = 0  # of those, missing from the log
    base_code: int | None = None
    robot_codes: dict = field(default_factory=dict)
    left_behind: list = field(default_factory=list)
    wall_s: float = 0.0
    events: list = field(default_factory=list)  # (log_time_ns, type, robot, detail)
    log_complete: bool = False


def _spawn(args, out: Path) -> subprocess.Popen:
    f = open(out, "w")
    try:
        return subprocess.Popen(args, stdout=f, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
    finally:
        f.close()


def run_fault(fault: str, seed: int, workdir: Path, timeout: float = 150.0) -> FaultRun:
    """One mission with one ``fault`` (see the module's docstring), everything cleaned up."""
    if fault not in FAULTS:
        raise ValueError(f"fault {fault!r}: not one of {FAULTS}")
    rng = random.Random(f"{fault}-{seed}")
    scn = random_office(*SCENARIO)
    robots = [f"r{i}" for i in range(len(scn.robots))]
    # Robot faults early enough that goals are left to replan; the base station late
    # enough that over a second of mission is on the wire before it dies.
    lo, hi = (15.0, 60.0) if fault == "base-kill" else (1.0, 40.0)
    run = FaultRun(fault, seed, rng.choice(robots) if fault != "base-kill" else "base", round(rng.uniform(lo, hi) * 2) / 2)
    workdir.mkdir(parents=True, exist_ok=True)
    scn_path = workdir / "scenario.yaml"
    scn_path.write_text(yaml.safe_dump(scenario_to_dict(scn)))
    mission = f"fault-{fault}-{seed}-{uuid.uuid4().hex[:6]}"
    log = workdir / f"{mission}.mcap"
    # A robot whose link is cut for good gives up after base_timeout; one that will be
    # restored must hold on longer than detection + restore + reconnection.
    base_timeout = {"cut": 4.0, "base-kill": 4.0}.get(fault, 60.0)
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
                                     "--mission", mission, "--log", str(log), "--quiet", "--timeout", str(timeout), "--pace", str(PACE)],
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
        obs.wait_for(lambda: obs.sim_time >= run.t_fault_sim, 90, procs, f"mission time {run.t_fault_sim} s")
        t_fault = time.time_ns()
        t_restore = None
        if fault in ("kill", "kill-restart"):
            agents[run.victim].kill()
        elif fault == "stop":
            os.kill(agents[run.victim].pid, signal.SIGSTOP)
        elif fault in ("cut", "cut-restore"):
            net.cut(run.victim)
        elif fault == "base-kill":
            base.kill()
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
        for r, path in outputs.items():
            m = re.search(r"base station lost at ([0-9.]+)", path.read_text())
            if m:
                lost_at.append(float(m.group(1)) - t_fault / 1e9)
        run.detect_s = max(lost_at) if len(lost_at) == len(robots) else None
        cutoff = t_fault - 1_000_000_000
    else:
        lost = [t for t, e in ev if e["type"] == "robot_lost" and e["robot"] == run.victim]
        run.detect_s = (lost[0] - t_fault) / 1e9 if lost else None
        back = [t for t, e in ev if e["type"] == "robot_rejoined" and e["robot"] == run.victim]
        if t_restore is not None and back:
            run.rejoin_s = (back[0] - t_restore) / 1e9
        cutoff = None
    # Messages lost from the log: seen by the observer, the base station records them.
    recorded = collections.Counter((m.topic, m.data) for m in lg.messages)
    want = collections.Counter((k, p) for ns, k, p in seen if cutoff is None or ns < cutoff)
    run.observed = sum(want.values())
    run.lost = sum((want - recorded).values())

    # ---------------------------------------------------------------- completed?
    types = [e["type"] for _, e in ev]
    if fault == "base-kill":
        run.completed = False
        run.outcome = "base station killed: robots left by themselves" if all(c == 4 for c in run.robot_codes.values()) else f"robots ended {run.robot_codes}"
    elif "mission_done" in types:
        last = [e["detail"] for _, e in ev if e["type"] == "replan"][-1:] or [""]
        unserv = event_goals(last[0], "goals that cannot be served connected") | event_goals(last[0], "goals shut off by walls")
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
        f"{'fault':<12} {'runs':>4} {'completed':>9} {'detect median':>13} {'detect max':>10} {'rejoin max':>10} {'msgs lost':>14} {'left':>4}",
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
            f"{f'{sum(r.lost for r in rs)} / {sum(r.observed for r in rs)}':>14} {sum(len(r.left_behind) for r in rs):>4}"
        )
    return "\n".join(lines)
