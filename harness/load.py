"""Load benchmark: one mission with 50 robot processes on this machine (figures printed).

``fleet mission`` of a generated office with N robots (default 50: N goals, one robot
per goal at the base station), i.e. N + 2 Python processes (the launcher, the base
station, one agent per robot) over Zenoh on loopback. While it runs the summed RSS of
the whole process tree is sampled every 0.2 s (PSS every 1 s, which counts the pages
the processes share once). Reported:

- wall time: end to end; launch until the base station has every robot (imports, Zenoh
  sessions, scenario fetch of all processes); the base station's own start-up wait
  (``startup_s``) and mission loop (``wall_s``) from the log's ``fleet.result``;
- peak memory: total of the tree (RSS and PSS), and per process (largest robot agent,
  base station);
- "nothing dropped from the log": the log is complete, ``invalid_messages`` is 0, no
  robot was lost, the clock ticks are 0..K without a gap, every robot's pose ticks are
  exactly the clock ticks (one pose per robot per tick), its RSS reports cover every
  tick but possibly the last (the base station stops recording once the last tick is
  complete, which waits for poses only), every robot got every plan round and every
  leg of every plan has its path, and the mission ended with ``mission_done``;
- processes left behind after the launcher exited (must be none).

Diagnostic: ``--idle-sessions N`` measures 1 + N idle Zenoh sessions wired as a mesh of
peers and as a router with clients (why ``fleet mission`` makes the base station the
router and the robots its clients).

The library half of ``bench/load.py`` (tests/test_load.py runs the same mission).

Usage: python bench/load.py [--robots 50] [--goals G] [--seed 2] [-a dpa-fmm] [--keep DIR]
       python bench/load.py --idle-sessions 10 25 50
(exit status 1 when the mission failed or something is missing from the log).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import psutil
import yaml

from .procs import processes_named as leftover_processes  # one copy, shared with the tests

__all__ = ["write_scenario", "TreeSampler", "LoadRun", "run_mission_processes", "LogCheck", "check_log", "figures", "table", "idle_sessions", "leftover_processes"]

DEFAULT_SEED = 2  # random_office(50, 2): DPA-FMM moves 25 robots, T = 154 s (ticks 0..309)
MiB = 2**20


# ----------------------------------------------------------------------------- scenario


def write_scenario(path, robots: int, seed: int = DEFAULT_SEED, goals: int | None = None):
    """A generated office with ``goals`` goals (default: ``robots``) and exactly
    ``robots`` robots at the base station, written as YAML to ``path``. Returns the
    Scenario."""
    from fleet.generate import random_office
    from fleet.scenario import scenario_from_dict, scenario_to_dict

    d = scenario_to_dict(random_office(goals or robots, seed))
    # An explicit list, so the process count does not depend on the goal count.
    d["robots"] = [list(d["base_station"]) for _ in range(robots)]
    scn = scenario_from_dict(d)
    Path(path).write_text(yaml.safe_dump(scenario_to_dict(scn), sort_keys=False))
    return scn


# ----------------------------------------------------------------------------- memory


def _role(cmdline) -> str:
    cmd = " ".join(cmdline or ())
    if "-m fleet_basestation" in cmd:
        return "base"
    if "-m fleet_robot_agent" in cmd:
        return "robot"
    return "launcher"


class TreeSampler:
    """Samples the memory of a process and all its descendants in a thread: summed RSS
    every ``interval`` s, summed PSS every ``pss_every`` samples (reading smaps is
    about 20 x dearer than statm). Peaks are kept, per process too."""

    def __init__(self, root_pid: int, interval: float = 0.2, pss_every: int = 5):
        self.root = psutil.Process(root_pid)
        self.interval, self.pss_every = interval, pss_every
        self.peak_rss = 0  # [B] summed over the tree
        self.peak_pss = 0
        self.peak_procs = 0
        self.proc_peak: dict[int, tuple[str, int]] = {}  # pid -> (role, peak RSS [B])
        self.samples = 0
        self.t_peak_rss = 0.0  # [s] after start
        self.cpu: dict[int, float] = {}  # pid -> user + system CPU [s], last seen
        self.timeline: list[tuple[float, int, int, float]] = []  # (t [s], processes, RSS [B], CPU [s])
        self._stop = threading.Event()
        self._roles: dict[int, str] = {}
        self._th = threading.Thread(target=self._loop, daemon=True)

    def start(self) -> TreeSampler:
        self.t0 = time.monotonic()
        self._th.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._th.join(5.0)

    def _tree(self):
        try:
            return [self.root] + self.root.children(recursive=True)
        except psutil.NoSuchProcess:
            return []

    def sample(self) -> None:
        procs = self._tree()
        full = self.samples % self.pss_every == 0
        rss = pss = 0
        n = 0
        for p in procs:
            try:
                # A child between fork and exec still shows the launcher's command line.
                if self._roles.get(p.pid, "launcher") == "launcher":
                    self._roles[p.pid] = _role(p.cmdline())
                if full:
                    m = p.memory_full_info()
                    pss += m.pss
                else:
                    m = p.memory_info()
                cpu = p.cpu_times()
            except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
                continue
            n += 1
            rss += m.rss
            peak = self.proc_peak.get(p.pid, ("", 0))[1]
            self.proc_peak[p.pid] = (self._roles[p.pid], max(peak, m.rss))
            self.cpu[p.pid] = cpu.user + cpu.system
        t = time.monotonic() - self.t0
        self.samples += 1
        self.timeline.append((t, n, rss, sum(self.cpu.values())))
        if rss > self.peak_rss:
            self.peak_rss, self.t_peak_rss = rss, t
        self.peak_pss = max(self.peak_pss, pss)
        self.peak_procs = max(self.peak_procs, n)

    def cpu_at(self, t: float) -> float:
        """CPU time [s] the tree had used by ``t`` [s after start] (last sample before)."""
        c = 0.0
        for ts, _, _, cpu in self.timeline:
            if ts > t:
                break
            c = cpu
        return c

    def _loop(self) -> None:
        while not self._stop.is_set():
            t = time.monotonic()
            self.sample()
            self._stop.wait(max(0.0, self.interval - (time.monotonic() - t)))

    def peaks(self, role: str) -> list[int]:
        return [b for r, b in self.proc_peak.values() if r == role]


# ----------------------------------------------------------------------------- the run


@dataclass
class LoadRun:
    """One ``fleet mission`` as processes: exit status, output, wall times, memory."""

    returncode: int | None
    stdout: str
    stderr: str
    mission: str
    log: Path
    wall_s: float  # [s] launch to the launcher's exit
    joined_s: float | None  # [s] launch to "all N robots joined" (every process up)
    sampler: TreeSampler
    leftover: list = field(default_factory=list)  # (pid, cmdline) still running afterwards
    base_end_s: float | None = None  # [s] launch to the base station's metrics table

    @property
    def base_said(self) -> str:
        """The base station's own lines (start, joined, why it aborted), stdout and stderr."""
        return "".join(line for line in (self.stdout + self.stderr).splitlines(keepends=True) if line.startswith("base station:"))

    @property
    def base_startup_s(self) -> float | None:
        m = re.search(r"all \d+ robots joined in ([0-9.]+) s", self.stdout)
        return float(m.group(1)) if m else None


