"""``fleet mission``: a whole mission as real OS processes on this machine.

One base-station process (the mission's Zenoh router) and one robot-agent process per
robot (its clients), talking only over Zenoh on loopback (a free port, multicast
scouting off); with a peer-mode ``--zenoh-config`` file, a static mesh of peers
(:func:`peer_mesh`). Children die with the
launcher (PR_SET_PDEATHSIG); Ctrl-C stops every child (SIGINT, then SIGKILL) and the
base station still closes its log.
"""

from __future__ import annotations

import ctypes
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from fleet.errors import FleetError
from fleet.interrupt import InterruptSignals
from fleet.live import foxglove_address
from fleet.messages import check_name
from fleet.names import ALGORITHMS, RECOVER_MODES, mission_name
from fleet.refit import RefitConfig
from fleet.scenario import Scenario, load_scenario
from fleet.transport import TransportConfig, free_port
from fleet_basestation.run import EXIT_ABORTED, EXIT_INTERRUPTED, EXIT_STEPPED_DOWN

__all__ = ["LaunchConfig", "check_launch", "launch", "launch_with_standby", "spawn_robot", "spawn_base", "spawn_router", "standby_foxglove", "standby_log", "stop_all", "wait_listening"]

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    # Linux: the child gets SIGKILL when the launcher dies, however it dies.
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass
    os.setpgrp()  # Ctrl-C reaches the launcher only; it stops the children in order


@dataclass(frozen=True)
class LaunchConfig:
    scenario: str
    algorithm: str = "dpa-fmm"
    log: str | None = None
    seed: int = 0
    mission: str | None = None
    timeout: float = 3600.0
    quiet_robots: bool = True
    zenoh_config: str | None = None  # a Zenoh JSON5 file for every process (auth, TLS)
    pace: float = 0.0  # simulated s per wall s (0: as fast as the robots report)
    stall_timeout: float = 30.0  # [s] without a pose or path before the base station aborts
    recover: str = "back"  # every robot's --recover
    peer_wait: float = 5.0  # every robot's --peer-wait [s]
    foxglove: str | None = None  # [HOST:]PORT: the base station serves a live view there
    refit: tuple = ()  # the base station's --refit options (empty: no refit)
    ros2: tuple = ()  # the base station's --ros2 options (empty: no ROS 2 view)
    standby: bool = False  # --standby: a standby base station beside the primary, and the router a process of its own


