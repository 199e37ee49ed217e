"""``fleet metrics``, ``fleet replay``, ``fleet figure``, ``fleet recover``: the offline
tools over mission logs (MCAP), added to the ``fleet`` command line by
:func:`register`. Argument checks and file I/O live here; the work is done by
:mod:`fleet_tools.logdata` (pure), :mod:`fleet_tools.rerun_export` and :mod:`fleet_tools.figure`.

Every tool reads a damaged log by salvaging what is whole and says in one line what was
lost; bad input (a missing file, a directory, a file that is not MCAP, an MCAP without a
mission) is a one-line error naming the file, exit status 2, and nothing is written.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import time
from pathlib import Path

import zenoh

from fleet.errors import FleetError
from fleet.files import atomic_path, write_output
from fleet.live import foxglove_address, live_view
from fleet.logmerge import merge_logs
from fleet.messages import MessageError, check_name, parse_key
from fleet.names import METRICS
from fleet.recording import read_log, recover
from fleet.report import metrics_table
from fleet.transport import Bus, add_transport_options, transport_from_options

from .figure import load_panels, render
from .logdata import link_states, map_epochs, mission_of, read_mission_log, recompute_metrics, robot_summaries, tick_times, timeline

__all__ = ["register", "cmd_metrics", "cmd_replay", "cmd_figure", "cmd_recover", "republish"]

_ORDER = ("fmm", "ca-fmm", "dp-fmm", "dpa-fmm")
CSV_FIELDS = ("file", "mission", "scenario", "goals", "robots", "algorithm", "d_max", "d_tot", "T", "T_norm", "C_mean", "C_min", "O_mean", "R", "goal_link", "complete")
# The group averages: the metrics, T normalised per scenario instead of T.
_GROUP_KEYS = tuple("T_norm" if k == "T" else k for k in METRICS)


# ------------------------------------------------------------------ helpers


def _check_output(path: str, what: str = "output") -> Path:
    """An output path that can be written: not a directory, its folder exists."""
    p = Path(path)
    if p.is_dir():
        raise FleetError(f"{p}: is a directory ({what} must be a file)")
    if not p.parent.exists():
        raise FleetError(f"{p}: folder {p.parent} does not exist")
    return p


def _warn(msg: str) -> None:
    print(f"fleet: warning: {msg}", file=sys.stderr)


def _damage_line(ml) -> str | None:
    """One line saying what a salvaged log lost (None for a complete log)."""
    if ml.complete:
        return None
    return f"{ml.path}: damaged log, read the {ml.n_messages} whole messages before the damage ({ml.error})"


def _load(path: str, *, rss: bool = False):
    ml = read_mission_log(path, rss=rss)
    line = _damage_line(ml)
    if line:
        _warn(line)
    return ml


# ------------------------------------------------------------------ metrics


def _labels(logs) -> list[str]:
    algs = [ml.algorithm for ml in logs]
    if len(set(algs)) == len(algs):
        return algs
    names = [ml.path.name for ml in logs]
    if len(set(names)) == len(names):
        return names
    return [str(ml.path) for ml in logs]


def _recorded_diff(ml, metrics: dict) -> list[str]:
    """Metrics that differ from the mission's own ``fleet.result`` record."""
    out = []
    for k, v in metrics.items():
        rec = ml.result.get(k)
        if rec is None:
            continue
        try:
            same = math.isclose(float(rec), float(v), rel_tol=0, abs_tol=1e-9)
        except ValueError:
            same = False
        if not same:
            out.append(f"{k} {v} (recorded {rec})")
    return out


def log_entries(paths) -> list[dict]:
    """Read every log and recompute its metrics: [{ml, metrics (MissionMetrics), row}]."""
    logs = [_load(p) for p in paths]
    out = []
    for ml in logs:
        m = recompute_metrics(ml)
        out.append({"ml": ml, "m": m, "d": m.as_dict()})
    tmax: dict = {}
    for e in out:
        key = (e["ml"].scenario.name, e["ml"].n_goals)
        tmax[key] = max(tmax.get(key, 0.0), e["d"]["T"])
    for e in out:
        t = tmax[(e["ml"].scenario.name, e["ml"].n_goals)]
        e["T_norm"] = round(e["d"]["T"] / t, 4) if t > 0 else 1.0
    return out