def _kill_tree(proc: subprocess.Popen, grace: float = 20.0) -> None:
    """SIGINT the launcher (it stops its children in order), then SIGKILL what is left
    of its tree (its children also die with it: PR_SET_PDEATHSIG)."""
    try:
        kids = psutil.Process(proc.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        kids = []
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    for k in kids:
        try:
            k.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(kids, timeout=10)


def run_mission_processes(scn_path, log, *, algorithm: str = "dpa-fmm", seed: int = 0, timeout: float = 600.0, wall_limit: float | None = None, interval: float = 0.2, cwd=None) -> LoadRun:
    """``python -m fleet mission`` (one base station + one process per robot) under a
    memory sampler. ``timeout`` [s] is the mission's own wall-time limit (``--timeout``,
    the base station's loop); the whole run is stopped after ``wall_limit`` [s]
    (default ``timeout`` + 60). Every process is ended on the way out."""
    mission = f"load-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    rest = [str(scn_path), "-a", algorithm, "--log", str(log), "--mission", mission, "--seed", str(seed), "--timeout", str(timeout)]
    args = [sys.executable, "-m", "fleet", "mission", *rest]
    out, err = [], []
    joined = {}
    t0 = time.monotonic()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd)

    def read_out():
        for line in proc.stdout:
            if "robots joined in" in line and "t" not in joined:
                joined["t"] = time.monotonic() - t0
            if " s wall time" in line and "end" not in joined:
                joined["end"] = time.monotonic() - t0  # the base station's metrics table
            out.append(line)

    def read_err():
        for line in proc.stderr:
            err.append(line)

    readers = [threading.Thread(target=f, daemon=True) for f in (read_out, read_err)]
    for th in readers:
        th.start()
    sampler = TreeSampler(proc.pid, interval).start()
    try:
        proc.wait(timeout=timeout + 60 if wall_limit is None else wall_limit)
    except subprocess.TimeoutExpired:
        pass
    finally:
        wall = time.monotonic() - t0
        sampler.stop()
        _kill_tree(proc)
        for th in readers:
            th.join(5.0)
    # Robots see the stop tick and exit by themselves; give stragglers a moment.
    deadline = time.monotonic() + 10
    left = leftover_processes(mission)
    while left and time.monotonic() < deadline:
        time.sleep(0.2)
        left = leftover_processes(mission)
    for pid, _ in left:  # reported, then not left behind
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return LoadRun(proc.returncode, "".join(out), "".join(err), mission, Path(log), wall, joined.get("t"), sampler, left, joined.get("end"))


