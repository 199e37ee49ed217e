"""Multi-host missions and faults, with real processes in network namespaces.

The base station, a Zenoh router (``fleet router``, standing in for zenohd) and every
robot run in network namespaces of their own, joined by veth pairs; base station and
robots are Zenoh clients of the router. Each fault of ``harness/faultlab.py`` is
injected once (seed 0; issue 11's early losses under each paper planner) at a random
time of the mission: a robot killed (``kill -9``), hung (SIGSTOP), its link cut for
good, its link cut and restored (the robot rejoins), the base station killed. Each run
checks: detection within the lease, the fault in the log, the mission replanned and
completed, no message seen on the network missing from the log, no process left
behind. The figures table of docs/robustness.md comes from ``python bench/faults.py``
(the same harness, more seeds).

Needs root (network namespaces); CI runs as root. Marked slow.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest

from harness import netlab
from harness.faultlab import FAULTS, LEASE_S, run_fault

SEEDS = (0,)  # each fault kind once, at the time seed 0 draws; bench/faults.py --seeds N runs more

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(netlab.available() is not None, reason=str(netlab.available())),
]


def test_star_network_links_cut_and_restore(tmp_path):
    """The lab itself: hosts reach the router only over their own link; a cut link
    carries nothing, a restored one carries again."""

    probe = "import socket,sys; s=socket.socket(); s.settimeout(1.0); sys.exit(s.connect_ex((sys.argv[1], int(sys.argv[2]))))"
    with netlab.Star(["a", "b", "obs"], root_hosts=("obs",)) as net:
        srv = subprocess.Popen(net.exec_args("router") + [sys.executable, "-c", "import socket,time; s=socket.socket(); s.bind(('0.0.0.0', 7001)); s.listen(); time.sleep(30)"])
        try:
            def reach(host, ip):
                return subprocess.run(net.exec_args(host) + [sys.executable, "-c", probe, ip, "7001"], timeout=10).returncode == 0

            deadline = time.monotonic() + 10
            while not reach("a", net.router_ip("a")):
                assert time.monotonic() < deadline, "the router host is not reachable from a"
            assert reach("b", net.router_ip("b"))
            assert not reach("a", net.router_ip("b")), "a reaches the router over b's link"
            net.cut("a")
            assert not reach("a", net.router_ip("a"))
            assert reach("b", net.router_ip("b"))
            net.restore("a")
            assert reach("a", net.router_ip("a"))
            # the test's own namespace reaches the router over the obs link
            with socket.create_connection((net.router_ip("obs"), 7001), timeout=2):
                pass
        finally:
            srv.kill()
            srv.wait()
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert net.tag not in out, out


# Issue 11's faults: every paper planner once for a robot lost before the first visit
# (the planner of the seed: kill-early fmm and dp-fmm, cut-early ca-fmm and dpa-fmm; on
# loopback tests/test_lost.py kills one early under fmm and chain-vrp), two robots at
# once once (and on loopback), the recovery once. The other faults once each (SEEDS).
ISSUE11 = {"kill-early": (0, 2), "cut-early": (1, 3), "kill-two": (0,), "shadow-cut": (0,)}
CASES = [(f, s) for f in FAULTS for s in ISSUE11.get(f, SEEDS)]


@pytest.mark.parametrize("fault,seed", CASES)
def test_fault_on_a_multi_host_mission(tmp_path, fault, seed):
    r = run_fault(fault, seed, tmp_path)
    story = "\n".join(f"  {typ} {who or ''} {d[:120]}" for _, typ, who, d in r.events)
    assert not r.left_behind, r.left_behind
    assert r.detect_s is not None, f"{fault} of {r.victim} never detected\n{story}"
    # killed: the TCP connection closes at once; hung or cut: the link lease runs out
    bound = 1.0 if fault in ("kill", "kill-restart") else LEASE_S + 1.5
    assert 0.0 <= r.detect_s < bound, f"detected after {r.detect_s:.3f} s (bound {bound} s)\n{story}"
    assert r.lost == 0, f"{r.lost} of {r.observed} messages seen on the network are not in the log"
    assert r.observed > 0
    if fault == "base-kill":
        assert all(c == 4 for c in r.robot_codes.values()), r.robot_codes
        assert not r.log_complete  # salvaged, not closed
        return
    # 0: every goal visited; 5: goals left, named in mission_done (none but the shadowed goal here)
    assert r.base_code == (5 if r.unserved else 0), f"base station exit {r.base_code}: {r.outcome}\n{story}"
    assert r.log_complete
    assert r.completed, f"{r.outcome}\n{story}"
    if fault != "shadow-cut":  # (the shadowed goal is served once the wall is known, or named unservable)
        assert r.unserved == [], f"{r.outcome}\n{story}"
    types = [(typ, who) for _, typ, who, _ in r.events]
    victims = r.victim.split(",")
    for v in victims:
        assert ("robot_lost", v) in types, story
    i = min(types.index(("robot_lost", v)) for v in victims)
    assert any(typ == "replan" for typ, _ in types[i:]), "no replan after the loss"
    if r.algorithm != "dpa-fmm" and fault in ("kill-early", "cut-early", "kill-two"):
        assert any(typ == "replan" and "dpa-fmm clustering" in d for _, typ, _, d in r.events), story
    assert types[-1][0] == "mission_done"
    others = {k: c for k, c in r.robot_codes.items() if k not in victims}
    assert set(others.values()) == {0}, r.robot_codes
    if fault == "cut-restore":
        assert ("robot_rejoined", r.victim) in types[i:], story
        assert r.rejoin_s is not None and r.rejoin_s < 15.0, r.rejoin_s
        assert r.robot_codes[r.victim] == 0, r.robot_codes  # it finished the mission
    elif fault == "kill-restart":
        assert ("robot_rejoined", r.victim) in types[i:], story
        assert r.rejoin_s is not None and r.rejoin_s < 30.0, r.rejoin_s  # includes the new process's start-up
        assert r.robot_codes[r.victim] == 0, r.robot_codes  # the new process finished the mission
    elif fault in ("cut", "cut-early"):
        assert r.robot_codes[r.victim] == 4, r.robot_codes  # it gave up waiting for the base
    elif fault in ("kill", "kill-early", "kill-two"):
        assert all(r.robot_codes[v] == -9 for v in victims), r.robot_codes
    elif fault == "shadow-cut":
        # it drove back, its link came back: back within the lease plus the drive
        assert r.recoveries >= 1 and ("recovery", r.victim) in types, story
        assert r.back_s is not None and r.back_s < LEASE_S + 0.5 + r.drive_s, (r.back_s, r.drive_s)
        assert r.robot_codes[r.victim] in (0, 4), r.robot_codes