def group_by_goals(entries) -> list[tuple[int, str, dict, int]]:
    """Mean metrics per (goals, algorithm), T normalised per scenario (like Table 3)."""
    keys = sorted({(e["ml"].n_goals, e["ml"].algorithm) for e in entries}, key=lambda k: (k[0], _ORDER.index(k[1]) if k[1] in _ORDER else len(_ORDER), k[1]))
    out = []
    for n, alg in keys:
        sel = [dict(e["d"], T_norm=e["T_norm"]) for e in entries if e["ml"].n_goals == n and e["ml"].algorithm == alg]
        out.append((n, alg, {k: sum(r[k] for r in sel) / len(sel) for k in _GROUP_KEYS}, len(sel)))
    return out


def refit_table(ml, label: str) -> str:
    """What --refit did in a mission: fits, replans, the final model next to the prior
    (and the world's, when the scenario gives it)."""
    ok = [r for r in ml.refits if not r.get("error")]
    replans = sum(1 for r in ok if r["replan"])
    lines = [f"{label}: {len(ml.refits)} refits ({len(ml.refits) - len(ok)} failed), {replans} replans triggered"]
    if not ok:
        return lines[0]
    last = ok[-1]
    world = ml.scenario.world
    lines.append(f"  final fit at t = {last['sim_time']:g} s, {last['samples']} samples ({last['samples_los']} LoS, {last['samples_nlos']} NLoS):")
    lines.append(f"  {'parameter':<12} {'fitted':>9} {'std err':>9} {'prior':>9}" + (f" {'world':>9}" if world is not None else ""))
    for k in ("l0_db", "n_los", "n_nlos", "wall_db", "glass_db", "sigma2_los", "sigma2_nlos"):
        se = last["stderr"].get(k)
        w = f" {getattr(world, k):>9.3f}" if world is not None else ""
        lines.append(f"  {k:<12} {last['params'][k]:>9.3f} {f'{se:.3f}' if se is not None else '(prior)':>9} {last['prior'][k]:>9.3f}{w}")
    return "\n".join(lines)


def _refit_json(ml) -> dict:
    """The optional ``refit`` key of a log in ``fleet metrics --json`` (only with refits)."""
    if not ml.refits:
        return {}
    ok = [r for r in ml.refits if not r.get("error")]
    return {"refit": {"fits": len(ml.refits), "failed": len(ml.refits) - len(ok), "replans": sum(1 for r in ok if r["replan"]),
                      "final": ok[-1]["params"] if ok else None, "stderr": ok[-1]["stderr"] if ok else None, "prior": ml.refits[-1]["prior"]}}


def cmd_metrics(a) -> int:
    outs = [(_check_output(f, "--" + flag), flag) for f, flag in ((a.json, "json"), (a.csv, "csv")) if f]
    entries = log_entries(a.logs)
    labels = _labels([e["ml"] for e in entries])
    first = entries[0]["ml"]
    if len(entries) == 1:
        title = f"{first.path}: mission {first.mission}, {first.scenario.name}, {first.n_goals} goals, {first.n_robots} robots (recomputed from the log)"
    else:
        title = f"{len(entries)} logs (metrics recomputed from the logs)"
    print(metrics_table([(lab, e["d"]) for lab, e in zip(labels, entries)], title=title))
    for lab, e in zip(labels, entries):
        ml = e["ml"]
        if ml.result is None:
            print(f"{lab}: the log has no fleet.result (the mission did not finish): metrics of the {ml.end_time:g} s logged")
        else:
            diff = _recorded_diff(ml, e["d"])
            if diff:
                print(f"{lab}: differs from the mission's recorded result: {', '.join(diff)}")
        if ml.invalid:
            print(f"{lab}: {ml.invalid} invalid messages ignored (as the base station ignored them)")
        for ev in ml.events:
            if ev.type == "takeover":  # a standby base station took over (fleet mission --standby)
                print(f"{lab}: takeover at t = {ev.sim_time:g} s: {ev.detail}")
        left = sorted(set(range(ml.n_goals)) - {v.goal for v in ml.visits})
        if left:
            print(f"{lab}: goals not visited: {left}")
        if ml.scenario.world is not None and ml.scenario.world != ml.signal:
            print(f"{lab}: links judged under the world's radio (scenario world.signal), not the planner's prior")
        if ml.refits:
            print(refit_table(ml, lab))
    groups = None
    if a.group_by == "goals":
        groups = group_by_goals(entries)
        for n in sorted({g[0] for g in groups}):
            rows = [(f"{alg} (n={k})", dict(m, T=m["T_norm"])) for (g, alg, m, k) in groups if g == n]
            print()
            print(metrics_table(rows, title=f"N = {n} goals: mean over logs (T normalised per scenario)", t_norm=False))
    for path, flag in outs:
        if flag == "json":
            doc = {
                "version": 1,
                "logs": [
                    {
                        "file": str(e["ml"].path),
                        "label": lab,
                        "mission": e["ml"].mission,
                        "scenario": e["ml"].scenario.name,
                        "algorithm": e["ml"].algorithm,
                        "seed": e["ml"].seed,
                        "goals": e["ml"].n_goals,
                        "robots": e["ml"].n_robots,
                        "complete": e["ml"].complete,
                        "error": e["ml"].error,
                        "metrics": e["d"],
                        "T_norm": e["T_norm"],
                        "recorded": e["ml"].result,
                        **_refit_json(e["ml"]),
                        "per_robot": [{"id": f"r{i}", **{k: round(v, 4) for k, v in pr.items()}} for i, pr in sorted(e["m"].per_robot.items())],
                    }
                    for lab, e in zip(labels, entries)
                ],
            }
            if groups is not None:
                doc["groups"] = [{"goals": n, "algorithm": alg, "logs": k, "metrics": {kk: round(v, 4) for kk, v in m.items()}} for (n, alg, m, k) in groups]
            write_output(path, json.dumps(doc, separators=(",", ":")) + "\n")
        else:
            buf = io.StringIO()
            w = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
            w.writeheader()
            for e in entries:
                ml = e["ml"]
                w.writerow(dict(e["d"], file=str(ml.path), mission=ml.mission, scenario=ml.scenario.name, goals=ml.n_goals, robots=ml.n_robots,
                                algorithm=ml.algorithm, T_norm=e["T_norm"], complete=ml.complete))
            write_output(path, buf.getvalue())
        print(f"wrote {path}")
    return 0


