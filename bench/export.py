"""Export benchmark: ``fleet export --rosbag2`` in messages written per second, against a
bare mcap read of the same log in the same run.

- bare read: ``mcap.reader.make_reader(f).iter_messages()``, nothing decoded (baseline);
- export: ``tools.rosbag2_export.export_rosbag2`` of the log already read (translate
  each message, CDR by rosbags, rosbag2 writer with mcap storage), ROS 2 messages
  written per second; and the whole command (``read_mission_log`` + export).
Target: export >= 20 000 messages/s. Each figure is the best of ``--repeat`` runs.

The log is a real mission (``fleet mission``, processes over Zenoh) on a random office,
unless ``--log`` names one.

Usage: python bench/export.py [--goals 10] [--algorithm dp-fmm] [--repeat 3] [--log FILE]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from logs import best, make_log  # noqa: E402  (bench/logs.py: the same mission log)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--goals", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--algorithm", default="dp-fmm")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--log", type=Path)
    a = ap.parse_args()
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
        t_cmd = best(lambda: export(True), a.repeat)
        n = stats["messages"]
        print(f"log {log.name}: {n_log} logged messages -> {n} ROS 2 messages on {len(stats['by_topic'])} topics "
              "(shared machine: other jobs run beside this one)")
        print(f"{'step':34s} {'msg/s':>10s} {'x bare read':>12s}")
        print(f"{'bare mcap read (logged msgs)':34s} {n_log / t_bare:10.0f} {1.0:12.2f}")
        print(f"{'export (ROS 2 msgs written)':34s} {n / t_exp:10.0f} {(n / t_exp) / (n_log / t_bare):12.2f}")
        print(f"{'read + export (whole command)':34s} {n / t_cmd:10.0f} {(n / t_cmd) / (n_log / t_bare):12.2f}")
        print(f"target: export >= 20000 msg/s: {'met' if n / t_exp >= 20000 else 'MISSED'}")


if __name__ == "__main__":
    main()
