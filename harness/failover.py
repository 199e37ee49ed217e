"""Base-station failover as real processes: the harness behind tests/test_failover.py and
``bench/failover.py``.

One run = what ``fleet mission --standby`` starts (a ``fleet router`` process, a
primary and a standby base station, one robot agent per robot, all clients of the
router on loopback), plus an observer session on ``fleet/<mission>/base/**`` that sees
every clock tick and event with its term, and at most one fault of the primary:

- ``kill`` at tick K: ``kill -9`` of the primary once the observer saw tick K;
- ``stop`` at tick K: SIGSTOP of the primary, SIGCONT once the takeover event is out
  (the old primary must then step down: exit status 6);
- ``die`` (the primary's own test hook ``$FLEET_TEST_DIE``): it SIGKILLs itself in the
  middle of a step, e.g. ``tick=40,after=0`` (before tick 40 goes out) or
  ``seq=1,after=2`` (the replan's event and one plan out, the other plans not);
- ``lose`` (with any of them): ``kill -9`` of one robot at a tick, so the base station
  replans (the replan the ``die`` hook can cut in two).

What a run gives back: the exit statuses, the logs, the mission read from the
standby's log (``fleet_tools.logdata``) and from the primary's, the takeover event, the time
from the fault to the first tick under the new term (observer receive times), and the
robots' stderr.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from fleet.fencing import term_of
from fleet.messages import decode
from fleet.transport import free_port
from fleet_basestation.launch import die_with_parent

from .procs import Watch, reap, wait_listening

__all__ = ["FailoverRun", "run_failover", "same_mission"]


@dataclass
class FailoverRun:
    code: int  # the mission's status: the primary's, or the standby's once it took over
    primary_code: int | None
    standby_code: int | None
    robot_codes: list[int]
    log: Path
    standby_log: Path
    fault_ns: int | None = None  # wall time of the fault (kill / stop) [ns]
    first_new_tick_ns: int | None = None  # receive time of the first clock of a higher term [ns]
    takeover: dict | None = None  # the takeover event
    old_term_after: int = 0  # messages of the old term the observer saw after the takeover event
    wall: float = 0.0  # [s] from the start of the base stations to the end
    stderr: dict = field(default_factory=dict)  # process name -> its stderr

    @property
    def announce_s(self) -> float | None:
        """From the fault to the takeover event (the standby leading) [s]."""
        if self.fault_ns is None or self.takeover is None:
            return None
        return (self.takeover["recv_ns"] - self.fault_ns) / 1e9

    @property
    def takeover_s(self) -> float | None:
        """From the fault to the first tick under the new term [s]."""
        if self.fault_ns is None or self.first_new_tick_ns is None:
            return None
        return (self.first_new_tick_ns - self.fault_ns) / 1e9


def _popen(args, err: Path, env=None) -> subprocess.Popen:
    return subprocess.Popen(args, preexec_fn=die_with_parent, stdout=subprocess.DEVNULL, stderr=open(err, "wb"), env=env)


def _observe(obs, run: FailoverRun, tick: int, seen: int) -> tuple[int, int]:
    """Pump the observer once: the highest tick out, the first tick of a higher term, the
    takeover event, the old term's messages after it; returns (tick, messages read)."""
    obs.pump(0.02)
    for recv, key, payload in obs.seen[seen:]:
        msg = decode(key, payload)
        if key.endswith("/base/clock"):
            tick = max(tick, int(msg["tick"]))
            if term_of(msg) > 1 and run.first_new_tick_ns is None:
                run.first_new_tick_ns = recv
        if key.endswith("/base/event") and msg["type"] == "takeover" and run.takeover is None:
            run.takeover = msg | {"recv_ns": recv}
        if run.takeover is not None and term_of(msg) < term_of(run.takeover) and recv > run.takeover["recv_ns"]:
            run.old_term_after += 1
    return tick, len(obs.seen)