def one_blas_thread(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: this process's) with numpy's BLAS on one thread unless it says
    otherwise. The mission's processes share this machine's cores, and their arrays are
    small: OpenBLAS's thread pool, one thread a core in each of 30 processes, cost each
    robot ~80 ms of CPU at import and spins beside the others (a robot on its own
    computer, started by hand, keeps its environment)."""
    out = dict(os.environ if env is None else env)
    out.setdefault("OPENBLAS_NUM_THREADS", "1")  # (OpenMP left as it is: a routing solver may use it)
    return out


def spawn_base(cfg: LaunchConfig, port: int, mission: str, log: str, extra=(), client: bool = False) -> subprocess.Popen:
    # The base station is the mission's Zenoh router and the robots are its clients: a
    # star, as in the field with zenohd. (Robots as peers would also dial each other:
    # N^2 links whose keep-alives alone take a core at 50 robots.) ``client``: a client
    # of a router of its own (fleet mission --standby).
    net = ["--mode", "client", "--connect", f"tcp/127.0.0.1:{port}"] if client else ["--mode", "router", "--listen", f"tcp/127.0.0.1:{port}"]
    args = [sys.executable, "-m", "fleet_basestation", cfg.scenario, "--algorithm", cfg.algorithm, *net,
            "--mission", mission, "--log", log, "--seed", str(cfg.seed), "--timeout", str(cfg.timeout),
            "--pace", str(cfg.pace), "--stall-timeout", str(cfg.stall_timeout), *extra]
    return subprocess.Popen(args, preexec_fn=die_with_parent, env=one_blas_thread())


def spawn_robot(robot: str, port: int, mission: str, seed: int = 0, quiet: bool = True, extra=(), env=None) -> subprocess.Popen:
    """A robot-agent process; ``env``: its environment (default: this one's), BLAS on one
    thread unless it says otherwise (:func:`one_blas_thread`)."""
    args = [sys.executable, "-m", "fleet_robot_agent", "--id", robot, "--mode", "client", "--connect", f"tcp/127.0.0.1:{port}", "--mission", mission, "--seed", str(seed), *extra]
    return subprocess.Popen(args, preexec_fn=die_with_parent, stdout=subprocess.DEVNULL if quiet else None, env=one_blas_thread(env))


def wait_listening(port: int, proc: subprocess.Popen, timeout: float, host: str = "127.0.0.1") -> None:
    """Return once something accepts TCP connections on ``port`` (or ``proc`` exited)."""
    import socket

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.2)
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)


def stop_all(procs, grace: float = 5.0) -> None:
    """SIGINT every live child, wait up to ``grace`` seconds, then SIGKILL the rest."""
    for p in procs:
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


_REFIT_FLAGS = {"--refit-every": ("every_reports", int), "--refit-seconds": ("every_seconds", float), "--refit-min": ("min_los", int),
                "--refit-margin": ("margin", float)}


def _check_refit(args: tuple) -> None:
    """The base station's --refit options as ``LaunchConfig.refit`` holds them."""
    if not args:
        return
    if args[0] != "--refit" or len(args) % 2 != 1:
        raise FleetError(f"refit: expected ('--refit', [--refit-every K, --refit-seconds S, --refit-min M, --refit-margin Z]), got {args!r}")
    kw = {}
    for flag, text in zip(args[1::2], args[2::2]):
        if flag not in _REFIT_FLAGS:
            raise FleetError(f"refit: unknown option {flag!r} (allowed: {', '.join(_REFIT_FLAGS)})")
        field, kind = _REFIT_FLAGS[flag]
        try:
            kw[field] = kind(text)
        except ValueError:
            raise FleetError(f"{flag}: expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if "min_los" in kw:
        kw["min_nlos"] = kw["min_los"]
    try:
        RefitConfig(**kw)
    except FleetError as e:
        raise FleetError(f"--refit: {e}") from None


def _robot_extra(cfg: LaunchConfig, zc: tuple) -> tuple:
    """The options every robot process of a mission gets."""
    return (*zc, "--recover", cfg.recover, "--peer-wait", repr(cfg.peer_wait))


def config_mode(path: str) -> str:
    """The Zenoh mode a config file sets ("peer" when it sets none, Zenoh's default); a
    file Zenoh cannot read is a FleetError naming it."""
    mode = json.loads(TransportConfig(config_file=path).zenoh_config().get_json("mode"))
    return "peer" if mode is None else str(mode)


def peer_mesh(ports: list[int]) -> list[tuple[str, ...]]:
    """Each robot's ``--listen`` (a port of its own) and ``--connect`` (every other
    robot's) in a peer-mode mission: links gossip alone opens were seen never to come
    under load, and a ``connect`` endpoint is redialled until it answers (security.md,
    "A peer mesh")."""
    eps = [f"tcp/127.0.0.1:{p}" for p in ports]
    return [("--listen", eps[i], *(a for j, e in enumerate(eps) if j != i for a in ("--connect", e))) for i in range(len(eps))]


def check_launch(cfg: LaunchConfig) -> tuple[Scenario, str, str]:
    """(scenario, mission name, log path) of a mission, after checking everything the
    base station and the robots would refuse: a bad item is a :class:`FleetError` naming
    it, raised before any process starts. Without ``cfg.mission`` the mission is named
    after the scenario (``fleet.names.mission_name``: 'office.a' -> 'office-a-<pid>')."""
    if cfg.algorithm not in ALGORITHMS:
        raise FleetError(f"--algorithm: unknown planner {cfg.algorithm!r} (one of {', '.join(ALGORITHMS)})")
    if not math.isfinite(cfg.peer_wait) or cfg.peer_wait < 0:
        raise FleetError(f"--peer-wait: must be a finite number >= 0, got {cfg.peer_wait}")
    if cfg.recover not in RECOVER_MODES:
        raise FleetError(f"--recover: expected one of {', '.join(RECOVER_MODES)}, got {cfg.recover!r}")
    for what, v, low in (("--timeout", cfg.timeout, 0.0), ("--stall-timeout", cfg.stall_timeout, 0.0)):
        if not math.isfinite(v) or v <= low:
            raise FleetError(f"{what}: must be a finite number > 0, got {v}")
    if not math.isfinite(cfg.pace) or cfg.pace < 0:
        raise FleetError(f"--pace: must be a finite number >= 0, got {cfg.pace}")
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int):
        raise FleetError(f"--seed: expected an integer, got {cfg.seed!r}")
    if cfg.zenoh_config and not Path(cfg.zenoh_config).is_file():
        raise FleetError(f"{cfg.zenoh_config}: no such Zenoh config file")
    if cfg.zenoh_config:
        config_mode(cfg.zenoh_config)  # (readable by Zenoh)
    foxglove_address(cfg.foxglove)
    _check_refit(tuple(cfg.refit))
    scn = load_scenario(cfg.scenario)
    mission = cfg.mission if cfg.mission is not None else mission_name(scn.name, str(os.getpid()))
    check_name(mission, "mission name")
    log = cfg.log or str(Path("logs") / f"{mission}.mcap")
    if Path(log).exists():
        raise FleetError(f"{log}: already exists (logs are never overwritten)")
    if Path(log).parent.exists() and not Path(log).parent.is_dir():
        raise FleetError(f"{log}: {Path(log).parent} is not a directory")
    return scn, mission, log


def spawn_router(port: int, extra=()) -> subprocess.Popen:
    """``fleet router`` on loopback ``port``: the mission's network, a process of its own so
    that it outlives either base station."""
    args = [sys.executable, "-m", "fleet_tools.cli", "router", "--listen", f"tcp/127.0.0.1:{port}", *extra]
    return subprocess.Popen(args, preexec_fn=die_with_parent, stdout=subprocess.DEVNULL, env=one_blas_thread())


def standby_log(log: str) -> str:
    """The standby's log beside the primary's: ``x.mcap`` -> ``x-standby.mcap``."""
    p = Path(log)
    return str(p.with_name(p.stem + "-standby" + (p.suffix or ".mcap")))


def standby_foxglove(address: str) -> str:
    """The standby's live view (``--foxglove``) beside the primary's, on the next port:
    it serves the whole mission from the standby's own stream, so a viewer of it sees the
    takeover and what follows when the primary (and its view) are gone."""
    host, port = foxglove_address(address)
    return f"{host}:{port + 1 if port else 0}"


def launch_with_standby(cfg: LaunchConfig, scn, mission: str, log: str, zc=(), fg=()) -> int:
    """A router process, the primary and a standby base station (its clients), the robots.

    The mission's status is the primary's, or, once the primary died or stepped down, the
    standby's (which took over)."""
    port = free_port()
    slog = standby_log(log)
    common = zc + tuple(cfg.refit)
    with InterruptSignals():
        router = spawn_router(port, zc)
        procs = [router]
        base = standby = None
        robots: list[subprocess.Popen] = []
        try:
            wait_listening(port, router, timeout=60.0)
            sfg = ("--foxglove", standby_foxglove(cfg.foxglove)) if cfg.foxglove else ()
            standby = spawn_base(cfg, port, mission, slog, extra=(*common, *sfg, "--standby", "--quiet"), client=True)
            # Its log file exists once it can take a SIGUSR1 (the primary gone) and is
            # about to join; the primary waits for its token anyway (--expect-standby).
            deadline = time.monotonic() + 120.0
            while not Path(slog).exists() and standby.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
            base = spawn_base(cfg, port, mission, log, extra=(*common, *fg, *cfg.ros2, "--expect-standby"), client=True)
            procs += [standby, base]
            print(f"mission {mission}: router pid {router.pid} (tcp/127.0.0.1:{port}), primary base station pid {base.pid}, standby pid {standby.pid}",
                  file=sys.stderr, flush=True)
            robot_extra = _robot_extra(cfg, zc)
            robots = [spawn_robot(f"r{i}", port, mission, cfg.seed, cfg.quiet_robots, extra=robot_extra) for i in range(len(scn.robots))]
            procs += robots
            code = base.wait()
            if code < 0 and standby.poll() is None:
                standby.send_signal(signal.SIGUSR1)  # the primary is gone, even if it never got on the network
            if code < 0 or code == EXIT_STEPPED_DOWN:
                why = f"killed by signal {-code}" if code < 0 else "stepped down"
                print(f"mission {mission}: the primary base station was {why}; the standby carries on (log {slog})", file=sys.stderr, flush=True)
                code = standby.wait()
                if code < 0:
                    print(f"mission aborted: the standby base station was killed by signal {-code}; logs: {log}, {slog}", file=sys.stderr)
                    return EXIT_ABORTED
            else:
                try:
                    standby.wait(timeout=30.0)  # it ends with the primary's last message
                except subprocess.TimeoutExpired:
                    pass
        except KeyboardInterrupt:
            stop_all([p for p in (base, standby) if p is not None], grace=10.0)
            stop_all(robots)
            print("mission interrupted; logs:", log, slog, file=sys.stderr)
            return EXIT_INTERRUPTED
        finally:
            stop_all(procs)
    print(f"standby log: {slog}", file=sys.stderr)
    return code


def launch(cfg: LaunchConfig) -> int:
    scn, mission, log = check_launch(cfg)  # before any process starts
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    port = free_port()
    zc = ("--zenoh-config", cfg.zenoh_config) if cfg.zenoh_config else ()
    fg = ("--foxglove", cfg.foxglove) if cfg.foxglove else ()
    if cfg.standby:
        return launch_with_standby(cfg, scn, mission, log, zc, fg)
    # Ctrl-C and SIGTERM stop the mission in order, even where this process inherited
    # them ignored (started in a shell's background or under nohup); the children then
    # start with them at their default, not ignored.
    with InterruptSignals():
        base = spawn_base(cfg, port, mission, log, extra=zc + fg + tuple(cfg.refit) + tuple(cfg.ros2))
        robots: list[subprocess.Popen] = []
        procs = [base]
        try:
            # Robots that dial before the base station listens back off for seconds.
            wait_listening(port, base, timeout=120.0)
            n = len(scn.robots)
            mesh = peer_mesh([free_port() for _ in range(n)]) if cfg.zenoh_config and config_mode(cfg.zenoh_config) == "peer" else [()] * n
            robots = [spawn_robot(f"r{i}", port, mission, cfg.seed, cfg.quiet_robots, extra=_robot_extra(cfg, zc) + mesh[i]) for i in range(n)]
            procs += robots
            code = base.wait()
        except KeyboardInterrupt:
            stop_all([base], grace=10.0)
            stop_all(robots)
            print("mission interrupted; log:", log, file=sys.stderr)
            return EXIT_INTERRUPTED
        finally:
            stop_all(procs)
    if code < 0:  # the base station died of a signal: the mission did not end
        print(f"mission aborted: the base station was killed by signal {-code}; log (salvage it with fleet recover): {log}", file=sys.stderr)
        return EXIT_ABORTED
    return code
