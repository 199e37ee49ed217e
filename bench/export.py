"""Export benchmark: ``fleet export --rosbag2`` in messages written per second, against a
bare mcap read of the same log in the same run.

- bare read: ``mcap.reader.make_reader(f).iter_messages()``, nothing decoded (baseline);
- export: ``tools.rosbag2_export.export_rosbag2`` of the log already read (translate
  each message, CDR by rosbags, rosbag2 writer with mcap storage), ROS 2 messages
  written per second; and the whole command (``read_mission_log`` + export).
Target: export >= 20 000 messages/s. Each figure is the best of ``--repeat`` runs.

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

from logs import best, make_log  # noqa: E402  (bench/logs.py: the same mission log)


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
    from mcap.reader import make_reader

    from tools.logdata import read_mission_log
    from tools.rosbag2_export import export_rosbag2

    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        log = a.log or make_log(tmp, a.goals, a.seed, a.algorithm)

        def bare():
            with open(log, "rb") as f:
                return sum(1 for _ in make_reader(f).iter_messages())

        n_log = bare()
        t_bare = best(bare, a.repeat)
        ml = read_mission_log(log, rss=False)
        stats = {}

        def export(read: bool):
            out = tmp / "bag"
            shutil.rmtree(out, ignore_errors=True)
            stats.update(export_rosbag2(read_mission_log(log, rss=False) if read else ml, out))

        t_exp = best(lambda: export(False), a.repeat)
        c0 = time.process_time()
        export(False)
        c_exp = time.process_time() - c0  # CPU s of this process: less sensitive to the others' load
        t_cmd = best(lambda: export(True), a.repeat)
        n = stats["messages"]
        print(f"log {log.name}: {n_log} logged messages -> {n} ROS 2 messages on {len(stats['by_topic'])} topics "
              "(shared machine: other jobs run beside this one)")
        print(f"{'step':34s} {'msg/s':>10s} {'x bare read':>12s}")
        print(f"{'bare mcap read (logged msgs)':34s} {n_log / t_bare:10.0f} {1.0:12.2f}")
        print(f"{'export (ROS 2 msgs written)':34s} {n / t_exp:10.0f} {(n / t_exp) / (n_log / t_bare):12.2f}")
        print(f"{'read + export (whole command)':34s} {n / t_cmd:10.0f} {(n / t_cmd) / (n_log / t_bare):12.2f}")
        print(f"{'export per CPU second':34s} {n / c_exp:10.0f}")
        print(f"target: export >= 20000 msg/s: {'met' if n / t_exp >= 20000 else 'MISSED'}")


if __name__ == "__main__":
    main()