def run_failover(scenario: str, algorithm: str, workdir: Path, *, fault: str | None = None, at_tick: int = 0, die: str | None = None,
                 lose: tuple[str, int] | None = None, standby: bool = True, pace: float = 0.0, timeout: float = 180.0,
                 late_standby: int | None = None) -> FailoverRun:
    """One mission with ``fault`` ("kill" / "stop" / None) of the primary at tick ``at_tick``,
    its ``die`` hook, and ``lose`` = (robot, tick) killed. ``standby`` False: no standby (the
    baseline of the standby's cost); ``late_standby``: the standby starts only once tick
    ``late_standby`` is out (the primary does not wait for it)."""
    from fleet.scenario import load_scenario

    workdir.mkdir(parents=True, exist_ok=True)
    n = len(load_scenario(scenario).robots)
    mission = f"fo-{uuid.uuid4().hex[:8]}"
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    log, slog = workdir / f"{mission}.mcap", workdir / f"{mission}-standby.mcap"
    py = sys.executable
    net = ["--mode", "client", "--connect", ep]
    common = [scenario, "--algorithm", algorithm, *net, "--mission", mission, "--pace", str(pace), "--timeout", str(timeout), "--quiet"]
    procs: list[subprocess.Popen] = []
    t0 = time.monotonic()
    try:
        router = _popen([py, "-m", "fleet_tools.cli", "router", "--listen", ep], workdir / "router.err")
        procs.append(router)
        wait_listening(port, router, 60.0)
        with Watch(ep, mission, mode="client") as obs:
            sb_args = [py, "-m", "fleet_basestation", *common, "--log", str(slog), "--standby"]
            sb = _popen(sb_args, workdir / "standby.err") if standby and late_standby is None else None
            env = dict(os.environ)
            if die:
                env["FLEET_TEST_DIE"] = die
            base = _popen([py, "-m", "fleet_basestation", *common, "--log", str(log), *(["--expect-standby"] if sb is not None else [])], workdir / "primary.err", env=env)
            procs += [p for p in (sb, base) if p is not None]
            robots = {f"r{i}": _popen([py, "-m", "fleet_robot_agent", "--id", f"r{i}", *net, "--mission", mission], workdir / f"r{i}.err") for i in range(n)}
            procs += list(robots.values())
            run = FailoverRun(-1, None, None, [], log, slog)
            deadline = time.monotonic() + timeout
            tick = -1
            stopped = False
            seen_ev = 0
            while time.monotonic() < deadline:
                tick, seen_ev = _observe(obs, run, tick, seen_ev)
                if late_standby is not None and sb is None and tick >= late_standby:
                    sb = _popen(sb_args, workdir / "standby.err")
                    procs.append(sb)
                if lose is not None and tick >= lose[1] and robots[lose[0]].poll() is None:
                    robots[lose[0]].kill()
                if fault and run.fault_ns is None and tick >= at_tick:
                    run.fault_ns = time.time_ns()
                    os.kill(base.pid, signal.SIGKILL if fault == "kill" else signal.SIGSTOP)
                if fault == "stop" and run.takeover is not None and not stopped:
                    stopped = True
                    os.kill(base.pid, signal.SIGCONT)
                done = base.poll() is not None and (sb is None or sb.poll() is not None)
                if done and all(p.poll() is not None for r, p in robots.items() if lose is None or r != lose[0]):
                    break
            run.wall = time.monotonic() - t0
    finally:
        reap(procs)
    run.primary_code = base.returncode
    run.standby_code = None if sb is None else sb.returncode
    run.robot_codes = [p.returncode for p in robots.values()]
    primary_ended = run.primary_code is not None and run.primary_code >= 0 and run.primary_code != 6
    run.code = run.primary_code if primary_ended or sb is None else run.standby_code
    for f in workdir.glob("*.err"):
        run.stderr[f.stem] = f.read_text(errors="replace")
        f.unlink()
    return run


def same_mission(a: Path, b: Path) -> list[str]:
    """What differs between the missions two logs record (trajectory rows, visits, the
    recomputed metrics); [] when they are the same mission."""
    import numpy as np

    from fleet.metrics import mission_metrics
    from fleet_tools.logdata import read_mission_log

    la, lb = read_mission_log(a, rss=False), read_mission_log(b, rss=False)
    out = []
    if len(la.rows) != len(lb.rows):
        return [f"{len(la.rows)} robots vs {len(lb.rows)}"]
    for i, (ra, rb) in enumerate(zip(la.rows, lb.rows)):
        if ra.shape != rb.shape or not np.array_equal(ra, rb):
            out.append(f"r{i}: trajectories differ ({len(ra)} vs {len(rb)} rows)")
    va = [(v.goal, v.robot, v.time) for v in la.visits]
    vb = [(v.goal, v.robot, v.time) for v in lb.visits]
    if va != vb:
        out.append(f"visits differ: {va} vs {vb}")

    def metrics(ml):
        from fleet_tools.logdata import map_epochs

        return mission_metrics(ml.rows, ml.visits, ml.n_goals, ml.base, ml.world_signal, map_epochs(ml.scenario, ml.wall_epochs)).as_dict()

    ma, mb = metrics(la), metrics(lb)
    if ma != mb:
        out.append(f"metrics differ: {ma} vs {mb}")
    return out


