"""Crash-safe logs (issue "hardening", part 3).

- A real recording process (fleet.recording.Recorder with its default chunk size and
  flush interval, writing a mission's messages: scenario, clock, poses, RSS reports, log
  lines) is killed with SIGKILL at a random point, over several seeds, message rates
  (50 to 2000 msg/s) and message sizes, so that chunks are finished both by the
  chunk-size limit and by the flush timer. The salvage is an exact prefix of what was
  written, it holds at least 99 % of the messages written more than 1 s before the
  kill, and the tools (``fleet recover``, ``metrics``, ``replay``, ``fit``) work on the
  killed file.
- Damaged logs (a header cut at every byte, a chunk whose CRC does not match, a damaged
  CRC field, flipped bytes in the summary and footer, a zero-filled tail, an empty
  file) through read_log and through the tools: a salvage that is a prefix of what was
  written, or a one-line error naming the file with exit status 2; never a traceback.

The child process is this file run as a script (``python test_crashsafe.py child ...``),
so that the parent rebuilds every payload it wrote with the same code.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk
from test_recording import kill_9_after

from fleet.messages import encode, key_for
from fleet.recording import DEFAULT_CHUNK_SIZE, LogError, Recorder, read_log
from fleet_tools.cli import main
from harness.procs import reap

MISSION = "crash"
ROBOTS = 3
DT = 0.05  # simulated seconds per message
T0 = 1_700_000_000_000_000_000
MAGIC_LEN = 8


# ------------------------------------------------------------------ the messages


@functools.lru_cache(maxsize=1)
def _scenario():
    from fleet.generate import random_office

    # The tree layout's robots start at the base station and spread out at once, so
    # half a log is enough for the fit; from the office entrance half a log is mostly
    # robots a metre or two apart, where the fit rightly says it cannot identify n_LoS.
    return random_office(ROBOTS, 1, layout="tree")


@functools.lru_cache(maxsize=1)
def _scenario_yaml() -> str:
    from fleet.scenario import scenario_to_dict

    return yaml.safe_dump(scenario_to_dict(_scenario()), sort_keys=False)


def scenario_metadata() -> dict:
    """The ``fleet.scenario`` metadata the base station writes first."""
    return {"yaml": _scenario_yaml(), "mission": MISSION, "algorithm": "dp-fmm", "seed": "1"}


def mission_message(seq: int, size: int) -> tuple[str, str, bytes]:
    """(topic, schema, payload) of message ``seq`` of a mission: the scenario first, then
    clock ticks, poses, RSS reports and log lines in turn; ``size`` (>= 1) is the number
    of trail rows of a pose and of measurements of an RSS report. Every payload but the
    scenario's carries ``seq`` (as the tick, or in the log line)."""
    scn = _scenario()
    if seq == 0:
        from fleet.scenario import scenario_message_fields

        obj = {"mission": MISSION, "sim_time": 0.0, **scenario_message_fields(scn), "signal": scn.signal.to_dict(), "algorithm": "dp-fmm", "seed": 1}
        return key_for(MISSION, "scenario"), "fleet.Scenario", encode("fleet.Scenario", obj)
    t = seq * DT
    slot = seq % 8  # 0: clock, 1..3: poses of r0..r2, 4: log line, 5..7: RSS of r0..r2
    if slot == 0:
        obj = {"mission": MISSION, "tick": seq, "sim_time": t, "dt": DT, "stop": False}
        return key_for(MISSION, "clock"), "fleet.Clock", encode("fleet.Clock", obj)
    if slot == 4:
        obj = {"timestamp": {"sec": seq, "nsec": 0}, "level": 2, "message": f"tick {seq}", "name": "basestation", "file": "basestation/run.py", "line": 0}
        return "/log", "foxglove.Log", encode("foxglove.Log", obj)
    i = slot % 4 - 1
    robot, (x, y) = f"r{i}", scn.robots[i]
    if slot < 4:
        obj = {
            "timestamp": {"sec": int(t), "nsec": int(t % 1 * 1e9)}, "frame_id": "map",
            "pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "mission": MISSION, "robot": robot, "tick": seq, "sim_time": t, "state": "moving",
            "trail": [[round(t - DT * (size - 1 - j) / size, 6), x, y] for j in range(size)],
        }
        return key_for(MISSION, "pose", robot), "foxglove.PoseInFrame", encode("foxglove.PoseInFrame", obj)
    bx, by = scn.base_station
    ms = [{"peer": "base", "position": [bx, by], "rss_dbm": -40.0 - (seq + j) % 30} for j in range(size)]
    obj = {"mission": MISSION, "robot": robot, "tick": seq, "sim_time": t, "position": [x, y], "measurements": ms}
    return key_for(MISSION, "rss", robot), "fleet.RssReport", encode("fleet.RssReport", obj)