# ------------------------------------------------------------------ replay


def _speed(text: str) -> float:
    if text == "max":
        return math.inf
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not math.isfinite(v) or v <= 0:
        raise FleetError(f"--speed: expected a positive factor (1, 10, ...) or max, got {text!r}")
    return v


def format_timeline(ml, entries, summaries) -> str:
    lines = [f"mission {ml.mission}: {ml.scenario.name}, {ml.algorithm}, {ml.n_goals} goals, {ml.n_robots} robots, seed {ml.seed} ({ml.path}, {ml.n_messages} messages)"]
    lines.append(f"{'t [s]':>9}  event")
    for e in entries:
        lines.append(f"{e.t:9.2f}  {e.text}")
    lines.append("")
    lines.append(f"{'robot':<6} {'d [m]':>8} {'connected':>9} {'relaying':>8}  {'role':<6} goals visited")
    for s in summaries:
        role = "relay" if s.relay else ("lost" if s.lost_at is not None else "")
        goals = ", ".join(str(g) for g in s.goals) or "-"
        extra = f"  (lost at t = {s.lost_at:g} s)" if s.lost_at is not None else ""
        lines.append(f"r{s.robot:<5} {s.d:8.2f} {s.C:9.3f} {s.O:8.3f}  {role:<6} {goals}{extra}")
    return "\n".join(lines)


