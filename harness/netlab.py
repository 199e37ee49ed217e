"""A star of network namespaces on this machine: one "router" host in the middle and
one veth link from it to every other host, each link its own /30 subnet. Needs root
(``ip netns``, iproute2). Used by the multi-host tests and ``bench/faults.py``.

    with Star(["base", "r0", "r1", "obs"]) as net:
        net.router_ip("r1")      # the router's address on r1's link, e.g. 10.213.2.1
        net.exec_args("r1")      # ["ip", "netns", "exec", <ns>] to prefix a command with
        net.cut("r1"); net.restore("r1")   # link down / up on the router's side

Hosts whose name is ``None`` in ``root_hosts`` stay in the calling namespace (the test
itself), linked to the router like the others. Everything is deleted on exit, also
after a failure; namespaces left by a killed run are named ``fl<pid>-*`` and removed by
:func:`cleanup_stale`.
"""

from __future__ import annotations

import os
import shutil
import subprocess

__all__ = ["Star", "available", "cleanup_stale"]

def _subnet() -> str:
    # 10.X.k.0/30 per link; X from the pid, so that two labs at once (their links in the
    # calling namespace) do not share routes; under pytest-xdist the worker's number
    # picks X's parity, so the two workers of one run never share it.
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    parity = int(worker[2:]) % 2 if worker[2:].isdigit() else os.getpid() % 2
    return f"10.{100 + (os.getpid() % 75) * 2 + parity}"


def available() -> str | None:
    """None when namespaces can be made here, else why not."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2 ('ip') is not installed"
    return None


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")
    return r


def cleanup_stale() -> None:
    """Remove namespaces of earlier runs whose process is gone."""
    r = _ip("netns", "list", check=False)
    for line in r.stdout.splitlines():
        name = line.split()[0] if line.strip() else ""
        if name.startswith("fl") and "-" in name:
            pid = name[2:].split("-", 1)[0]
            if pid.isdigit() and not os.path.exists(f"/proc/{pid}"):
                _ip("netns", "del", name, check=False)


class Star:
    def __init__(self, hosts: list[str], root_hosts: tuple[str, ...] = ()):
        self.tag = f"fl{os.getpid()}"
        self.hosts = list(hosts)
        self.root_hosts = set(root_hosts)
        self.ns = {h: f"{self.tag}-{h}" for h in self.hosts if h not in self.root_hosts}
        self.router_ns = f"{self.tag}-router"
        self._made: list[str] = []
        self._root_links: list[str] = []

    # ------------------------------------------------------------- addresses
    def _k(self, host: str) -> int:
        return self.hosts.index(host) + 1

    def router_ip(self, host: str) -> str:
        return f"{_subnet()}.{self._k(host)}.1"

    def host_ip(self, host: str) -> str:
        return f"{_subnet()}.{self._k(host)}.2"

    def _rt_dev(self, host: str) -> str:
        return f"{self.tag[:8]}r{self._k(host)}"[:15]

    def _host_dev(self, host: str) -> str:
        return f"{self.tag[:8]}h{self._k(host)}"[:15]

    def exec_args(self, host: str) -> list[str]:
        """Command prefix that runs in ``host``'s namespace ("router" for the router)."""
        if host == "router":
            return ["ip", "netns", "exec", self.router_ns]
        if host in self.root_hosts:
            return []
        return ["ip", "netns", "exec", self.ns[host]]

    # ------------------------------------------------------------- links
    def cut(self, host: str) -> None:
        """The router's end of ``host``'s link goes down: nothing passes either way."""
        _ip("-n", self.router_ns, "link", "set", self._rt_dev(host), "down")

    def restore(self, host: str) -> None:
        _ip("-n", self.router_ns, "link", "set", self._rt_dev(host), "up")

    # ------------------------------------------------------------- life
    def __enter__(self) -> Star:
        cleanup_stale()
        try:
            self._add_ns(self.router_ns)
            for h in self.hosts:
                rt, hd = self._rt_dev(h), self._host_dev(h)
                _ip("link", "add", rt, "type", "veth", "peer", "name", hd)
                _ip("link", "set", rt, "netns", self.router_ns)
                _ip("-n", self.router_ns, "addr", "add", f"{self.router_ip(h)}/30", "dev", rt)
                _ip("-n", self.router_ns, "link", "set", rt, "up")
                if h in self.root_hosts:
                    self._root_links.append(hd)
                    _ip("addr", "add", f"{self.host_ip(h)}/30", "dev", hd)
                    _ip("link", "set", hd, "up")
                else:
                    self._add_ns(self.ns[h])
                    _ip("link", "set", hd, "netns", self.ns[h])
                    _ip("-n", self.ns[h], "addr", "add", f"{self.host_ip(h)}/30", "dev", hd)
                    _ip("-n", self.ns[h], "link", "set", hd, "up")
        except BaseException:
            self.close()
            raise
        return self

    def _add_ns(self, name: str) -> None:
        _ip("netns", "add", name)
        self._made.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def close(self) -> None:
        # Deleting a namespace deletes the veth ends in it, and with them their peers.
        for name in reversed(self._made):
            _ip("netns", "del", name, check=False)
        self._made.clear()
        for dev in self._root_links:
            _ip("link", "del", dev, check=False)
        self._root_links.clear()

    def __exit__(self, *exc):
        self.close()