def replica_of_log(path: Path, check=None):
    """A standby's :class:`fleet_basestation.standby.Replica` fed a recorded log in its order
    (a primary's log: what its node was fed, and what it published); ``check(replica,
    clock)`` is called at each of the primary's clock ticks, once the replica took it."""
    import yaml

    from fleet.messages import MessageError, parse_key
    from fleet.recording import read_log
    from fleet.scenario import scenario_from_dict
    from fleet_basestation.node import BaseStation
    from fleet_basestation.standby import Replica

    log = read_log(path)
    md = log.metadata["fleet.scenario"]
    node = BaseStation(scenario_from_dict(yaml.safe_load(md["yaml"])), md["algorithm"], md["mission"], int(md["seed"]))
    rep = Replica(node)
    for m in log.messages:
        try:
            _, kind, _ = parse_key(m.topic)
        except MessageError:
            continue  # /log
        msg = decode(m.topic, m.data)
        if "/base/" in m.topic:
            rep.on_primary(kind, msg)
            if kind == "clock" and check is not None:
                check(rep, msg)
        else:
            rep.on_robot(kind, msg)
    return rep


def run_partition(scenario: str, algorithm: str, workdir: Path, *, at_tick: int, pace: float = 10.0, heal_after: float = 1.0,
                  timeout: float = 180.0) -> FailoverRun:
    """The primary cut off in a network partition (network namespaces, root; the
    multi-host lab of harness/netlab.py): router, primary, standby and every robot each in
    a namespace of its own, the observer in this one. At tick ``at_tick`` the primary's
    link goes down; ``heal_after`` seconds after the takeover event it comes back up."""
    from fleet.scenario import load_scenario

    from .netlab import Star

    workdir.mkdir(parents=True, exist_ok=True)
    robots = [f"r{i}" for i in range(len(load_scenario(scenario).robots))]
    mission = f"fp-{uuid.uuid4().hex[:8]}"
    port = 7447
    log, slog = workdir / f"{mission}.mcap", workdir / f"{mission}-standby.mcap"
    py = sys.executable
    procs: list[subprocess.Popen] = []
    t0 = time.monotonic()
    with Star(["base", "standby", *robots, "obs"], root_hosts=("obs",)) as net:
        try:
            listen = [a for h in net.hosts for a in ("--listen", f"tcp/{net.router_ip(h)}:{port}")]
            router = _popen(net.exec_args("router") + [py, "-m", "fleet_tools.cli", "router", *listen], workdir / "router.err")
            procs.append(router)
            wait_listening(port, router, 30, host=net.router_ip("obs"))

            def client(h):
                return ["--mode", "client", "--connect", f"tcp/{net.router_ip(h)}:{port}"]

            common = [scenario, "--algorithm", algorithm, "--mission", mission, "--pace", str(pace), "--timeout", str(timeout), "--quiet"]
            with Watch(f"tcp/{net.router_ip('obs')}:{port}", mission, mode="client") as obs:
                sb = _popen(net.exec_args("standby") + [py, "-m", "fleet_basestation", *common, *client("standby"), "--log", str(slog), "--standby"], workdir / "standby.err")
                base = _popen(net.exec_args("base") + [py, "-m", "fleet_basestation", *common, *client("base"), "--log", str(log), "--expect-standby"], workdir / "primary.err")
                procs += [sb, base]
                agents = {r: _popen(net.exec_args(r) + [py, "-m", "fleet_robot_agent", "--id", r, *client(r), "--mission", mission], workdir / f"{r}.err") for r in robots}
                procs += list(agents.values())
                run = FailoverRun(-1, None, None, [], log, slog)
                deadline = time.monotonic() + timeout
                tick, seen, healed_at = -1, 0, None
                while time.monotonic() < deadline:
                    tick, seen = _observe(obs, run, tick, seen)
                    if run.fault_ns is None and tick >= at_tick:
                        run.fault_ns = time.time_ns()
                        net.cut("base")
                    if run.takeover is not None and healed_at is None and time.time_ns() - run.takeover["recv_ns"] > heal_after * 1e9:
                        healed_at = time.monotonic()
                        net.restore("base")
                    if all(p.poll() is not None for p in [sb, base, *agents.values()]):
                        break
                run.wall = time.monotonic() - t0
        finally:
            reap(procs)
    run.primary_code, run.standby_code = base.returncode, sb.returncode
    run.robot_codes = [p.returncode for p in agents.values()]
    run.code = run.standby_code
    for f in workdir.glob("*.err"):
        run.stderr[f.stem] = f.read_text(errors="replace")
        f.unlink()
    return run
