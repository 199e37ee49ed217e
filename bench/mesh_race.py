"""Why a robot's first messages wait for its peers' tokens (robot_agent/gate.py).

Zenoh peers in a mesh, as a ``--zenoh-config`` with ``mode: "peer"`` makes them: a base
station's session listening, two robots' sessions connected to it (and, by gossip, to
each other), then a third robot joins. As soon as the base station sees the new
robot's liveliness token (what starts a mission), the new robot puts one sample that
the first two subscribe to. Each run counts whether it reached them:

- ``base``: the put goes out once the base station sees the token (the robot agent
  before the gate);
- ``gate``: the put goes out once the new robot has also seen both peers' tokens (the
  gate's rule).

``--load N`` runs N busy processes meanwhile (the failure needs a loaded machine: CI
runs two test workers on two cores). Real Zenoh sessions on 127.0.0.1, in this process.

    python bench/mesh_race.py --runs 40 --load 3
"""

from __future__ import annotations

import argparse
import multiprocessing
import time

import zenoh

from fleet.transport import TransportConfig, free_port


def _config(listen: tuple[str, ...], connect: tuple[str, ...] = ()) -> zenoh.Config:
    """The project's peer-mode defaults (multicast off, 2 s lease; no listen given:
    tcp/127.0.0.1:<any>)."""
    return TransportConfig(mode="peer", listen=listen, connect=connect).zenoh_config()


def one_run(rule: str, timeout: float = 5.0) -> tuple[bool, bool]:
    """(the first robot got the put, the second got it)."""
    port = free_port()
    seen: set[tuple[str, str]] = set()
    got: dict[int, bool] = {}
    sessions, decls = [], []

    def watch(name: str, s) -> None:
        def cb(sample):
            if sample.kind == zenoh.SampleKind.PUT:
                seen.add((name, str(sample.key_expr)))
        decls.append(s.liveliness().declare_subscriber("race/*", cb, history=True))

    try:
        base = zenoh.open(_config((f"tcp/127.0.0.1:{port}",)))
        sessions.append(base)
        watch("base", base)
        for i in range(2):
            s = zenoh.open(_config((), (f"tcp/127.0.0.1:{port}",)))
            sessions.append(s)
            decls.append(s.declare_subscriber("data/**", lambda _s, i=i: got.__setitem__(i, True)))
            decls.append(s.liveliness().declare_token(f"race/r{i}"))
        time.sleep(0.5)  # the first two are linked
        new = zenoh.open(_config((), (f"tcp/127.0.0.1:{port}",)))
        sessions.append(new)
        watch("new", new)
        decls.append(new.liveliness().declare_token("race/r2"))
        need = {("base", "race/r2")} | ({("new", "race/r0"), ("new", "race/r1")} if rule == "gate" else set())
        deadline = time.monotonic() + timeout
        while not need <= seen and time.monotonic() < deadline:
            time.sleep(0.001)
        new.put("data/r2", b"first path")
        time.sleep(0.7)
        return got.get(0, False), got.get(1, False)
    finally:
        for d in decls:
            d.undeclare()
        for s in sessions:
            s.close()


def _burn(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=40, help="runs per rule (default 40)")
    ap.add_argument("--load", type=int, default=3, help="busy processes meanwhile (default 3)")
    args = ap.parse_args(argv)
    burners = [multiprocessing.Process(target=_burn, args=(3600.0,), daemon=True) for _ in range(args.load)]
    for b in burners:
        b.start()
    try:
        lost = {"base": 0, "gate": 0}
        for k in range(args.runs):  # the rules alternate, so both see the same load
            for rule in ("base", "gate"):
                a, b = one_run(rule)
                lost[rule] += (not a) + (not b)
            print(f"\r{k + 1}/{args.runs} runs", end="", flush=True)
        print()
        for rule, what in (("base", "once the base station sees the new robot"), ("gate", "once the new robot has seen every peer's token")):
            print(f"put {what}: {lost[rule]} of {2 * args.runs} deliveries lost")
    finally:
        for b in burners:
            b.terminate()


if __name__ == "__main__":
    main()
