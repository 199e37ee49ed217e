"""Runtime benchmarks (figures printed; ratios against baselines measured in this run).

- mission: a 10-robot and a 30-robot DPA-FMM mission as real processes over Zenoh
  (``fleet mission``), against the same scenario in-process (``run_mission``), and the
  start-up time of all processes. Target: the 30-robot mission end to end < 60 s.
- round trip: base -> robot -> base through the project's transport layer (Bus,
  encode/decode with schema validation) against a bare zenoh-python ping-pong on the
  same loopback in the same run. Target: <= 1.5 x the bare round trip.

- live view (``--foxglove``): the same mission with and without ``fleet mission
  --foxglove PORT``, a Foxglove protocol client (harness/foxglove_watch.py) subscribed to
  every channel, runs alternating; median wall times and their ratio. Target: the
  live view adds <= 10 % to the 30-robot mission's wall time.

- distributed planning (``--distributed``): the 10- and 30-robot missions with CA-FMM
  and DPA-FMM; from the first plan message to the last robot's path of that plan (the
  robots plan in priority order from each other's paths), against the base station
  planning every path itself (the offline planner, fresh caches) in the same run.

Usage: python bench/mission.py [--robots 10 30] [--pings 2000]
       python bench/mission.py --distributed [--robots 10 30] [--repeat 3]
       python bench/mission.py --foxglove [--robots 30] [--repeat 2]
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml


def _office_file(tmp: str, n: int):
    """The benchmark office with ``n`` goals (seed 2) and its scenario file in ``tmp``."""
    from fleet.generate import random_office
    from fleet.scenario import scenario_to_dict

    scn = random_office(n, 2)
    path = Path(tmp) / f"b{n}.yaml"
    path.write_text(yaml.safe_dump(scenario_to_dict(scn), sort_keys=False))
    return scn, path


def bench_missions(counts):
    from fleet.mission import run_mission
    from fleet.recording import read_log

    print("== mission: DPA-FMM, processes over Zenoh vs in-process")
    print(f"{'robots':>6} {'in-process s':>12} {'processes s':>11} {'startup s':>9} {'mission s':>9} {'ratio':>6} {'same metrics':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in counts:
            scn, path = _office_file(tmp, n)
            t = time.perf_counter()
            off = run_mission(scn, "dpa-fmm").metrics.as_dict()
            t_in = time.perf_counter() - t
            log = Path(tmp) / f"b{n}.mcap"
            t = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "fleet", "mission", str(path), "-a", "dpa-fmm", "--log", str(log)], capture_output=True, text=True, timeout=900)
            t_proc = time.perf_counter() - t
            m = re.search(r"robots joined in ([0-9.]+) s", p.stdout)
            w = re.search(r"robots, ([0-9.]+) s wall time", p.stdout)
            meta = read_log(log).metadata.get("fleet.result", {})
            same = all(abs(float(meta.get(k, "nan")) - float(v)) < 1e-9 for k, v in off.items())
            print(f"{n:>6} {t_in:>12.2f} {t_proc:>11.2f} {float(m.group(1)) if m else float('nan'):>9.1f} {float(w.group(1)) if w else float('nan'):>9.1f} {t_proc / t_in:>6.1f} {str(same):>12}")
            if p.returncode != 0:
                print(p.stdout[-2000:], p.stderr[-2000:])


def bench_distributed(counts, algorithms=("ca-fmm", "dpa-fmm"), repeat=1):
    """The robots' distributed planning: from the first plan message to the last robot's
    paths of that plan (receive times in the mission's log), against the base station
    computing every path itself (the offline planner in this process, fresh caches).
    With ``repeat`` > 1, each row is that many runs of both, alternating: the runs'
    figures, then their medians and the ratio of the medians (one run's ratio swings with
    the central planner's time on a shared machine)."""
    from fleet.messages import decode
    from fleet.mission import problem_of, run_mission
    from fleet.planning import plan
    from fleet.recording import read_log
    from fleet.scenario import build_grid

    print("== distributed planning: plan message -> last robot's paths (processes over Zenoh) vs the base station planning every path")
    print(f"{'robots':>6} {'algorithm':>9} {'legs':>4} {'central s':>9} {'distributed s':>13} {'ratio':>6} {'same metrics':>12}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in counts:
            scn, path = _office_file(tmp, n)
            for alg in algorithms:
                off = run_mission(scn, alg).metrics.as_dict()
                central, dist, same_all, legs = [], [], True, 0
                for k in range(repeat):
                    t = time.perf_counter()
                    plan(problem_of(scn, build_grid(scn.map)), alg)
                    central.append(time.perf_counter() - t)
                    log = Path(tmp) / f"d{n}-{alg}-{k}.mcap"
                    p = subprocess.run([sys.executable, "-m", "fleet", "mission", str(path), "-a", alg, "--log", str(log)], capture_output=True, text=True, timeout=900)
                    lg = read_log(log)
                    plans = [m for m in lg.messages if "/base/plan/" in m.topic and decode(m.topic, m.data)["seq"] == 0]
                    paths = [m for m in lg.messages if m.topic.endswith("/path") and decode(m.topic, m.data)["seq"] == 0]
                    dist.append((max(m.log_time_ns for m in paths) - min(m.log_time_ns for m in plans)) / 1e9 if plans and paths else float("nan"))
                    meta = lg.metadata.get("fleet.result", {})
                    same = all(abs(float(meta.get(key, "nan")) - float(v)) < 1e-9 for key, v in off.items())
                    same_all, legs = same_all and same, len(paths)
                    if repeat > 1:
                        print(f"{'':>6} {'':>9} {len(paths):>4} {central[-1]:>9.2f} {dist[-1]:>13.2f} {dist[-1] / central[-1]:>6.2f} {str(same):>12}  (run {k + 1})", flush=True)
                    if p.returncode not in (0, 5):
                        print(p.stdout[-2000:], p.stderr[-2000:])
                c, d = statistics.median(central), statistics.median(dist)
                what = "  (medians)" if repeat > 1 else ""
                print(f"{n:>6} {alg:>9} {legs:>4} {c:>9.2f} {d:>13.2f} {d / c:>6.2f} {str(same_all):>12}{what}", flush=True)


def _mission_walls(path: Path, log: Path, port: int | None) -> tuple[float, float, int, float]:
    """(end-to-end s, mission-loop s, messages a viewer got, CPU s of all the mission's
    processes) of one ``fleet mission``."""
    import resource

    watch = None
    argv = [sys.executable, "-m", "fleet", "mission", str(path), "-a", "dpa-fmm", "--log", str(log)]
    if port is not None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: harness/
        from harness.foxglove_watch import Watch

        argv += ["--foxglove", str(port)]
        watch = Watch(f"ws://127.0.0.1:{port}", timeout=900).start()
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    total = time.perf_counter() - t
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the launcher waited for its children: all included
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    if watch is not None:
        watch.stop()
    w = re.search(r"robots, ([0-9.]+) s wall time", p.stdout)
    if p.returncode != 0 or not w:
        raise SystemExit(f"mission failed ({p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return total, float(w.group(1)), len(watch.messages) if watch is not None else 0, cpu


def _live_cpu(log: Path) -> tuple[float, int, int]:
    """CPU s this process spends serving every message of ``log`` through a LiveView to
    a viewer in another process (all threads: ours and the SDK's), the messages, and
    how many the viewer got. Insensitive to the machine's load, unlike wall times."""
    from fleet.live import LiveView
    from fleet.recording import read_log

    msgs = [(m.topic, m.schema_name, m.data) for m in read_log(log).messages]
    root = Path(__file__).resolve().parents[1]  # harness/ is there
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from harness.foxglove_watch import Watch; "
            "w = Watch(sys.argv[2], timeout=120).start(); w.join(float(sys.argv[3])); w.stop(); print(len(w.messages))")
    with LiveView("127.0.0.1", 0) as live:
        viewer = subprocess.Popen([sys.executable, "-c", code, str(root), live.url, "20"], stdout=subprocess.PIPE, text=True)
        live.wait_for_viewer(30)
        time.sleep(0.5)  # its other subscriptions
        c0 = time.process_time()
        for k, (topic, schema, data) in enumerate(msgs):
            live.write(topic, schema, data, time.time_ns())
            if k % 61 == 0:
                time.sleep(0.005)  # about one tick's worth at a time, as a mission sends them
    cpu = time.process_time() - c0  # close() above served what was queued
    out, _ = viewer.communicate(timeout=60)
    return cpu, len(msgs), int(out.strip() or 0)


def bench_live(counts, repeat):
    from fleet.transport import free_port

    print("== live view: fleet mission with and without --foxglove (a viewer subscribed to every channel), alternating")
    print(f"{'robots':>6} {'runs':>4} {'without s':>9} {'with s':>7} {'ratio':>6} {'loop without':>12} {'loop with':>9} {'loop ratio':>10} "
          f"{'CPU without':>11} {'CPU with':>8} {'CPU ratio':>9} {'viewer got':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in counts:
            _, path = _office_file(tmp, n)
            off, on, got = [], [], []
            for k in range(repeat):
                off.append(_mission_walls(path, Path(tmp) / f"off{n}-{k}.mcap", None))
                r = _mission_walls(path, Path(tmp) / f"on{n}-{k}.mcap", free_port())
                on.append(r)
                got.append(r[2])
            t_off, t_on = statistics.median(x[0] for x in off), statistics.median(x[0] for x in on)
            l_off, l_on = statistics.median(x[1] for x in off), statistics.median(x[1] for x in on)
            c_off, c_on = statistics.median(x[3] for x in off), statistics.median(x[3] for x in on)
            print(f"{n:>6} {repeat:>4} {t_off:>9.1f} {t_on:>7.1f} {t_on / t_off:>6.2f} {l_off:>12.1f} {l_on:>9.1f} {l_on / l_off:>10.2f} "
                  f"{c_off:>11.1f} {c_on:>8.1f} {c_on / c_off:>9.2f} {min(got):>10}")
            cpu, n_msgs, n_got = _live_cpu(Path(tmp) / f"on{n}-0.mcap")
            print(f"       serving that mission's {n_msgs} messages to a viewer in another process (it got {n_got}): "
                  f"{cpu:.2f} CPU s = {100 * cpu / c_off:.1f} % of the mission's processes' CPU")
    print("medians; target: the live view adds <= 10 % (ratio <= 1.10). CPU: user + system seconds of all the mission's processes")


def _pingpong_bare(port, n):
    """zenoh-python ping-pong as its z_ping / z_pong examples do it: raw bytes, FIFO
    channel handlers (the waiting happens in Zenoh, not in a Python queue)."""
    import zenoh

    def cfg(listen):
        c = zenoh.Config()
        c.insert_json5("scouting/multicast/enabled", "false")
        if listen:
            c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        else:
            c.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
            c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        return c

    with zenoh.open(cfg(True)) as a, zenoh.open(cfg(False)) as b:
        sb = b.declare_subscriber("bare/ping", zenoh.handlers.FifoChannel(64))
        pong = b.declare_publisher("bare/pong")
        sa = a.declare_subscriber("bare/pong", zenoh.handlers.FifoChannel(64))
        ping = a.declare_publisher("bare/ping")

        def pong_loop():
            for _ in range(n):
                pong.put(sb.recv().payload.to_bytes())

        th = threading.Thread(target=pong_loop, daemon=True)
        time.sleep(1.0)
        th.start()
        payload = b"x" * 300
        ts = []
        for _ in range(n):
            t = time.perf_counter()
            ping.put(payload)
            sa.recv()
            ts.append(time.perf_counter() - t)
        th.join(2.0)
        return ts


def _pingpong_fleet(port, n, codec=True):
    """The same through fleet.transport.Bus (callback -> queue -> node thread), with
    (``codec``) the project's encode / schema validation / decode on both sides."""
    from fleet.messages import decode, encode, key_for
    from fleet.transport import Bus, TransportConfig

    m = "bench"
    clock_key = key_for(m, "clock")
    pose_key = key_for(m, "pose", "r0")
    pose = {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "map", "pose": {"position": {"x": 1.0, "y": 2.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "mission": m, "robot": "r0", "tick": 0, "sim_time": 0.0, "state": "moving", "trail": [[0.0, 1.0, 2.0]]}
    raw = b"x" * 300
    with Bus(TransportConfig(listen=(f"tcp/127.0.0.1:{port}",))) as base, Bus(TransportConfig(connect=(f"tcp/127.0.0.1:{port}",))) as robot:
        base.subscribe(pose_key)
        robot.subscribe(clock_key)

        def robot_loop():
            for _ in range(n):
                it = robot.get(2.0)
                if it is None:
                    return
                if codec:
                    c = decode(it.key, it.payload)
                    pose["tick"] = c["tick"]
                    robot.put(pose_key, encode("foxglove.PoseInFrame", pose))
                else:
                    robot.put(pose_key, it.payload)

        th = threading.Thread(target=robot_loop, daemon=True)
        time.sleep(1.0)
        th.start()
        ts = []
        for k in range(n):
            t = time.perf_counter()
            if codec:
                base.put(clock_key, encode("fleet.Clock", {"mission": m, "tick": k, "sim_time": k * 0.5, "dt": 0.5, "stop": False}))
            else:
                base.put(clock_key, raw)
            it = base.get(2.0)
            if it is None:
                break
            if codec:
                decode(it.key, it.payload)
            ts.append(time.perf_counter() - t)
        th.join(2.0)
        return ts


def bench_roundtrip(n):
    from fleet.transport import free_port

    print("== round trip base -> robot -> base (loopback, two sessions in one process)")
    bare = statistics.median(_pingpong_bare(free_port(), n))
    bus = statistics.median(_pingpong_fleet(free_port(), n, codec=False))
    ours = statistics.median(_pingpong_fleet(free_port(), n, codec=True))
    print(f"bare zenoh-python ping-pong (FIFO handlers, raw bytes): median {bare * 1e6:.0f} us")
    print(f"fleet Bus, raw bytes:                                  median {bus * 1e6:.0f} us = {bus / bare:.2f} x bare")
    print(f"fleet Bus + encode/validate/decode (clock, pose):      median {ours * 1e6:.0f} us = {ours / bare:.2f} x bare (target <= 1.5)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 30])
    ap.add_argument("--pings", type=int, default=2000)
    ap.add_argument("--foxglove", action="store_true", help="only the live-view overhead (default --robots 30)")
    ap.add_argument("--repeat", type=int, default=None, help="with --foxglove: runs of each, alternating (default 2); "
                    "with --distributed: runs of each row, the central planner and the mission alternating, and their medians (default 1)")
    ap.add_argument("--distributed", action="store_true", help="only the distributed-planning figure")
    a = ap.parse_args()
    if a.foxglove:
        bench_live(a.robots if a.robots != [10, 30] else [30], a.repeat or 2)
        return
    if a.distributed:
        bench_distributed(a.robots, repeat=a.repeat or 1)
        return
    bench_roundtrip(a.pings)
    bench_missions(a.robots)
    bench_distributed(a.robots)


if __name__ == "__main__":
    main()