def cmd_replay(a) -> int:
    rerun_out = _check_output(a.rerun, "--rerun") if a.rerun else None
    if a.mission is not None:
        if not a.zenoh:
            raise FleetError("--mission: renames the mission of a --zenoh replay; add --zenoh")
        check_name(a.mission, "--mission name")
    speed = _speed(a.speed)
    foxglove = foxglove_address(a.foxglove)
    from .cli_ros2 import ros2_from_options

    ros2 = ros2_from_options(a)
    if a.wait is not None and a.wait < 0:
        raise FleetError(f"--wait: must be >= 0, got {a.wait}")
    if a.rss and rerun_out is None:
        raise FleetError("--rss: adds the measured RSS to a --rerun recording; add --rerun OUT.rrd")
    ml = _load(a.log, rss=a.rss)
    epochs = map_epochs(ml.scenario, ml.wall_epochs)
    times = tick_times(ml)
    links = link_states(ml.rows, times, epochs, ml.base, ml.world_signal, with_links=rerun_out is not None)
    reached = links[0] if rerun_out is not None else links
    metrics = recompute_metrics(ml, epochs)
    print(format_timeline(ml, timeline(ml, epochs, reached), robot_summaries(ml, metrics)))
    if rerun_out is not None:
        from .rerun_export import export_rerun

        stats = export_rerun(ml, rerun_out, epochs=epochs, links=links)
        rss_note = f", {stats['rss']} RSS samples" if a.rss else ""
        print(f"wrote {rerun_out}: {ml.n_robots} robots over {len(times)} ticks, {stats['links']} links, {stats['plans']} plans, {stats['events']} events{rss_note} (timeline sim_time)")
    if foxglove is not None:
        served, came, dropped = serve_foxglove(ml, foxglove, speed=speed, wait=60.0 if a.wait is None else a.wait)
        pace = "as fast as possible" if math.isinf(speed) else f"at {speed:g}x the logged pace"
        print(f"served {served} messages to Foxglove {pace}" + (f"; {dropped} dropped (the server fell behind)" if dropped else ""))
    if ros2 is not None:
        from .cli_ros2 import serve_ros2

        fed, published = serve_ros2(ml, ros2, lambda items: paced(items, speed))
        print(f"published {published} ROS 2 messages (from {fed} logged) on ROS domain {ros2.domain} through {ros2.router}")
    if a.zenoh:
        zenoh_wait = 2.0 if a.wait is None else a.wait
        sent, skipped, matched = republish(ml, transport_from_options(a), mission=a.mission, speed=speed, wait=zenoh_wait)
        target = f"fleet/{a.mission or ml.mission}/**"
        pace = "as fast as possible" if math.isinf(speed) else f"at {speed:g}x the logged pace"
        note = f"; {skipped} skipped (/log and other topics outside the fleet key space)" if skipped else ""
        if not matched:
            note += f"; no subscriber showed up within {zenoh_wait:g} s"
        print(f"republished {sent} messages on {target} {pace}{note}")
    return 0


