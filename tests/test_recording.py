"""MCAP recording: round trip through the index, refused schema changes, salvage of
truncated and damaged files (an exact prefix, never a corrupt message, never an
unexpected exception), recover(), the flush timer, and a real kill -9 of a recorder."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from mcap.reader import make_reader

from fleet.errors import FleetError
from fleet.messages import MessageError, encode, key_for, schema_json, timestamp
from fleet.recording import LogError, Recorder, iter_log, read_log, recover

MISSION = "m1"
T0 = 1_700_000_000_000_000_000


def _clock(i):
    return key_for(MISSION, "clock"), "fleet.Clock", encode(
        "fleet.Clock", {"mission": MISSION, "tick": i, "sim_time": i * 0.5, "dt": 0.5, "stop": False}
    )


def _pose(i, robot):
    obj = {
        "timestamp": timestamp(i * 0.5), "frame_id": "map",
        "pose": {"position": {"x": i * 0.1, "y": 2.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "mission": MISSION, "robot": robot, "tick": i, "sim_time": i * 0.5, "state": "moving",
        "trail": [[i * 0.5, i * 0.1, 2.0]],
    }
    return key_for(MISSION, "pose", robot), "foxglove.PoseInFrame", encode("foxglove.PoseInFrame", obj)


def _rss(i, robot):
    obj = {"mission": MISSION, "robot": robot, "tick": i, "sim_time": i * 0.5, "position": [i * 0.1, 2.0],
           "measurements": [{"peer": "base", "position": [0.0, 0.0], "rss_dbm": -40.0 - i % 30}]}
    return key_for(MISSION, "rss", robot), "fleet.RssReport", encode("fleet.RssReport", obj)


def make_messages(n):
    """[(topic, schema, payload, log_time, publish_time)] on 5 topics, log times increasing."""
    out = []
    for i in range(n):
        k = i % 5
        topic, schema, data = _clock(i) if k == 0 else _pose(i, f"r{k % 2}") if k < 3 else _rss(i, f"r{k % 2}")
        out.append((topic, schema, data, T0 + i * 1_000_000, T0 + i * 1_000_000 - 500))
    return out


def record(path, msgs, metadata=None, **kw):
    with Recorder(path, **kw) as rec:
        for name, md in (metadata or {}).items():
            rec.add_metadata(name, md)
        for topic, schema, data, lt, pt in msgs:
            rec.write(topic, schema, data, lt, pt)
        assert rec.messages_written == len(msgs)
    return path


def as_tuples(messages):
    return [(m.topic, m.schema_name, m.data, m.log_time_ns, m.publish_time_ns) for m in messages]


META = {"scenario": {"name": "office-a", "seed": "3"}, "signal": {"gamma_dbm": "-70.0"}}


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """A closed log with many small chunks (so cut points fall in every kind of record)."""
    msgs = make_messages(300)
    path = tmp_path_factory.mktemp("log") / "small.mcap"
    record(path, msgs, META, chunk_size=2048)
    return path, msgs


def test_round_trip_through_the_index(tmp_path):
    msgs = make_messages(1000)
    path = record(tmp_path / "a.mcap", msgs, META)
    log = read_log(path)
    assert log.complete and log.error is None
    assert log.bytes_salvaged == log.file_size == path.stat().st_size
    assert as_tuples(log.messages) == msgs
    assert log.metadata == META
    assert set(log.schemas) == {"fleet.Clock", "foxglove.PoseInFrame", "fleet.RssReport"}
    for name, info in log.schemas.items():
        assert info.encoding == "jsonschema" and info.data == schema_json(name)
    assert log.topics == sorted({m[0] for m in msgs})
    assert log.messages[1].obj == json.loads(msgs[1][2])
    assert log.messages[1].decoded() == json.loads(msgs[1][2])
    assert as_tuples(iter_log(path)) == msgs

    with open(path, "rb") as f:  # a complete, indexed MCAP for any reader
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 1000
        assert len(summary.chunk_indexes) >= 1 and len(summary.channels) == 5
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        assert reader.get_header().library.startswith("fleet")
        assert [m.data for _, _, m in reader.iter_messages()] == [m[2] for m in msgs]


def test_schema_change_on_a_topic_is_refused(tmp_path):
    path = tmp_path / "s.mcap"
    topic, schema, data = _clock(0)
    with Recorder(path) as rec:
        rec.write(topic, schema, data, T0)
        with pytest.raises(MessageError, match="fleet/m1/base/clock") as ei:
            rec.write(topic, "fleet.Event", b"{}", T0 + 1)
        assert isinstance(ei.value, ValueError) and "fleet.Event" in str(ei.value)
        with pytest.raises(MessageError, match="unknown schema"):
            rec.write("other/topic", "fleet.Nope", b"{}", T0 + 2)
        with pytest.raises(MessageError):
            rec.write(topic, schema, "not bytes", T0 + 3)
        with pytest.raises(MessageError):
            rec.write(topic, schema, data, -1)
        with pytest.raises(MessageError):
            rec.write(topic, schema, data, 1.5)
        rec.write(topic, schema, data, T0 + 4)
        assert rec.messages_written == 2
    log = read_log(path)
    assert log.complete and [m.log_time_ns for m in log.messages] == [T0, T0 + 4]


def test_recorder_refuses_existing_files_and_use_after_close(tmp_path):
    path = record(tmp_path / "x.mcap", make_messages(3))
    with pytest.raises(LogError, match="already exists"):
        Recorder(path)
    rec = Recorder(path, overwrite=True)
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(LogError, match="closed"):
        rec.write(*make_messages(1)[0])
    assert read_log(path).complete and read_log(path).messages == []
    with pytest.raises(ValueError):
        Recorder(tmp_path / "y.mcap", flush_interval=0)


def test_concurrent_writers(tmp_path):
    path = tmp_path / "c.mcap"
    msgs = make_messages(4000)
    with Recorder(path, chunk_size=4096) as rec:
        def run(part):
            for m in part:
                rec.write(*m)
        threads = [threading.Thread(target=run, args=(msgs[i::4],)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    log = read_log(path)
    assert log.complete and sorted(as_tuples(log.messages), key=lambda m: m[3]) == msgs
    for i in range(4):  # each thread's messages keep their order
        mine = set(m[3] for m in msgs[i::4])
        assert [m for m in as_tuples(log.messages) if m[3] in mine] == msgs[i::4]


def _cut(src, dst, n):
    with open(src, "rb") as f:
        data = f.read(n)
    with open(dst, "wb") as f:
        f.write(data)
    return dst


def test_truncation_every_7_percent_gives_an_exact_prefix(tmp_path):
    msgs = make_messages(3000)
    path = record(tmp_path / "t.mcap", msgs, META, chunk_size=8192)
    size = path.stat().st_size
    counts = []
    for k in range(1, 15):
        n = size * k * 7 // 100
        log = read_log(_cut(path, tmp_path / f"cut{k}.mcap", n))
        assert not log.complete and log.error and "truncated" in log.error, log.error
        assert as_tuples(log.messages) == msgs[: len(log.messages)]
        assert log.bytes_salvaged <= n and log.file_size == n
        counts.append(len(log.messages))
    assert counts == sorted(counts) and counts[-1] > 0.9 * len(msgs)
    assert counts[0] < counts[6] < counts[-1]


def _record_starts(data):
    """Offsets of every record of an MCAP file (walking the opcode/length framing)."""
    starts, pos = [], 8
    while pos < len(data) - 8:
        starts.append(pos)
        pos += 9 + int.from_bytes(data[pos + 1 : pos + 9], "little")
    assert pos == len(data) - 8
    return starts


def test_truncation_around_every_record_boundary(small_log, tmp_path):
    path, msgs = small_log
    data = path.read_bytes()
    starts = _record_starts(data)
    assert len(starts) > 50
    cuts = set(range(8, 40))  # within the header
    for s, nxt in zip(starts, starts[1:] + [len(data) - 8]):
        if data[s] in (7, 8):  # message / chunk index records: many, alike
            cuts |= {s + 1, (s + nxt) // 2}
        else:
            cuts |= {s - 1, s, s + 1, s + 8, s + 9, s + 10, (s + nxt) // 2, nxt - 1}
    cut = tmp_path / "cut.mcap"
    results = []
    for n in sorted(c for c in cuts if 8 <= c < len(data)):
        cut.write_bytes(data[:n])
        log = read_log(cut)
        assert not log.complete and log.error
        assert as_tuples(log.messages) == msgs[: len(log.messages)]
        assert set(log.metadata) <= set(META) and all(log.metadata[k] == META[k] for k in log.metadata)
        results.append(len(log.messages))
    assert results == sorted(results)
    assert results[-1] == len(msgs)  # only the summary missing: nothing lost
    assert len(set(results)) > 10  # the cuts fell in many different chunks


def test_not_mcap_files_raise_log_error(tmp_path):
    rng = random.Random(7)
    cases = {
        "missing": None,
        "empty": b"",
        "random": bytes(rng.randrange(256) for _ in range(5000)),
        "text": b"hello, this is not a log\n",
        "magic-prefix": b"\x89MCAP",
    }
    for name, content in cases.items():
        p = tmp_path / f"{name}.mcap"
        if content is not None:
            p.write_bytes(content)
        with pytest.raises(LogError) as ei:
            read_log(p)
        assert str(p) in str(ei.value) and "\n" not in str(ei.value)
        assert isinstance(ei.value, FleetError)
        with pytest.raises(LogError):
            list(iter_log(p))
    with pytest.raises(LogError, match="directory"):
        read_log(tmp_path)


def test_magic_followed_by_garbage_is_a_salvage_of_nothing(tmp_path):
    rng = random.Random(8)
    for i in range(50):
        p = tmp_path / f"g{i}.mcap"
        p.write_bytes(b"\x89MCAP0\r\n" + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 3000))))
        log = read_log(p)
        assert not log.complete and log.messages == [] and log.error


def test_recover_a_truncated_log(tmp_path):
    msgs = make_messages(2000)
    path = record(tmp_path / "r.mcap", msgs, META, chunk_size=8192)
    cut = _cut(path, tmp_path / "cut.mcap", path.stat().st_size * 6 // 10)
    salvaged = read_log(cut)
    assert not salvaged.complete and 0 < len(salvaged.messages) < len(msgs)
    out = tmp_path / "fixed.mcap"
    assert recover(cut, out) == len(salvaged.messages)
    fixed = read_log(out)
    assert fixed.complete
    assert as_tuples(fixed.messages) == as_tuples(salvaged.messages) == msgs[: len(salvaged.messages)]
    assert {k: v for k, v in fixed.metadata.items() if k != "fleet.recovery"} == META
    assert fixed.metadata["fleet.recovery"]["complete"] == "false"
    assert fixed.metadata["fleet.recovery"]["messages"] == str(len(salvaged.messages))
    assert {n: i.data for n, i in fixed.schemas.items()} == {n: i.data for n, i in salvaged.schemas.items()}
    with open(out, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == len(salvaged.messages)
    with pytest.raises(LogError, match="source"):
        recover(cut, cut)
    with pytest.raises(LogError, match="source"):
        recover(cut, tmp_path / "." / "cut.mcap")
    with pytest.raises(LogError, match="exists"):
        recover(cut, out)
    assert recover(path, tmp_path / "whole.mcap") == len(msgs)


def test_flipped_bytes_give_a_log_error_or_a_clean_salvage(small_log, tmp_path):
    path, msgs = small_log
    data = path.read_bytes()
    rng = random.Random(99)
    positions = sorted(set(range(0, len(data), max(1, len(data) // 150))) | {rng.randrange(len(data)) for _ in range(100)})
    p = tmp_path / "flip.mcap"
    outcomes = {"error": 0, "complete": 0, "salvage": 0}
    for pos in positions:
        b = bytearray(data)
        b[pos] ^= 1 << rng.randrange(8)
        p.write_bytes(bytes(b))
        try:
            log = read_log(p)
        except LogError:
            outcomes["error"] += 1
            continue
        outcomes["complete" if log.complete else "salvage"] += 1
        # chunk CRCs: a damaged message is never returned, only a prefix of what was written
        assert as_tuples(log.messages) == msgs[: len(log.messages)], pos
        streamed = as_tuples(iter_log(p))  # the linear scan: a prefix too
        assert streamed == msgs[: len(streamed)], pos
    assert outcomes["salvage"] > 0 and outcomes["complete"] > 0


def test_low_rate_messages_reach_the_file_within_the_flush_interval(tmp_path):
    path = tmp_path / "slow.mcap"
    snap = tmp_path / "snapshot.mcap"
    with Recorder(path, flush_interval=0.2) as rec:
        rec.add_metadata("scenario", {"name": "x"})
        for i in range(3):
            topic, schema, data = _clock(i)
            rec.write(topic, schema, data, T0 + i)
            time.sleep(0.45)  # well past one flush interval, far below the chunk size
            shutil.copyfile(path, snap)  # what a kill -9 now would leave
            log = read_log(snap)
            assert not log.complete and [m.log_time_ns for m in log.messages] == [T0 + j for j in range(i + 1)]
            assert log.metadata == {"scenario": {"name": "x"}}
    assert read_log(path).complete


CHILD = textwrap.dedent(
    """
    import sys, time
    from fleet.messages import encode, key_for
    from fleet.recording import Recorder

    path = sys.argv[1]
    rec = Recorder(path)  # defaults: flush_interval 0.5 s, 64 KiB chunks
    key = key_for("crash", "clock")
    print("ready", flush=True)
    start = time.monotonic()
    i = 0
    while time.monotonic() - start < 30:
        payload = encode("fleet.Clock", {"mission": "crash", "tick": i, "sim_time": i * 0.005, "dt": 0.005, "stop": False})
        rec.write(key, "fleet.Clock", payload, time.time_ns())
        i += 1
        time.sleep(max(0.0, start + i / 200 - time.monotonic()))  # ~200 msg/s
    """
)


def kill_9_after(argv, delay: float) -> int:
    """Run ``argv`` (a recording child that prints "ready" once its recorder is open),
    SIGKILL it ``delay`` seconds after that; returns the kill time [ns]."""
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(delay)
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    return kill_ns


@pytest.mark.slow
def test_kill_9_loses_at_most_the_last_second(tmp_path):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    path = tmp_path / "crash.mcap"
    kill_ns = kill_9_after([sys.executable, str(script), str(path)], 2.5)
    log = read_log(path)
    assert not log.complete
    ticks = [m.obj["tick"] for m in log.messages]
    assert ticks == list(range(len(ticks)))  # an exact prefix: nothing corrupt, no gap
    assert len(ticks) >= 200  # about 2.5 s at 200 msg/s were written
    # Every message logged more than 1.0 s before the kill is in the file. Messages are
    # written in order, so the first missing one was logged after the last salvaged one;
    # it is enough that the last salvaged one is younger than 1.0 s. No tolerance band:
    # the recorder flushes every 0.5 s, so this holds with 0.5 s to spare.
    last = log.messages[-1].log_time_ns
    assert kill_ns - last < 1_000_000_000, f"lost {(kill_ns - last) / 1e9:.3f} s"