# ----------------------------------------------------------------------------- idle sessions

_IDLE_CHILD = r"""
import signal, sys
from fleet.transport import Bus, TransportConfig
star, port, me = sys.argv[1] == "star", int(sys.argv[2]), sys.argv[3]
if me == "base":
    cfg = TransportConfig(mode="router" if star else "peer", listen=(f"tcp/127.0.0.1:{port}",))
else:
    cfg = TransportConfig(mode="client" if star else "peer", connect=(f"tcp/127.0.0.1:{port}",))
with Bus(cfg) as b:  # the declarations of basestation/run.py and robot_agent/run.py
    for k in (["fleet/idle/robot/**"] if me == "base" else ["fleet/idle/base/**", "fleet/idle/robot/*/path", "fleet/idle/robot/*/obstacle"]):
        b.subscribe(k)
    b.watch_liveliness("fleet/idle/alive/*")
    b.token("fleet/idle/alive/" + me)
    print("up", flush=True)
    signal.sigwait([signal.SIGTERM])
"""


def idle_sessions(n: int, star: bool = False, settle: float = 8.0, measure: float = 10.0) -> dict:
    """CPU, sockets, threads and RSS of 1 + ``n`` Zenoh sessions, one per process, wired
    as a mission wires them (peers connecting to the base station's endpoint, or with
    ``star`` a router and its clients), doing nothing: the cost of the links alone."""
    from fleet.transport import free_port

    port = free_port()
    mode = "star" if star else "peer"
    procs = []
    try:
        procs.append(subprocess.Popen([sys.executable, "-c", _IDLE_CHILD, mode, str(port), "base"], stdout=subprocess.PIPE, text=True))
        procs[0].stdout.readline()
        procs += [subprocess.Popen([sys.executable, "-c", _IDLE_CHILD, mode, str(port), f"r{i}"], stdout=subprocess.PIPE, text=True) for i in range(n)]
        for p in procs[1:]:
            p.stdout.readline()
        time.sleep(settle)
        ps = [psutil.Process(p.pid) for p in procs]
        c0, t0 = sum(sum(p.cpu_times()[:2]) for p in ps), time.monotonic()
        time.sleep(measure)
        c1, dt = sum(sum(p.cpu_times()[:2]) for p in ps), time.monotonic() - t0
        return {
            "cores": (c1 - c0) / dt,
            "sockets": sum(len(p.net_connections("tcp")) for p in ps),
            "threads": sum(p.num_threads() for p in ps),
            "rss_mib": sum(p.memory_info().rss for p in ps) / MiB,
        }
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


