"""Export benchmark: ``fleet export --rosbag2`` in messages written per second, in wall
time and per CPU second of this process, each against baselines measured in the same run
(the machine may be shared: read the ratios, not the rates alone).

- baseline, bare mcap read + write: ``mcap.reader.make_reader(f).iter_messages()`` of the
  log and ``mcap.writer.Writer`` of the same messages (raw, nothing decoded or encoded),
  logged messages per second: what the machine does with this file's I/O right now;
- baseline, rosbags alone: the export's own ROS 2 messages, already translated,
  serialized by rosbags (``Typestore.serialize_cdr``) and written by its rosbag2 writer
  (mcap storage): the floor that the translation adds to;
- export: ``tools.rosbag2_export.export_rosbag2`` of the log already read (decode and
  translate each message, CDR by rosbags, rosbag2 writer with mcap storage), ROS 2
  messages written per second; and the whole command (``read_mission_log`` + export).
Target: export >= 20 000 messages/s. Each figure is the best of ``--repeat`` runs (wall
and CPU time taken separately).

The log is a real mission (``fleet mission``, processes over Zenoh) on a random office,
unless ``--log`` names one.

``--live``: the cost of ``--ros2`` beside a mission. The same ``fleet mission`` (DPA-FMM,
``--robots`` robots, the office of bench/mission.py) with and without ``--ros2``,
alternating, with a Zenoh router and a ROS 2-side subscriber to every topic of domain 0
in this process (so every message really goes out); medians of the mission loop's wall
time (what the launcher prints) and of the CPU time of all its processes, and their
ratios. Target: <= 1.15 x the mission loop's wall time at 30 robots.

Usage: python bench/export.py [--goals 10] [--algorithm dp-fmm] [--repeat 3] [--log FILE]
       python bench/export.py --live [--robots 30] [--repeat 2]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from logs import make_log  # noqa: E402  (bench/logs.py: the same mission log)


def _mission(path: Path, log: Path, router: str | None) -> tuple[float, float]:
    """(mission-loop wall s, CPU s of all its processes) of one ``fleet mission``."""
    import re
    import resource
    import subprocess

    argv = [sys.executable, "-m", "fleet", "mission", str(path), "-a", "dpa-fmm", "--log", str(log)]
    if router is not None:
        argv += ["--ros2", "0", "--ros2-router", router]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    p = subprocess.run(argv, capture_output=True, text=True, timeout=1800)
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w = re.search(r"robots, ([0-9.]+) s wall time", p.stdout)
    if p.returncode != 0 or not w:
        raise SystemExit(f"mission failed ({p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return float(w.group(1)), (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)


def bench_live(robots: int, repeat: int) -> None:
    import statistics

    import yaml
    import zenoh

    from fleet.generate import random_office
    from fleet.scenario import scenario_to_dict
    from fleet.transport import TransportConfig, free_port

    port = free_port()
    router = zenoh.open(TransportConfig(mode="router", listen=(f"tcp/127.0.0.1:{port}",)).zenoh_config())
    sub = zenoh.open(TransportConfig(mode="peer", connect=(f"tcp/127.0.0.1:{port}",)).zenoh_config())
    got = [0]

    def count(_sample) -> None:
        got[0] += 1

    decl = sub.declare_subscriber("0/**", count)
    try:
        with tempfile.TemporaryDirectory() as td:
            path = Path(td) / f"b{robots}.yaml"
            path.write_text(yaml.safe_dump(scenario_to_dict(random_office(robots, 2)), sort_keys=False))  # bench/mission.py's office
            off, on, seen = [], [], []
            for k in range(repeat):
                off.append(_mission(path, Path(td) / f"off{k}.mcap", None))
                before = got[0]
                on.append(_mission(path, Path(td) / f"on{k}.mcap", f"tcp/127.0.0.1:{port}"))
                seen.append(got[0] - before)
        l_off, l_on = statistics.median(x[0] for x in off), statistics.median(x[0] for x in on)
        c_off, c_on = statistics.median(x[1] for x in off), statistics.median(x[1] for x in on)
        print(f"== --ros2 beside a {robots}-robot mission, {repeat} runs of each, alternating (shared machine: other jobs run beside this one)")
        print(f"loop wall time: without {l_off:.1f} s, with {l_on:.1f} s, ratio {l_on / l_off:.2f} (target <= 1.15: {'met' if l_on / l_off <= 1.15 else 'MISSED'})")
        print(f"CPU of all the mission's processes: without {c_off:.1f} s, with {c_on:.1f} s, ratio {c_on / c_off:.2f}")
        print(f"the ROS 2 side received {min(seen)} messages per run (fewest)")
    finally:
        decl.undeclare()
        sub.close()
        router.close()


def _bare_copy(log: Path, out: Path) -> int:
    """Copy ``log`` to ``out`` message by message with plain mcap (nothing decoded); the
    number of messages."""
    from mcap.reader import make_reader
    from mcap.writer import Writer as McapWriter

    with open(log, "rb") as f, open(out, "wb") as g:
        w = McapWriter(g)
        w.start()
        chans: dict[int, int] = {}
        count = 0
        for sch, ch, m in make_reader(f).iter_messages():
            count += 1
            if ch.id not in chans:
                sid = w.register_schema(sch.name, sch.encoding, sch.data) if sch is not None else 0
                chans[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
            w.add_message(chans[ch.id], m.log_time, m.data, m.publish_time)
        w.finish()
        return count


def _rosbags_alone(outs: list, out: Path) -> None:
    """Serialize the translated messages ``outs`` by rosbags and write them as a rosbag2
    (mcap storage) in ``out``: the export without its translation."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from fleet.ros2 import types as rt

    shutil.rmtree(out, ignore_errors=True)
    ser = rt.typestore().serialize_cdr
    w = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    conns = {}
    for o in outs:
        c = conns.get(o.topic)
        if c is None:
            c = conns[o.topic] = w.add_connection(o.topic, o.msgtype, msgdef=rt.msgdef(o.msgtype), rihs01=rt.type_hash(o.msgtype))
        w.write(c, int(round(o.t * 1e9)), ser(o.msg, o.msgtype))
    w.close()


