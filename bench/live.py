"""Live-view write cost: what ``fleet.live.LiveView.write`` costs its caller (the base
station's loop) when the view cannot keep up, against a bare bounded queue.

Both sides put the same encoded ``fleet.Scenario`` message (the largest the base station
serves) ``--writes`` times into a queue of ``--queue`` slots and drop what does not fit;
the LiveView's server thread runs meanwhile (a real Foxglove WebSocket server on
127.0.0.1), serving what it takes off the queue. Baseline: ``queue.Queue.put_nowait`` with
the same copy of the payload, measured in the same run. Target: the write stays within a
few times the bare put (it never waits for the server); the ratio is printed.
(Was a wall-clock assertion in tests/test_live.py: 2 000 writes in < 0.5 s.)

Usage: python bench/live.py [--writes 2000] [--queue 4] [--repeat 5]
"""

from __future__ import annotations

import argparse
import queue
import statistics
import time

from fleet.generate import random_office
from fleet.live import LiveView
from fleet.messages import encode
from fleet.scenario import scenario_message_fields

TOPIC = "fleet/bench/base/scenario"


def payload() -> bytes:
    scn = random_office(3, 4)
    msg = dict(scenario_message_fields(scn), mission="bench", sim_time=0.0, signal=scn.signal.to_dict(), algorithm="dpa-fmm", seed=0)
    return encode("fleet.Scenario", msg)


def bare(data: bytes, writes: int, size: int) -> float:
    q: queue.Queue = queue.Queue(maxsize=size)
    dropped = 0
    t = time.perf_counter()
    for _ in range(writes):
        try:
            q.put_nowait((TOPIC, "fleet.Scenario", bytes(data), time.time_ns()))
        except queue.Full:
            dropped += 1
    return time.perf_counter() - t


def live(data: bytes, writes: int, size: int) -> tuple[float, int, int]:
    with LiveView("127.0.0.1", 0, queue_size=size) as view:
        t = time.perf_counter()
        for _ in range(writes):
            view.write(TOPIC, "fleet.Scenario", data, time.time_ns())
        elapsed = time.perf_counter() - t
    return elapsed, view.served, view.dropped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--writes", type=int, default=2000)
    ap.add_argument("--queue", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    data = payload()
    b, v = [], []
    for _ in range(a.repeat):
        b.append(bare(data, a.writes, a.queue))
        elapsed, served, dropped = live(data, a.writes, a.queue)
        assert served + dropped == a.writes, (served, dropped)
        v.append(elapsed)
    mb, mv = statistics.median(b), statistics.median(v)
    print(f"{a.writes} writes of a {len(data)}-byte message into a {a.queue}-slot queue, median of {a.repeat} (shared machine: compare ratios, not seconds)")
    print(f"  bare queue.put_nowait   {mb * 1e6 / a.writes:8.2f} us/write  1.00 x")
    print(f"  LiveView.write          {mv * 1e6 / a.writes:8.2f} us/write  {mv / mb:.2f} x the bare put (last run: {served} served, {dropped} dropped)")


if __name__ == "__main__":
    main()
