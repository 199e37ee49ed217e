"""Message codec benchmarks (figures printed; ratios against baselines measured in this run).

The baseline for moving fleet/messages.py to msgspec (issue 23, item 3).

- codec: one pose message (``foxglove.PoseInFrame`` as a robot publishes it, a 4-point
  trail) and one clock message, each call's CPU time in batches (interleaved), median:
  decode + validate to a dict (``fleet.messages.decode``, what the processes call on
  every message), to a typed record (``PoseMsg.decode``), and encode (validated) from a
  record and from a dict; against ``json.loads`` / ``json.dumps`` of the same object.
  Target: decode and validate a pose in <= 5 us.
- round trip base -> robot -> base on loopback (two Zenoh sessions in one process):
  bare zenoh-python ping-pong with raw bytes, the project's Bus with raw bytes, and the
  Bus with encode / validate / decode of a clock out and a pose back (bench/mission.py's
  ping-pongs), in interleaved rounds, medians over all pings of each.
  Targets: <= 1.2 x the Bus with raw bytes, <= 1.5 x bare zenoh-python.

Usage: python bench/codec.py [--pings 1000] [--rounds 3] [--batch 2000]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from mission import _pingpong_bare, _pingpong_fleet  # noqa: E402  (bench/mission.py)

from fleet.messages import Pose3D, PoseMsg, Timestamp, decode, encode, key_for  # noqa: E402


def _per_call(fs: dict[str, Callable[[], object]], batch: int, batches: int = 15) -> dict[str, float]:
    """Per function: the median over ``batches`` of the mean CPU time [s] (this thread's,
    so that other processes on a loaded machine do not count) of one call in a batch of
    ``batch``; the functions' batches interleaved."""
    ts: dict[str, list[float]] = {k: [] for k in fs}
    for f in fs.values():
        f()
    for _ in range(batches):
        for name, f in fs.items():
            t = time.thread_time()
            for _ in range(batch):
                f()
            ts[name].append((time.thread_time() - t) / batch)
    return {k: statistics.median(v) for k, v in ts.items()}


def pose_record() -> PoseMsg:
    """A pose as robot_agent publishes it every tick (robot_agent/node.py _pose_msg)."""
    t = 12.5
    return PoseMsg(
        timestamp=Timestamp.of(t), frame_id="map", pose=Pose3D.planar(13.25, 7.5), mission="bench", robot="r3",
        tick=25, sim_time=t, state="moving", trail=tuple((t - 0.5 + 0.125 * k, 13.0 + 0.0625 * k, 7.5) for k in range(4)),
        recover="back",
    )


def bench_codec(batch: int) -> None:
    print(f"== codec: one message, CPU time of one call, median of interleaved batches of {batch}")
    pose = pose_record()
    pose_key = pose.key()
    pose_bytes = pose.encode()
    pose_dict = pose.to_dict()
    clock_key = key_for("bench", "clock")  # fleet.Clock has no record class
    clock_bytes = encode("fleet.Clock", {"mission": "bench", "tick": 25, "sim_time": 12.5, "dt": 0.5, "stop": False})
    t = _per_call({
        "loads": lambda: json.loads(pose_bytes),
        "dumps": lambda: json.dumps(pose_dict, separators=(",", ":")).encode(),
        "clock loads": lambda: json.loads(clock_bytes),
        "decode": lambda: decode(pose_key, pose_bytes),
        "record": lambda: PoseMsg.decode(pose_bytes, pose_key),
        "encode record": pose.encode,
        "encode dict": lambda: encode(PoseMsg.SCHEMA, pose_dict),
        "clock": lambda: decode(clock_key, clock_bytes),
    }, batch)
    loads, dumps = t["loads"], t["dumps"]
    rows = [
        ("pose", "decode + validate -> dict (fleet.messages.decode)", t["decode"], loads, "<= 5 us"),
        ("pose", "decode + validate -> record (PoseMsg.decode)", t["record"], loads, ""),
        ("pose", "encode + validate <- record (PoseMsg.encode)", t["encode record"], dumps, ""),
        ("pose", "encode + validate <- dict (fleet.messages.encode)", t["encode dict"], dumps, ""),
        ("clock", "decode + validate -> dict", t["clock"], t["clock loads"], ""),
    ]
    print(f"pose: {len(pose_bytes)} bytes; json.loads {loads * 1e6:.2f} us, json.dumps {dumps * 1e6:.2f} us (the x columns' baselines)")
    print(f"{'message':>7}  {'operation':<50} {'us':>7} {'x json':>7}  target")
    for msg, op, s, base, target in rows:
        met = "" if not target else ("  met" if s * 1e6 <= 5.0 else "  missed")
        print(f"{msg:>7}  {op:<50} {s * 1e6:>7.2f} {s / base:>7.1f}  {target}{met}")


def bench_roundtrip(pings: int, rounds: int) -> None:
    from fleet.transport import free_port

    print(f"== round trip base -> robot -> base (loopback, two sessions in one process), {rounds} interleaved rounds of {pings}")
    runs = {
        "bare zenoh-python ping-pong (FIFO handlers, raw bytes)": lambda: _pingpong_bare(free_port(), pings),
        "fleet Bus, raw bytes": lambda: _pingpong_fleet(free_port(), pings, codec=False),
        "fleet Bus + encode/validate/decode (clock out, pose back)": lambda: _pingpong_fleet(free_port(), pings, codec=True),
    }
    ts: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(rounds):
        for name, f in runs.items():
            ts[name] += f()
    bare, bus, ours = (statistics.median(v) for v in ts.values())
    for (name, v), m in zip(ts.items(), (bare, bus, ours)):
        print(f"{name:<58} median {m * 1e6:6.0f} us  ({len(v)} pings)")
    print(f"codec round trip = {ours / bus:.2f} x the Bus with raw bytes (target <= 1.2), "
          f"{ours / bare:.2f} x bare zenoh-python (target <= 1.5); Bus raw = {bus / bare:.2f} x bare")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pings", type=int, default=1000, help="round trips per round (default 1000)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of the three round trips (default 3)")
    ap.add_argument("--batch", type=int, default=2000, help="calls per timed batch in the codec figures (default 2000)")
    a = ap.parse_args()
    bench_codec(a.batch)
    bench_roundtrip(a.pings, a.rounds)


if __name__ == "__main__":
    main()