# ----------------------------------------------------------------------------- the log


@dataclass
class LogCheck:
    """What the log holds, and what is missing from it (``problems``, empty when
    nothing was dropped)."""

    complete: bool = False
    n_messages: int = 0
    ticks: int = 0  # clock ticks 0..K: K + 1
    poses: int = 0
    rss: int = 0
    plans: int = 0
    paths: int = 0
    rounds: int = 0
    result: dict = field(default_factory=dict)
    events: list = field(default_factory=list)  # event types in log order
    problems: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def _ranges(ticks) -> str:
    """[3, 4, 5, 9] -> '3-5, 9' (at most 8 runs shown)."""
    runs = []
    for t in sorted(ticks):
        if runs and t == runs[-1][1] + 1:
            runs[-1][1] = t
        else:
            runs.append([t, t])
    s = ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in runs[:8])
    return s + (f", ... ({len(runs)} runs)" if len(runs) > 8 else "")


@dataclass
class _Tally:
    """What :func:`check_log` counts in one pass over the log's fleet messages."""

    clock: list[int] = field(default_factory=list)  # tick of each clock message, in log order
    stops: int = 0  # stop ticks
    pose: dict[str, list[int]] = field(default_factory=dict)  # robot -> ticks of its poses
    rss: dict[str, set[int]] = field(default_factory=dict)  # robot -> ticks of its RSS reports
    plans: dict[int, dict[str, int]] = field(default_factory=dict)  # seq -> robot -> number of legs
    paths: set[tuple[str, int, int]] = field(default_factory=set)  # (robot, seq, leg)
    lost: list[str] = field(default_factory=list)  # robots of robot_lost events


def _tally(lg, robots: list[str], c: LogCheck) -> _Tally:
    """Count the clock, pose, RSS, plan, path and event messages of ``lg``; a foreign key
    or a payload that is not JSON is one of ``c.problems``, the events go to ``c.events``."""
    from fleet.messages import MessageError, parse_key

    t = _Tally(pose={r: [] for r in robots}, rss={r: set() for r in robots})
    for m in lg.messages:
        if not m.topic.startswith("fleet/"):
            continue
        try:
            _, kind, who = parse_key(m.topic)
        except MessageError:
            c.problems.append(f"message on a foreign key {m.topic!r}")
            continue
        if kind not in ("clock", "pose", "rss", "plan", "path", "event"):
            continue
        try:
            obj = json.loads(m.data)
        except ValueError:
            c.problems.append(f"message on {m.topic} is not JSON")
            continue
        if kind == "clock":
            if obj["stop"]:
                t.stops += 1
            else:
                t.clock.append(int(obj["tick"]))
        elif kind == "pose" and who in t.pose:
            t.pose[who].append(int(obj["tick"]))
        elif kind == "rss" and who in t.rss:
            t.rss[who].add(int(obj["tick"]))
        elif kind == "plan":
            t.plans.setdefault(int(obj["seq"]), {})[obj["robot"]] = len(obj["legs"])
        elif kind == "path":
            t.paths.add((who, int(obj["seq"]), int(obj["leg"])))
        elif kind == "event":
            c.events.append(obj["type"])
            if obj["type"] == "robot_lost":
                t.lost.append(obj["robot"])
    return t