def seq_of(msg) -> int:
    """The sequence number a salvaged message carries (0 for the scenario)."""
    if msg.schema_name == "fleet.Scenario":
        return 0
    if msg.schema_name == "foxglove.Log":
        return msg.obj["timestamp"]["sec"]
    return msg.obj["tick"]


def _child(path: str, progress: str, rate: float, size: int) -> None:
    """The recording process: writes ``rate`` mission messages a second through a default
    Recorder, and after each write appends ``seq log_time_ns`` to ``progress`` (one
    os.write, so the line is in the kernel before the next message)."""
    rec = Recorder(path)  # defaults: flush_interval 0.5 s, 64 KiB chunks, zstd
    rec.add_metadata("fleet.scenario", scenario_metadata())
    mission_message(0, size)  # build the scenario before the clock starts
    fd = os.open(progress, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    print("ready", flush=True)
    start = time.monotonic()
    seq = 0
    while time.monotonic() - start < 30:
        topic, schema, data = mission_message(seq, size)
        t = time.time_ns()
        rec.write(topic, schema, data, t)
        os.write(fd, b"%d %d\n" % (seq, t))
        seq += 1
        ahead = start + seq / rate - time.monotonic()
        if ahead < -0.1:  # starved (a loaded machine): a steady feed, not a burst that fills chunks
            start -= ahead
        time.sleep(max(0.0, ahead))


# ------------------------------------------------------------------ helpers


def _key(m) -> tuple:
    return (m.topic, m.schema_name, m.data, m.log_time_ns)


def run_cli(argv) -> tuple[int, str, str]:
    """tools.cli.main in-process, as tests/test_cli.py runs it: (exit code, stdout,
    stderr). An exception escaping main fails the test with its traceback."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def assert_clean_error(rc: int, err: str, path) -> None:
    """Exit status 2 and one line on stderr that names the file."""
    assert rc == 2 and "Traceback" not in err, (rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fleet: error: ") and str(path) in lines[0], err


def chunks(data: bytes):
    """(start, end, Chunk) of every whole chunk record, walking the record framing up to
    the end of the file or the first record cut short."""
    pos = MAGIC_LEN
    while pos + 9 <= len(data):
        opcode, length = data[pos], int.from_bytes(data[pos + 1 : pos + 9], "little")
        end = pos + 9 + length
        if end > len(data):
            return
        if opcode == 0x06:
            yield pos, end, Chunk.read(ReadDataStream(io.BytesIO(data[pos + 9 : end])))
        pos = end


def chunk_data_at(start: int, c: Chunk) -> int:
    """File offset of the compressed records of the chunk record at ``start``: after the
    opcode and length, start/end time, uncompressed size and CRC, compression string and
    compressed size."""
    return start + 9 + 8 + 8 + 8 + 4 + 4 + len(c.compression) + 8


def check_tools(path: Path, tmp_path: Path, log, *, figure: bool = False) -> None:
    """The tools on a damaged ``path`` (``log``: what read_log salvaged, None where it
    raised LogError): exit 0, or exit 2 with one line naming the file. With the scenario
    message salvaged, metrics, replay and recover must work; recover writes a complete
    log of exactly the salvaged messages."""
    has_mission = log is not None and any(m.schema_name == "fleet.Scenario" for m in log.messages)
    cmds = [["metrics", path], ["replay", path], ["fit", path]]
    if figure:
        cmds.append(["figure", path, "-o", tmp_path / "fig.png"])
    out = tmp_path / "recovered.mcap"
    out.unlink(missing_ok=True)
    cmds.append(["recover", path, "-o", out])
    for cmd in cmds:
        rc, stdout, err = run_cli(cmd)
        assert "Traceback" not in err
        if rc != 0 or log is None:
            assert_clean_error(rc, err, path)
            assert not (has_mission and cmd[0] in ("metrics", "replay", "recover")), (cmd, err)
            assert cmd[0] != "recover" or not out.exists()  # nothing written
        elif cmd[0] == "recover":
            fixed = read_log(out)
            assert fixed.complete and [_key(m) for m in fixed.messages] == [_key(m) for m in log.messages]
            assert f"recovered {len(log.messages)} messages" in stdout
        elif not log.complete:
            assert "damaged" in stdout + err  # the tool says what was lost


def check_damaged(path: Path, expected: list, *, n: int | None = None):
    """read_log on a damaged file: a LogError naming the file (returns None), or a salvage
    that is a prefix of ``expected`` (of exactly ``n`` messages when given)."""
    try:
        log = read_log(path)
    except LogError as e:
        assert str(path) in str(e) and "\n" not in str(e)
        assert n is None, f"LogError {e}, expected a salvage of {n} messages"
        return None
    got = [_key(m) for m in log.messages]
    assert got == expected[: len(got)], "the salvage is not a prefix of what was written"
    assert log.complete or log.error
    if n is not None:
        assert len(got) == n, (len(got), n, log.error)
    return log


# ------------------------------------------------------------------ kill -9


# seed: (rate [msg/s], size, which limit finishes the chunks). At the low rates the open
# chunk never reaches 64 KiB within the 0.5 s flush interval: the timer finishes every
# chunk. At the high rates chunks fill up first (and the timer finishes the rest),
# unless a loaded machine slows the child down (the test then says so).
KILL_CASES = {0: (50, 1, "timer"), 1: (120, 4, "timer"), 2: (200, 1, "timer"), 3: (700, 4, "size"), 4: (1300, 8, "size"), 5: (2000, 30, "size")}
KILL_DELAY = (1.3, 4.0)  # [s] after the recorder is ready; stratified, one stratum a seed


def _kill_recorder(tmp_path: Path, rate: int, size: int, delay: float):
    """Start the recording child, SIGKILL it ``delay`` s after it is ready; returns
    (log path, kill time [ns], [(seq, log_time_ns)] it reported)."""
    path, progress = tmp_path / "killed.mcap", tmp_path / "progress.txt"
    kill_ns = kill_9_after([sys.executable, __file__, "child", str(path), str(progress), str(rate), str(size)], delay)
    written = [tuple(map(int, line.split())) for line in progress.read_bytes().splitlines()]
    assert [s for s, _ in written] == list(range(len(written)))
    return path, kill_ns, written


def _peak_bytes(written, sizes, window: float) -> int:
    """The most bytes written within ``window`` seconds (sizes[i]: bytes of message i)."""
    peak = total = j = 0
    for i, (_, t) in enumerate(written):
        total += sizes[i]
        while written[j][1] <= t - window * 1e9:
            total -= sizes[j]
            j += 1
        peak = max(peak, total)
    return peak


@pytest.mark.slow
@pytest.mark.parametrize("seed", sorted(KILL_CASES))
def test_kill_9_at_a_random_point_salvages_99_percent(seed, tmp_path):
    rng = random.Random(seed)
    rate, size, limit = KILL_CASES[seed]
    rate = round(rate * rng.uniform(0.8, 1.2))
    lo, hi = KILL_DELAY
    stratum = (5 * seed) % len(KILL_CASES)  # the highest rate does not get the longest run
    delay = lo + (hi - lo) * (stratum + rng.random()) / len(KILL_CASES)
    path, kill_ns, written = _kill_recorder(tmp_path, rate, size, delay)
    # the real command line on the killed file (runs while this process checks the salvage)
    cli = subprocess.Popen([sys.executable, "-m", "fleet", "metrics", str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        log = read_log(path)
        assert not log.complete and log.error and "truncated" in log.error, log.error
        n = len(log.messages)
        # An exact prefix: message i is the i-th written, byte for byte, at the time the
        # child reported (it may die between a write and its report: one more at most).
        assert n <= len(written) + 1
        assert [seq_of(m) for m in log.messages] == list(range(n))
        sent = [mission_message(i, size) for i in range(len(written) + 1)]
        for i, m in enumerate(log.messages):
            assert (m.topic, m.schema_name, m.data) == sent[i], i
            if i < len(written):
                assert m.log_time_ns == m.publish_time_ns == written[i][1], i
        assert log.metadata == {"fleet.scenario": scenario_metadata()}
        # nothing whole is left behind: the salvage ends with the last whole chunk
        found = list(chunks(path.read_bytes()))
        assert found and log.messages[-1].log_time_ns == found[-1][2].message_end_time
        # which limit finished the chunks: a flush interval that took two chunks' worth of
        # messages filled one; a second that took less than a chunk's worth filled none
        filled = sum(1 for *_, c in found if c.uncompressed_size >= DEFAULT_CHUNK_SIZE)
        peak = {w: _peak_bytes(written, [len(m[2]) + 31 for m in sent], w) for w in (0.5, 1.0)}
        if peak[0.5] > 2 * DEFAULT_CHUNK_SIZE:
            assert filled > 0, (peak, len(found))
        if peak[1.0] < DEFAULT_CHUNK_SIZE:
            assert filled == 0, (peak, filled, len(found))
        exercised = (filled > 0) == (limit == "size")  # the case did what it is there for

        old = sum(1 for _, t in written if t < kill_ns - 1_000_000_000)
        assert old >= 0.3 * rate / 2  # at least 0.3 s of messages at half the rate
        pct = 100.0 * min(n, old) / old
        age = (kill_ns - log.messages[-1].log_time_ns) / 1e9
        print(
            f"\nkill seed {seed}: {rate} msg/s, size {size}, killed {delay:.2f} s after start; {len(written)} written, "
            f"{old} of them > 1 s before the kill, {n} salvaged ({pct:.2f} % of the > 1 s old); last salvaged "
            f"{age:.3f} s before the kill; {len(found)} chunks, {filled} finished by size"
            + ("" if exercised else f" (meant to exercise the {limit} limit: the machine was too slow)")
        )
        assert pct >= 99.0, (
            f"salvaged {min(n, old)} of the {old} messages written more than 1 s before the kill "
            f"({pct:.2f} %, need 99 %); last salvaged message {age:.3f} s before the kill"
        )
        check_tools(path, tmp_path, log)
        stdout, err = cli.communicate(timeout=60)
    finally:
        reap([cli])
    assert cli.returncode == 0 and "Traceback" not in err, err
    assert f"mission {MISSION}" in stdout and err.count("\n") == 1 and "damaged log" in err, err


# ------------------------------------------------------------------ damaged files


class Ref:
    """A complete log of a mission (many small chunks) and what was written to it."""

    def __init__(self, path: Path, n: int = 600, size: int = 4):
        self.expected = [mission_message(i, size) + (T0 + i * 1_000_000,) for i in range(n)]
        with Recorder(path, chunk_size=4096) as rec:
            rec.add_metadata("fleet.scenario", scenario_metadata())
            for topic, schema, data, t in self.expected:
                rec.write(topic, schema, data, t)
        self.path = path
        self.data = path.read_bytes()
        self.chunks = list(chunks(self.data))
        self.summary_start = int.from_bytes(self.data[-8 - 20 : -8 - 12], "little")  # the footer's first field
        with open(path, "rb") as f:
            assert make_reader(f).get_summary().statistics.message_count == n

    def whole_before(self, offset: int) -> int:
        """How many messages are in the chunks that end at or before ``offset``."""
        ends = [c.message_end_time for _, end, c in self.chunks if end <= offset]
        return sum(1 for *_, t in self.expected if ends and t <= ends[-1])

    def damaged(self, tmp_path: Path, name: str, data: bytes) -> Path:
        p = tmp_path / f"{name}.mcap"
        p.write_bytes(data)
        return p


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    r = Ref(tmp_path_factory.mktemp("ref") / "ref.mcap")
    assert len(r.chunks) > 20 and read_log(r.path).complete
    return r


def test_empty_file(ref, tmp_path):
    p = ref.damaged(tmp_path, "empty", b"")
    with pytest.raises(LogError, match="empty"):
        read_log(p)
    check_tools(p, tmp_path, None, figure=True)


def test_header_cut_at_every_byte(ref, tmp_path):
    header_end = 8 + 9 + int.from_bytes(ref.data[9:17], "little")
    assert ref.data[8] == 0x01 and 8 + 9 < header_end < 40  # the cuts fall in the magic, the header and after
    for n in range(0, 41):
        p = ref.damaged(tmp_path, f"head{n}", ref.data[:n])
        log = check_damaged(p, ref.expected)
        assert (log is None) == (n < 8), n  # shorter than the magic: not an MCAP file
        if log is not None:
            assert log.messages == [] and not log.complete and "truncated" in log.error
        check_tools(p, tmp_path, log, figure=n in (0, 5, 8, 20, 40))


def test_chunk_crc_mismatch(ref, tmp_path):
    """A flipped byte in a chunk's compressed data that zstd still decompresses (to other
    bytes: only the CRC tells), one that zstd refuses, and a damaged CRC field; in the
    first chunk (the scenario lost) and in a middle one."""
    import zstandard

    dec = zstandard.ZstdDecompressor()
    for k in (0, len(ref.chunks) // 2):
        start, _, c = ref.chunks[k]
        assert c.compression == "zstd" and c.uncompressed_crc != 0
        at = chunk_data_at(start, c)
        assert ref.data[at : at + len(c.data)] == c.data
        whole = dec.decompress(c.data, max_output_size=c.uncompressed_size)
        silent = refused = None
        for i in range(len(c.data) // 2, len(c.data)):
            b = bytearray(c.data)
            b[i] ^= 0x10
            try:
                same = dec.decompress(bytes(b), max_output_size=c.uncompressed_size) == whole
            except zstandard.ZstdError:
                refused = i if refused is None else refused
                continue
            if not same and silent is None:
                silent = i
            if silent is not None and refused is not None:
                break
        assert silent is not None and refused is not None
        crc_at = start + 9 + 8 + 8 + 8
        assert ref.data[crc_at : crc_at + 4] == c.uncompressed_crc.to_bytes(4, "little")
        for name, pos, what in (("silent", at + silent, "crc"), ("refused", at + refused, ""), ("crcfield", crc_at + 1, "crc")):
            b = bytearray(ref.data)
            b[pos] ^= 0x10
            p = ref.damaged(tmp_path, f"{name}{k}", bytes(b))
            log = check_damaged(p, ref.expected, n=ref.whole_before(start))
            assert not log.complete and f"CHUNK record at byte {start}" in log.error and what in log.error.lower(), log.error
            check_tools(p, tmp_path, log, figure=(k, name) == (0, "silent"))


def test_flipped_bytes_in_the_summary_and_footer(ref, tmp_path):
    """Any flip after the data section (data end, summary, summary offsets, footer, the
    closing magic): every message is still read, through the index or by the scan."""
    size = len(ref.data)
    data_end = ref.summary_start - 13  # DataEnd: opcode, length, data section CRC
    assert ref.data[data_end] == 0x0F and ref.data[-8 - 29] == 0x02
    rng = random.Random(5)
    positions = sorted(set(range(data_end, ref.summary_start)) | set(range(ref.summary_start, size - 37, 401)) | set(range(size - 37, size)))
    assert len(positions) > 80
    for j, pos in enumerate(positions):
        b = bytearray(ref.data)
        b[pos] ^= 1 << rng.randrange(8)
        p = ref.damaged(tmp_path, "summary", bytes(b))
        log = check_damaged(p, ref.expected, n=len(ref.expected))
        assert log.metadata == {"fleet.scenario": scenario_metadata()}
        assert log.complete or "data section whole" in log.error, (pos, log.error)
        if pos >= ref.summary_start:
            assert not log.complete, pos  # the summary CRC covers it
        if j % 16 == 0:
            check_tools(p, tmp_path, log)


def test_zero_filled_tail(ref, tmp_path):
    """A tail of zeros where a crash left allocated blocks unwritten: over the end of the
    file (same size), past a cut (the file longer than its data), after a whole log."""
    size = len(ref.data)
    starts = [s for s, _, _ in ref.chunks]
    cuts = [size * f // 100 for f in (3, 30, 55, 80)] + [starts[1], starts[len(starts) // 2] + 20, ref.chunks[-1][1], size - 4096]
    cases = []
    for x in cuts:
        cases.append((f"zero{x}", ref.data[:x] + bytes(size - x), ref.whole_before(x)))
        cases.append((f"grown{x}", ref.data[:x] + bytes(65536), ref.whole_before(x)))
    cases.append(("whole", ref.data + bytes(4096), len(ref.expected)))
    for name, data, n in cases:
        p = ref.damaged(tmp_path, name, data)
        log = check_damaged(p, ref.expected, n=n)
        assert not log.complete and log.error, name
        if not name.startswith("grown"):  # the tools read both alike: half the time
            check_tools(p, tmp_path, log)


def test_the_command_line_on_damaged_files(ref, tmp_path):
    """The real ``fleet`` processes (not main() in-process): exit 2 with one line, or a
    salvage, and no traceback."""
    start = ref.chunks[2][0]
    b = bytearray(ref.data)
    b[start + 9 + 24] ^= 0xFF  # the CRC field of the third chunk
    runs = [
        (ref.damaged(tmp_path, "empty", b""), ["metrics"], 2),
        (ref.damaged(tmp_path, "head", ref.data[:20]), ["recover", "-o", str(tmp_path / "out.mcap")], 2),
        (ref.damaged(tmp_path, "crc", bytes(b)), ["replay"], 0),
        (ref.damaged(tmp_path, "zero", ref.data[: len(ref.data) // 2] + bytes(len(ref.data) // 2)), ["fit"], 0),
    ]
    procs = [
        (p, rc, subprocess.Popen([sys.executable, "-m", "fleet", argv[0], str(p), *argv[1:]], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        for p, argv, rc in runs
    ]
    try:
        for p, rc, proc in procs:
            stdout, err = proc.communicate(timeout=60)
            assert proc.returncode == rc and "Traceback" not in err, (p, proc.returncode, err)
            if rc == 2:
                assert_clean_error(proc.returncode, err, p)
            else:
                assert "damaged" in stdout + err
    finally:
        reap([proc for *_, proc in procs])


if __name__ == "__main__" and sys.argv[1:2] == ["child"]:
    _child(sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5]))