def _republish_items(ml, mission: str | None):
    """(key, payload, log_time_ns) of every message to republish, file order; and the
    number of messages skipped (topics outside the fleet key space, such as /log)."""
    old_pfx = f"fleet/{ml.mission}/"
    items, skipped = [], 0
    for m in ml.messages:
        try:
            parse_key(m.topic)
        except MessageError:
            skipped += 1
            continue
        key, data = m.topic, m.data
        if mission is not None and key.startswith(old_pfx):
            key = f"fleet/{mission}/" + key[len(old_pfx):]
            try:
                obj = json.loads(data)
            except ValueError:
                skipped += 1
                continue
            if isinstance(obj, dict) and "mission" in obj:
                obj["mission"] = mission
            data = json.dumps(obj, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
        items.append((key, data, m.log_time_ns))
    return items, skipped


def paced(items, speed: float, clock=time.monotonic, sleep=time.sleep):
    """Yield ``items`` (tuples whose last field is a log time [ns]) no sooner than their
    log time divided by ``speed`` after the first one (``inf``: no pacing)."""
    t0_wall = clock()
    t0_log = items[0][-1] if items else 0
    for item in items:
        if not math.isinf(speed):
            ahead = (item[-1] - t0_log) / 1e9 / speed - (clock() - t0_wall)
            if ahead > 0:
                sleep(ahead)
        yield item


def serve_foxglove(ml, address, *, speed: float = 1.0, wait: float = 60.0, out=None) -> tuple[int, bool, int]:
    """Serve every logged message to Foxglove viewers at ``address`` (host, port),
    paced by ``speed``, stamped with the time it is served (a live view of the past).

    Waits up to ``wait`` seconds for a viewer to subscribe first. Returns (messages
    served, whether a viewer came, messages dropped because the server fell behind).
    """
    items = [(m.topic, m.schema_name, m.data, m.log_time_ns) for m in ml.messages]
    with live_view(address, out, what=f"the log of mission {ml.mission}") as live:
        live.advertise(dict.fromkeys((topic, schema_name) for topic, schema_name, _, _ in items))
        print(f"waiting up to {wait:g} s for a Foxglove viewer to subscribe (--wait)", file=out, flush=True)
        came = live.wait_for_viewer(wait)
        if not came:
            print("no Foxglove viewer subscribed; serving anyway", file=out, flush=True)
        for topic, schema_name, data, _ in paced(items, speed):
            live.write(topic, schema_name, data, time.time_ns())
    return live.served, came, live.dropped


def republish(ml, transport, *, mission: str | None = None, speed: float = 1.0, wait: float = 2.0, clock=time.monotonic, sleep=time.sleep):
    """Put every logged message back on its Zenoh key (renamed to ``mission`` if given),
    paced by ``log_time_ns`` divided by ``speed`` (``inf``: no pacing).

    Publishers block rather than drop under congestion (a replay must not lose
    messages). Before the first put it waits up to ``wait`` seconds for a subscriber to
    match. Returns (messages sent, messages skipped, whether a subscriber matched).
    """
    items, skipped = _republish_items(ml, mission)
    sent = 0
    with Bus(transport) as bus:
        pubs = {}
        try:
            for key, _, _ in items:
                if key not in pubs:
                    pubs[key] = bus.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            deadline = clock() + wait
            matched = False
            while pubs:
                if any(p.matching_status.matching for p in pubs.values()):
                    matched = True
                    break
                if clock() >= deadline:
                    break
                sleep(0.02)
            if matched:
                sleep(0.05)  # let the remaining subscriptions' declarations arrive too
            for key, data, _ in paced(items, speed, clock, sleep):
                pubs[key].put(data)
                sent += 1
            if items:
                sleep(0.2)  # queued samples leave before the session closes
        finally:
            for p in pubs.values():
                try:
                    p.undeclare()
                except Exception:
                    pass  # the session is closing anyway
    return sent, skipped, matched if items else False


# ------------------------------------------------------------------ figure


def cmd_figure(a) -> int:
    out = _check_output(a.output, "-o")
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in ("png", "pdf", "svg"):
        raise FleetError(f"{out}: unknown figure format {out.suffix or '(no extension)'!r}; use .png, .pdf or .svg")
    panels, notes = load_panels(a.input, a.scenario, loader=_load)
    render(panels, out, fmt=fmt, dpi=a.dpi)
    for n in notes:
        print(n)
    print(f"wrote {out}: {len(panels)} panel{'s' if len(panels) != 1 else ''} ({', '.join(p.title.split(':')[0] for p in panels)})")
    return 0


# ------------------------------------------------------------------ recover


def cmd_recover_merge(a) -> int:
    """``fleet recover --merge PRIMARY STANDBY -o OUT``: one log of a mission with a standby."""
    if len(a.log) != 2:
        raise FleetError(f"--merge: give two logs, the primary's and the standby's (got {len(a.log)})")
    dst = Path(a.output)
    if dst.exists():
        raise FleetError(f"{dst}: already exists (recover never overwrites)")
    _check_output(a.output, "-o")
    for src in a.log:
        if Path(src).resolve() == dst.resolve():
            raise FleetError(f"{dst}: is a source log")
    with atomic_path(dst) as tmp:
        c = merge_logs(a.log[0], a.log[1], tmp)
    print(f"merged {a.log[0]} and {a.log[1]} into {dst}: {c['messages']} messages ({c['from_standby']} from the standby's log, "
          f"{c['from_primary']} only in the primary's; {c['duplicates_dropped']} duplicates and {c['stale_dropped']} messages of a replaced term left out)")
    return 0


def cmd_recover(a) -> int:
    if a.merge:
        return cmd_recover_merge(a)
    if len(a.log) != 1:
        raise FleetError(f"recover: one log (or --merge PRIMARY STANDBY), got {len(a.log)}")
    a.log = a.log[0]
    src = Path(a.log)
    dst = Path(a.output)
    if dst.exists():
        raise FleetError(f"{dst}: already exists (recover never overwrites)")
    _check_output(a.output, "-o")
    log = read_log(src)
    mission, _, _ = mission_of(log)
    if src.resolve() == dst.resolve():
        raise FleetError(f"{dst}: is the source log")

    with atomic_path(dst) as tmp:
        n = recover(src, tmp)
        if dst.exists():
            raise FleetError(f"{dst}: appeared while recovering (recover never overwrites)")
    print(f"recovered {n} messages of mission {mission} from {src} into {dst}")
    if log.complete:
        print("nothing lost: the log was already complete")
    else:
        kept = log.bytes_salvaged
        print(f"lost: everything after byte {kept} of {log.file_size} ({log.file_size - kept} bytes): {log.error}")
    return 0


# ------------------------------------------------------------------ parsers


def register(sub) -> None:
    """Add ``metrics``, ``replay``, ``figure`` and ``recover`` to the ``fleet`` subparsers."""
    me = sub.add_parser(
        "metrics",
        help="recompute a mission's metrics from its MCAP log",
        description="Recompute d_max, d_tot, T, C_mean, C_min, O_mean, R and goal_link from mission logs alone "
        "(trajectories from the poses, visits from the goal events, the scenario and signal from the log; no "
        "planner), one column set per log, side by side. A damaged log is read up to the damage.",
    )
    me.add_argument("logs", nargs="+", metavar="LOG.mcap", help="mission logs (fleet mission --log)")
    me.add_argument("--json", metavar="FILE", help="write the metrics (and per-robot d, C, O) as JSON")
    me.add_argument("--csv", metavar="FILE", help="write one CSV row per log")
    me.add_argument("--group-by", choices=("goals",), help="also average per number of goals and algorithm, T normalised per scenario (like the paper's Table 3)")
    me.set_defaults(func=cmd_metrics)

    rp = sub.add_parser(
        "replay",
        help="timeline of a mission log; export to Rerun; republish over Zenoh",
        description="Print what happened in a mission (start, plans and replans, goals reached, robots losing and "
        "regaining the link to the base station, robots lost, obstacles, the end) and per-robot summaries. "
        "--rerun writes a Rerun recording; --zenoh puts every logged message back on its key.",
    )
    rp.add_argument("log", metavar="LOG.mcap", help="mission log")
    rp.add_argument("--rerun", metavar="OUT.rrd", help="write a Rerun recording (timeline sim_time): map, RSS heatmap, robots, plans, links, events")
    rp.add_argument("--rss", action="store_true", help="with --rerun: also the RSS each robot measured to the base station, over time (parses every RSS report: slower)")
    rp.add_argument("--zenoh", action="store_true", help="republish every logged message on its Zenoh key")
    rp.add_argument("--mission", metavar="NEW", help="with --zenoh: republish under this mission name (keys and mission fields rewritten)")
    rp.add_argument("--foxglove", metavar="[HOST:]PORT", help="serve the log live over the Foxglove WebSocket protocol on PORT, at --speed "
                    "(127.0.0.1 unless HOST is given); open ws://HOST:PORT in the Foxglove app")
    from .cli_ros2 import add_ros2_options

    add_ros2_options(rp, "the log (its ROS 2 view, paced by --speed)")
    rp.add_argument("--speed", default="1", metavar="1|10|max", help="with --zenoh, --foxglove or --ros2: pace factor on the logged receive times, or max (default 1)")
    rp.add_argument("--wait", type=float, default=None, metavar="S", help="wait up to S seconds for a subscriber before publishing "
                    "(default 2 with --zenoh, 60 for a Foxglove viewer with --foxglove)")
    add_transport_options(rp, "Zenoh endpoint to listen on (default tcp/127.0.0.1:<any>)", "Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 or a router")
    rp.set_defaults(func=cmd_replay)

    fg = sub.add_parser(
        "figure",
        help="paths on the map and per-robot d, C, O bars (the paper's Fig. 6)",
        description="Draw a plan/result JSON (fleet plan --json; one row per algorithm) or a mission log: walls "
        "(concrete dark, glass light blue), base station (green square), starts (red crosses), goals (blue "
        "circles), relay positions (red circles), paths solid where connected to the base station and dashed "
        "where not, and per-robot bars of d / d_max, C and O. Needs matplotlib.",
    )
    fg.add_argument("input", metavar="PLAN.json|LOG.mcap", help="plan/result JSON v1 or a mission log")
    fg.add_argument("-o", "--output", required=True, metavar="FIG.png", help="figure file (.png, .pdf or .svg)")
    fg.add_argument("--scenario", metavar="FILE", help="the scenario YAML of a plan JSON (the JSON holds no map); not needed for logs")
    fg.add_argument("--dpi", type=int, default=150, help="resolution of a PNG (default 150)")
    fg.set_defaults(func=cmd_figure)

    rc = sub.add_parser(
        "recover",
        help="rewrite what is whole in a damaged log as a complete MCAP",
        description="Salvage every whole message, the metadata and the schemas of a truncated or damaged log into a "
        "new, complete, indexed MCAP file (never over an existing file), and say what was lost.",
    )
    rc.add_argument("log", metavar="LOG.mcap", nargs="+", help="damaged (or complete) mission log (with --merge: PRIMARY.mcap STANDBY.mcap)")
    rc.add_argument("--merge", action="store_true", help="merge the primary's log (salvaged up to its crash) and the standby's of one "
                    "mission (fleet mission --standby) into one log: no message twice, none of a replaced term")
    rc.add_argument("-o", "--output", required=True, metavar="FIXED.mcap", help="new file to write (must not exist)")
    rc.set_defaults(func=cmd_recover)