def _print_rates(log: Path, n_log: int, stats: dict, rows: list, repeat: int) -> None:
    """The table of messages/s per step, as is and against the two baselines (the first
    two rows), and the verdict on the export's target."""
    n = stats["messages"]
    (_, nb, (wb, cb)), (_, na, (wa, ca)) = rows[0], rows[1]
    print(f"log {log.name}: {n_log} logged messages -> {n} ROS 2 messages on {len(stats['by_topic'])} topics "
          "(shared machine: other jobs run beside this one; best of "
          f"{repeat} runs)")
    print(f"{'step':34s} {'wall msg/s':>10s} {'x bare':>7s} {'x rosbags':>9s} {'CPU msg/s':>10s} {'x bare':>7s} {'x rosbags':>9s}")
    for name, k, (w, c) in rows:
        print(f"{name:34s} {k / w:10.0f} {(k / w) / (nb / wb):7.2f} {(k / w) / (na / wa):9.2f} {k / c:10.0f} {(k / c) / (nb / cb):7.2f} {(k / c) / (na / ca):9.2f}")
    we, ce = rows[2][2]
    print(f"target: export >= 20000 msg/s: per CPU second {'met' if n / ce >= 20000 else 'MISSED'} ({n / ce:.0f}); "
          f"in wall time {'met' if n / we >= 20000 else 'MISSED'} ({n / we:.0f}, {ce / we:.0%} of a core on this run)")


def bench_export(log: Path | None, goals: int, seed: int, algorithm: str, repeat: int) -> None:
    """Time the export of ``log`` (or of a new mission's log) against its baselines."""
    from fleet_tools.logdata import read_mission_log
    from fleet_tools.rosbag2_export import export_rosbag2

    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        log = log or make_log(tmp, goals, seed, algorithm)
        ml = read_mission_log(log, rss=False)
        stats: dict = {}

        def export(read: bool):
            out = tmp / "bag"
            shutil.rmtree(out, ignore_errors=True)
            stats.update(export_rosbag2(read_mission_log(log, rss=False) if read else ml, out))

        outs = _translated(ml)  # the export's messages, for "rosbags alone"
        n_log = _bare_copy(log, tmp / "bare.mcap")
        rows = [  # (name, messages per run, (best wall s, best CPU s))
            ("bare mcap read + write (baseline)", n_log, best2(lambda: _bare_copy(log, tmp / "bare.mcap"), repeat)),
            ("rosbags alone: CDR + bag writer", len(outs), best2(lambda: _rosbags_alone(outs, tmp / "alone"), repeat)),
        ]
        rows.append(("export (ROS 2 msgs written)", 0, best2(lambda: export(False), repeat)))
        rows.append(("read + export (whole command)", 0, best2(lambda: export(True), repeat)))
        rows = [(name, k or stats["messages"], t) for name, k, t in rows]
        _print_rates(log, n_log, stats, rows, repeat)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goals", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--algorithm", default="dp-fmm")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--log", type=Path)
    ap.add_argument("--live", action="store_true", help="only the cost of --ros2 beside a mission")
    ap.add_argument("--robots", type=int, default=30, help="with --live: robots (and goals) of the mission (default 30)")
    a = ap.parse_args()
    if a.live:
        bench_live(a.robots, a.repeat if a.repeat != 3 else 2)
        return
    bench_export(a.log, a.goals, a.seed, a.algorithm, a.repeat)


def best2(fn, repeat: int) -> tuple[float, float]:
    """(best wall s, best CPU s of this process) of ``repeat`` runs of ``fn``."""
    bw = bc = float("inf")
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        fn()
        bc = min(bc, time.process_time() - c)
        bw = min(bw, time.perf_counter() - w)
    return bw, bc


def _translated(ml) -> list:
    """The ROS 2 messages the export writes, translated once (as the export does)."""
    import msgspec

    from fleet.messages import MessageError, parse_key
    from fleet.ros2.view import Ros2View

    view, now, outs = Ros2View(), 0.0, []
    pfx = f"fleet/{ml.mission}/"
    for m in ml.messages:
        try:
            kind, robot = ("log", None) if m.topic == "/log" else parse_key(m.topic)[1:] if m.topic.startswith(pfx) else (None, None)
        except MessageError:
            continue
        if kind is None:
            continue
        try:
            got = view.message(kind, robot, msgspec.json.decode(m.data), now)
        except Exception:  # (counted as invalid by the export; not written)
            continue
        if kind == "clock" and got:
            now = got[0].t
        outs += got
    return outs

if __name__ == "__main__":
    main()
