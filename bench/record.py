"""MCAP record-rate benchmark: fleet.recording.Recorder against the bare mcap Writer.

Same payloads (encoded fleet pose messages, about 300 bytes), same topics (one per
robot), same run, to files in a temporary directory; the time includes writing the
summary and closing the file. Rows:
- bare Writer, mcap defaults (1 MiB zstd chunks, no crash bound);
- bare Writer with the Recorder's chunking (same chunk size and compression);
- Recorder (its defaults: small chunks, 0.5 s flush timer, lock, channel lookup).
Target: Recorder >= 0.5 x the bare Writer with the same chunking.

Usage: python bench/record.py [--messages 200000] [--robots 10] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time

from mcap.writer import CompressionType, Writer

from fleet.messages import encode, key_for, schema_json, timestamp
from fleet.recording import DEFAULT_CHUNK_SIZE, Recorder, read_log

SCHEMA = "foxglove.PoseInFrame"


def payloads(n: int, robots: int) -> list[tuple[str, bytes, int]]:
    keys = [key_for("bench", "pose", f"r{i}") for i in range(robots)]
    out = []
    t0 = 1_700_000_000_000_000_000
    for i in range(n):
        r = i % robots
        t = 0.1 * (i // robots)
        x, y = 10.0 + 0.013 * i % 50, 5.0 + 0.007 * i % 40
        obj = {
            "timestamp": timestamp(t),
            "frame_id": "map",
            "pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "mission": "bench",
            "robot": f"r{r}",
            "tick": i // robots,
            "sim_time": t,
            "state": "moving",
            "trail": [[round(max(0.0, t - 0.05), 3), round(x - 0.02, 3), round(y, 3)], [round(t, 3), round(x, 3), round(y, 3)]],
        }
        # encode() validates (about 0.3 ms with jsonschema): check every 1000th, dump the rest
        data = encode(SCHEMA, obj) if i % 1000 == 0 else json.dumps(obj, separators=(",", ":")).encode()
        out.append((keys[r], data, t0 + i * 1000))
    return out


def bare(path: str, msgs, **kw) -> float:
    t = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, **kw)
        w.start()
        sid = w.register_schema(SCHEMA, "jsonschema", schema_json(SCHEMA))
        channels: dict[str, int] = {}
        for topic, data, lt in msgs:
            cid = channels.get(topic)
            if cid is None:
                cid = channels[topic] = w.register_channel(topic, "json", sid)
            w.add_message(channel_id=cid, log_time=lt, data=data, publish_time=lt)
        w.finish()
    return time.perf_counter() - t


def recorder(path: str, msgs) -> float:
    t = time.perf_counter()
    with Recorder(path, overwrite=True) as rec:
        write = rec.write
        for topic, data, lt in msgs:
            write(topic, SCHEMA, data, lt)
    return time.perf_counter() - t


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=200_000)
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    msgs = payloads(a.messages, a.robots)
    size = statistics.mean(len(m[1]) for m in msgs)
    print(f"{a.messages} messages, {a.robots} topics, mean payload {size:.0f} B")
    rows = {
        "bare Writer, mcap defaults (1 MiB zstd)": lambda p: bare(p, msgs),
        f"bare Writer, {DEFAULT_CHUNK_SIZE // 1024} KiB zstd chunks": lambda p: bare(
            p, msgs, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD
        ),
        "Recorder (defaults)": lambda p: recorder(p, msgs),
    }
    rates: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as d:
        for name, fn in rows.items():
            path = os.path.join(d, "bench.mcap")
            ts = []
            for _ in range(a.repeat):
                ts.append(fn(path))
            rates[name] = a.messages / statistics.median(ts)
            mib = os.path.getsize(path) / 2**20
            print(f"{name:45s} {rates[name]:10.0f} msg/s  {mib:7.1f} MiB")
        t = time.perf_counter()
        log = read_log(path)
        dt = time.perf_counter() - t
        assert log.complete and len(log.messages) == a.messages
        print(f"{'read_log (indexed) of the Recorder file':45s} {a.messages / dt:10.0f} msg/s")
    names = list(rates)
    print(f"Recorder / bare (same chunking): {rates[names[2]] / rates[names[1]]:.2f}x  (target >= 0.5x)")
    print(f"Recorder / bare (mcap defaults): {rates[names[2]] / rates[names[0]]:.2f}x")


if __name__ == "__main__":
    main()