def _check_ticks(t: _Tally, robots: list[str], c: LogCheck) -> None:
    """The clock ticks 0..K once each, and every robot's poses and RSS reports on them."""
    p = c.problems
    K = max(t.clock, default=-1)
    want = set(range(K + 1))
    c.ticks = len(want)
    if t.clock != sorted(want):
        p.append(f"clock ticks are not 0..{K} once each in order (missing {_ranges(want - set(t.clock))})")
    for r in robots:
        got = t.pose[r]
        c.poses += len(got)
        c.rss += len(t.rss[r])
        if set(got) != want or len(got) != len(want):
            miss, extra = want - set(got), set(got) - want
            dup = len(got) - len(set(got))
            p.append(f"{r}: poses for {len(set(got))} of {len(want)} ticks (missing {_ranges(miss) or '-'}, extra {_ranges(extra) or '-'}, {dup} repeated)")
        miss = (want - {K}) - t.rss[r]  # the last tick's report may come after the end
        if miss:
            p.append(f"{r}: no RSS report for ticks {_ranges(miss)}")


def _check_plans(t: _Tally, robots: list[str], c: LogCheck) -> None:
    """Plan rounds 0..n, each with a plan for every robot, and a path for every leg."""
    p = c.problems
    c.rounds = len(t.plans)
    if sorted(t.plans) != list(range(len(t.plans))) or not t.plans:
        p.append(f"plan rounds {sorted(t.plans)} (want 0..{len(t.plans) - 1})")
    for seq, per in sorted(t.plans.items()):
        c.plans += len(per)
        if sorted(per) != sorted(robots):
            p.append(f"plan round {seq}: plans for {len(per)} of {len(robots)} robots (missing {sorted(set(robots) - set(per))})")
        for r, legs in per.items():
            c.paths += legs
            miss = [k for k in range(legs) if (r, seq, k) not in t.paths]
            if miss:
                p.append(f"{r}: no path for legs {miss} of plan {seq}")


def check_log(log, n_robots: int) -> LogCheck:
    """Check a mission log for completeness (see the module docstring). Pure but for
    one :func:`fleet.recording.read_log`; payloads are parsed as JSON (the base station
    validated every robot message it recorded when ``invalid_messages`` is 0)."""
    from fleet.recording import read_log

    lg = read_log(log)
    c = LogCheck(complete=lg.complete, n_messages=len(lg.messages))
    p = c.problems
    if not lg.complete:
        p.append(f"log incomplete: {lg.error}")
    c.result = dict(lg.metadata.get("fleet.result") or {})
    if not c.result:
        p.append("no fleet.result metadata (the mission did not finish)")
    elif c.result.get("invalid_messages") != "0":
        p.append(f"invalid_messages = {c.result.get('invalid_messages')}")
    robots = [f"r{i}" for i in range(n_robots)]
    t = _tally(lg, robots, c)
    if t.lost:
        p.append(f"robots lost: {t.lost}")
    if not c.events or c.events[0] != "mission_start" or c.events[-1] != "mission_done":
        p.append(f"events do not run mission_start ... mission_done: {c.events[:3]} ... {c.events[-3:]}")
    if t.stops != 1:
        p.append(f"{t.stops} stop ticks (want 1)")
    _check_ticks(t, robots, c)
    _check_plans(t, robots, c)
    return c


# ----------------------------------------------------------------------------- report


