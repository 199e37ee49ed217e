"""Process helpers shared by the tests that run real processes."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess

import psutil

__all__ = ["reap", "processes_named"]


def reap(procs) -> None:
    """Kill every process of ``procs`` still running (stopped ones too) and wait for it."""
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.kill()
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGCONT)
    for p in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=10)


def processes_named(text: str) -> list[tuple[int, str]]:
    """Live (non-zombie) processes whose command line contains ``text``."""
    out = []
    for pr in psutil.process_iter(["pid", "cmdline", "status"]):
        try:
            if pr.info["status"] == psutil.STATUS_ZOMBIE:
                continue
            cmd = " ".join(pr.info["cmdline"] or ())
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        if text in cmd and pr.info["pid"] != os.getpid():
            out.append((pr.info["pid"], cmd))
    return out


def wait_listening(port: int, proc, timeout: float, host: str = "127.0.0.1") -> None:
    """Until something accepts TCP connections on ``host:port``; fails when ``proc``
    ends first or after ``timeout`` s (a Zenoh session that dials before its listener
    is up retries only after a back-off of seconds)."""
    import socket
    import time

    deadline = time.monotonic() + timeout
    while True:
        assert proc.poll() is None, f"{proc.args[:4]} ended with {proc.returncode} during start-up"
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            assert time.monotonic() < deadline, f"nothing listens on {host}:{port} after {timeout} s"
            time.sleep(0.05)


def wait_scenario(bus, mission: str, timeout: float, alive=()) -> bytes:
    """Until the mission's base station answers the scenario query over ``bus``."""
    import time

    from fleet.messages import key_for

    deadline = time.monotonic() + timeout
    while True:
        data = bus.query(key_for(mission, "scenario"), timeout=0.5)
        if data is not None:
            return data
        assert time.monotonic() < deadline, f"the base station of {mission} did not answer within {timeout} s"
        assert all(p.poll() is None for p in alive), "a process ended during start-up"


class Watch:
    """A passive Zenoh session on a mission (no liveliness token) that keeps what it
    sees on ``fleet/<mission>/<keys>``: the latest clock time and the robots the base
    station declared lost, to know how far the mission really is."""

    def __init__(self, endpoint: str, mission: str, keys: str = "base/**", mode: str = "peer"):
        from fleet.transport import Bus, TransportConfig

        self.mission, self.keys = mission, keys
        self.bus = Bus(TransportConfig(mode=mode, connect=(endpoint,)))
        self.seen: list[tuple[int, str, bytes]] = []  # (recv_ns, key, payload)
        self.sim_time = -1.0
        self.lost_robots: set[str] = set()

    def __enter__(self) -> Watch:
        self.bus.__enter__()
        self.bus.subscribe(f"fleet/{self.mission}/{self.keys}")
        return self

    def __exit__(self, *exc):
        self.bus.close()

    def wait_connected(self, timeout: float, alive=()) -> None:
        """Until the base station answers the scenario query (so the link is up and the
        subscription declared on it)."""
        wait_scenario(self.bus, self.mission, timeout, alive)

    def pump(self, timeout: float) -> None:
        from fleet.messages import decode

        item = self.bus.get(timeout)
        while item is not None:
            self.seen.append((item.recv_ns, item.key, item.payload))
            if item.key.endswith("/base/clock"):
                self.sim_time = max(self.sim_time, decode(item.key, item.payload)["sim_time"])
            elif item.key.endswith("/base/event"):
                ev = decode(item.key, item.payload)
                if ev["type"] == "robot_lost":
                    self.lost_robots.add(ev["robot"])
            item = self.bus.get(0.0)

    def wait_for(self, cond, timeout: float, alive, what: str) -> None:
        """Pump until ``cond()``; fail after ``timeout`` s or when a process of ``alive`` ends."""
        import time

        deadline = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < deadline, f"{what}: not within {timeout:g} s"
            assert all(p.poll() is None for p in alive), f"{what}: processes ended first"
            self.pump(0.05)

    def wait_sim_time(self, t: float, timeout: float, alive=()) -> float:
        """Wait until a clock tick with sim_time >= t is out; fail on timeout or when a
        process of ``alive`` ends first."""
        import time

        deadline = time.monotonic() + timeout
        while self.sim_time < t:
            assert time.monotonic() < deadline, f"no clock tick with sim_time >= {t} within {timeout} s (last {self.sim_time})"
            dead = [p.args[2:5] for p in alive if p.poll() is not None]
            assert not dead, f"processes ended before the mission reached t = {t} s: {dead}"
            self.pump(0.05)
        return self.sim_time
