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