def figures(run: LoadRun, check: LogCheck, n_robots: int) -> list[tuple[str, str]]:
    """(label, value) rows of the figures of one run."""
    s = run.sampler
    robots = s.peaks("robot")
    base = s.peaks("base")
    res = check.result

    def sec(v):
        return "-" if v is None else f"{float(v):.1f} s"

    def cpu_row(a, b):
        if a is None or b is None or b <= a:
            return "-"
        c = s.cpu_at(b) - s.cpu_at(a)
        return f"{c:.0f} s in {b - a:.1f} s wall ({c / (b - a):.2f} cores busy)"

    rows = [
        ("robot processes", f"{len(robots)} (of {n_robots}); {s.peak_procs} processes in the tree at most"),
        ("Zenoh links", "star: base station router, robots its clients (fleet mission)"),
        ("exit status", str(run.returncode)),
        ("wall time, end to end", sec(run.wall_s)),
        ("launch -> all robots joined", sec(run.joined_s)),
        ("base station start-up wait (startup_s)", sec(res.get("startup_s", run.base_startup_s))),
        ("mission loop (wall_s)", sec(res.get("wall_s"))),
        ("clock ticks", f"{check.ticks} ({check.ticks / float(res['wall_s']):.1f} ticks/s)" if res.get("wall_s") else str(check.ticks)),
        ("CPU time, start-up (launch -> joined)", cpu_row(0.0, run.joined_s)),
        ("CPU time, joined -> base station done", cpu_row(run.joined_s, run.base_end_s)),
        ("CPU time, base station done -> exit", cpu_row(run.base_end_s, run.wall_s)),
        ("peak total RSS (summed over the tree)", f"{s.peak_rss / MiB:.0f} MiB at {s.t_peak_rss:.0f} s"),
        ("peak total PSS (shared pages once)", f"{s.peak_pss / MiB:.0f} MiB"),
        ("peak RSS per robot agent: max / median", f"{max(robots) / MiB:.0f} / {statistics.median(robots) / MiB:.0f} MiB" if robots else "-"),
        ("peak RSS of the base station", f"{max(base) / MiB:.0f} MiB" if base else "-"),
        ("metrics (fleet.result)", " ".join(f"{k} {res[k]}" for k in ("T", "R", "C_mean", "C_min", "d_tot") if k in res) or "-"),
        ("messages in the log", f"{check.n_messages} ({check.poses} poses, {check.rss} RSS, {check.plans} plans, {check.paths} paths, {check.rounds} plan rounds)"),
        ("nothing dropped from the log", "yes" if check.ok else f"NO: {len(check.problems)} problems"),
        ("processes left behind", str(len(run.leftover))),
    ]
    return rows


def table(rows) -> str:
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=50, help="robot processes (default 50)")
    ap.add_argument("--goals", type=int, help="goals of the generated office (default: as many as robots)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"office seed (default {DEFAULT_SEED})")
    ap.add_argument("-a", "--algorithm", default="dpa-fmm")
    ap.add_argument("--timeout", type=float, default=600.0, help="wall-time limit of the mission [s]")
    ap.add_argument("--keep", metavar="DIR", help="keep the scenario and the log in DIR")
    ap.add_argument("--idle-sessions", type=int, nargs="+", metavar="N", help="instead: the idle cost of 1 + N Zenoh sessions (peers, then router + clients)")
    argv = sys.argv[1:] if argv is None else argv
    a = ap.parse_args(argv)
    if a.idle_sessions:
        print("== idle Zenoh sessions, one per process, wired as a mission (nothing published)")
        for n in a.idle_sessions:
            for star in (False, True):
                r = idle_sessions(n, star)
                print(f"1 + {n:>3} {'router + clients' if star else 'peers':<16} {r['cores']:5.2f} cores busy  {r['sockets']:>5} TCP sockets  {r['threads']:>4} threads  RSS {r['rss_mib']:.0f} MiB")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(a.keep or tmp)
        d.mkdir(parents=True, exist_ok=True)
        scn_path = d / f"load-{a.robots}.yaml"
        scn = write_scenario(scn_path, a.robots, a.seed, a.goals)
        print(f"== load: {a.algorithm} mission, {len(scn.goals)} goals, {len(scn.robots)} robot processes (seed {a.seed}), {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} before")
        run = run_mission_processes(scn_path, d / f"load-{a.robots}.mcap", algorithm=a.algorithm, timeout=a.timeout)
        check = check_log(run.log, len(scn.robots)) if run.log.exists() else LogCheck(problems=["no log written"])
        print(table(figures(run, check, len(scn.robots))))
        for line in check.problems[:20]:
            print("  missing:", line)
        if run.returncode != 0:
            print(run.base_said, run.stderr[-2000:], sep="")
        if a.keep:
            print(f"log: {run.log}")
    return 0 if run.returncode == 0 and check.ok and not run.leftover else 1


if __name__ == "__main__":
    sys.exit(main())
