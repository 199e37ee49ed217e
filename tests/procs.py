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
