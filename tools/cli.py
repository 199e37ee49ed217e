"""The ``fleet`` command line. Argument parsing and file I/O live here only; the work is
done by the pure core. Every user error is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

import yaml

from fleet.errors import FleetError, InfeasibleDeployment, ScenarioError
from fleet.experiment import BOUND, NORMALISED, ROW_FIELDS, Case, aggregate, case_seed
from fleet.files import read_yaml_file, write_output
from fleet.generate import LAYOUTS, random_office
from fleet.live import foxglove_address
from fleet.messages import check_name
from fleet.mission import field_cache, problem_of, run_mission
from fleet.names import mission_name
from fleet.planning import ALGORITHMS
from fleet.planning.bounds import lower_bound
from fleet.refit import RefitConfig
from fleet.report import bound_lines, dumps, metrics_table, paper_trends, result_to_dict, results_document
from fleet.scenario import load_scenario, scenario_to_dict
from fleet.signal import signal_from_mapping
from fleet.transport import Bus, TransportConfig, add_transport_options, transport_from_options
from fleet_basestation import run as base_run
from fleet_basestation.launch import LaunchConfig, launch
from fleet_tools.commands import register
from fleet_tools.sweep import run_cases

from .cli_robot import RECOVER_HELP, add_robot_command, run_command
from .cli_ros2 import add_ros2_options, ros2_args, ros2_from_options

__all__ = ["main"]

def _load_signal(path: str | None):
    if path is None:
        return None

    p = Path(path)
    d = read_yaml_file(p, "signal file")
    if d is None:
        raise ScenarioError(f"{p}: empty signal file (expected a signal: mapping)")
    if isinstance(d, dict) and "signal" in d:
        d = d["signal"]
    try:
        return signal_from_mapping(d, where="signal")
    except ScenarioError as e:
        raise ScenarioError(f"{p}: {e}") from None


# ------------------------------------------------------------------ commands


def cmd_scenario_new(a) -> int:
    scn = random_office(a.goals, a.seed, width=a.width, height=a.height, resolution=a.resolution, name=a.name, layout=a.layout, n_robots=a.robots)
    text = yaml.safe_dump(scenario_to_dict(scn), sort_keys=False, default_flow_style=None, width=120)
    if a.output == "-":
        sys.stdout.write(text)
    else:
        write_output(Path(a.output), text)
        print(f"wrote {a.output}: {len(scn.goals)} goals, {len(scn.map.walls)} walls, base station at {scn.base_station}")
    return 0


def _plan_results(scn, algorithms, seed, cache=None):
    results, rows, notes, rows_prior = [], [], [], []
    cache = cache or field_cache(scn)
    for alg in algorithms:
        try:
            res = run_mission(scn, alg, cache)
        except InfeasibleDeployment as e:
            if len(algorithms) == 1:
                raise
            notes.append(f"{alg}: {e}")
            rows.append((alg, None))
            continue
        d = result_to_dict(res, seed)
        results.append(d)
        rows.append((alg, d["metrics"]))
        if "metrics_prior" in d:
            rows_prior.append((alg, d["metrics_prior"]))
        shut = {g for p in res.parts for g in p.cut_off}
        infeasible = [g for g in res.unserved if g not in shut]
        if infeasible:
            notes.append(
                f"{alg}: infeasible deployment: {len(scn.robots)} robots cannot serve goals {infeasible} connected "
                "(the relay chain needs more robots); the rest is planned"
            )
        for part in d["parts"]:
            if part["cut_off_goals"]:
                notes.append(f"{alg}: the obstacle at t = {part['start']:g} s shuts goals {part['cut_off_goals']} off from every robot")
            cond = part["diagnostics"].get("dp_condition")
            if cond and part is d["parts"][0] and alg in ("dp-fmm", "dpa-fmm") and not cond["holds"]:
                notes.append(f"{alg}: d(tau_f)/d_cov = {cond['ratio']} > N = {cond['N']}: the paper's feasibility condition does not hold")
    return results, rows, notes, rows_prior


def cmd_plan(a) -> int:
    scn = load_scenario(a.scenario, signal_override=_load_signal(a.signal))
    algorithms = list(ALGORITHMS) if a.algorithm == "all" else [a.algorithm]
    cache = field_cache(scn)  # shared with the lower bound below: no field solved twice
    results, rows, notes, rows_prior = _plan_results(scn, algorithms, a.seed, cache)
    if a.json and results:
        write_output(Path(a.json), dumps(results_document(results) if a.algorithm == "all" else results[0]))
    world = " (links judged under the world's radio, scenario world.signal)" if rows_prior else ""
    print(metrics_table(rows, title=f"{scn.name}: {len(scn.goals)} goals, {len(scn.robots)} robots{world}"))
    if rows_prior:
        print()
        print(metrics_table(rows_prior, title="the same trajectories as the planner saw them (links under the prior, scenario signal)"))
    if scn.events:
        print(f"replanned at t = {', '.join(f'{e.time:g} s' for e in scn.events)} (obstacle events)")
    else:
        print("\n".join(bound_lines(lower_bound(problem_of(scn, cache.grid), cache).as_dict(), rows)))
    for n in notes:
        print(n)
    if a.json and results:
        print(f"wrote {a.json}")
    return 0


def cmd_experiment(a) -> int:
    if a.runs < 1:
        raise FleetError(f"--runs: must be >= 1, got {a.runs}")
    if a.jobs < 0:
        raise FleetError(f"--jobs: must be >= 1 (or 0 for all cores), got {a.jobs}")
    if any(g < 1 for g in a.goals):
        raise FleetError(f"--goals: every count must be >= 1, got {a.goals}")
    for out in (a.csv, a.json):
        if out and not Path(out).parent.exists():
            raise FleetError(f"{out}: folder {Path(out).parent} does not exist")
    if a.scheduler is not None and a.jobs:
        raise FleetError("--jobs: counts local processes; with --scheduler the cluster's workers run the cases")
    if a.robots is not None and (a.robots < 1 or a.robots > min(a.goals)):
        raise FleetError(f"--robots: must be between 1 and the smallest goal count ({min(a.goals)}), got {a.robots}")
    cases = [Case(n, k, case_seed(a.seed, n, k), a.layout, a.robots) for n in a.goals for k in range(a.runs)]
    # In case order whatever ran them, so the same seed gives the same table.
    rows = run_cases(cases, jobs=a.jobs or os.cpu_count() or 1, scheduler=a.scheduler, quiet=a.quiet)
    agg = aggregate(rows)
    team = f"{a.robots} robots" if a.robots else "one robot per goal"
    for n in a.goals:
        sub = [(alg, dict(m, **{k: m[f"{k}_norm"] for k in NORMALISED})) for (g, alg, m, k) in agg if g == n and alg != BOUND]
        print(metrics_table(sub, title=f"N = {n} goals, {team}, {a.runs} runs ({a.layout} offices; T, C and O normalised per scenario "
                            "to the largest of the planners, as in the paper; raw values in --csv/--json)", t_norm=False))
        failed = {alg for (g, alg) in {(r["goals"], r["algorithm"]) for r in rows if r.get("error")} if g == n}
        if failed:
            print(f"refused or failed on some runs: {', '.join(sorted(failed))} (see below)")
        bound = [m for (g, alg, m, k) in agg if g == n and alg == BOUND]
        if bound:
            raw = [(alg, m) for (g, alg, m, k) in agg if g == n and alg != BOUND]
            print("\n".join(bound_lines(bound[0], raw)) + "  (raw means; T in s)")
        print()
    errors = [r for r in rows if r.get("error")]
    if errors:
        print(f"{len(errors)} runs failed; first: goals={errors[0]['goals']} run={errors[0]['run']} {errors[0]['algorithm']}: {errors[0]['error']}")
    if a.csv:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=ROW_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in ROW_FIELDS})
        write_output(Path(a.csv), buf.getvalue())
        print(f"wrote {a.csv}")
    if a.json:
        write_output(Path(a.json), json.dumps({"version": 1, "rows": rows}, separators=(",", ":")) + "\n")
        print(f"wrote {a.json}")
    return 0


def cmd_demo(a) -> int:
    out = Path(a.dir)
    out.mkdir(parents=True, exist_ok=True)
    scn_path = out / "demo-office.yaml"
    scn = random_office(a.goals, a.seed)
    write_output(scn_path, yaml.safe_dump(scenario_to_dict(scn), sort_keys=False, default_flow_style=None, width=120))
    print(f"generated {scn_path} ({a.goals} goals, seed {a.seed})")
    ns = argparse.Namespace(scenario=str(scn_path), algorithm="all", json=str(out / "demo-plan.json"), seed=a.seed, signal=None)
    code = cmd_plan(ns)
    if code:
        return code

    doc = json.loads(Path(ns.json).read_text())
    print("\nthe paper's trends (Sect. 6) on this office:")
    for ok, text in paper_trends({r["algorithm"]: r["metrics"] for r in doc["results"]}):
        print(f"  {'yes' if ok else 'NO '}  {text}" + ("" if ok else "  (not on this office)"))
    if a.no_mission:
        return 0

    log = out / f"demo-mission-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    print(f"\nthe same office as a mission: 1 base-station process + {len(scn.robots)} robot processes over Zenoh (dpa-fmm)")
    return launch(LaunchConfig(str(scn_path), "dpa-fmm", str(log), a.seed))


def _check_mission(name):
    if name is not None:
        check_name(name, "mission name")


def _mission_of(scenario: str) -> str:
    """The default mission name of ``fleet basestation``: the scenario's name, made a
    mission name (fleet.names.mission_name: 'office.a' -> 'office-a')."""
    return mission_name(load_scenario(scenario).name)


def _check_clock(a) -> None:
    if not math.isfinite(a.pace) or a.pace < 0:
        raise FleetError(f"--pace: must be a finite number >= 0, got {a.pace}")
    if not math.isfinite(a.stall_timeout) or a.stall_timeout <= 0:
        raise FleetError(f"--stall-timeout: must be a finite number > 0, got {a.stall_timeout}")


def cmd_basestation(a) -> int:
    _check_mission(a.mission)
    if not math.isfinite(a.dt) or a.dt <= 0:
        raise FleetError(f"--dt: must be a finite number > 0, got {a.dt}")
    load_check = Path(a.scenario)
    if not load_check.exists():
        raise ScenarioError(f"{load_check}: no such file")
    _check_clock(a)
    mission = a.mission if a.mission is not None else _mission_of(a.scenario)
    return base_run.run(base_run.BaseConfig(a.scenario, a.algorithm, mission, transport_from_options(a), a.log, a.seed, a.dt, timeout=a.timeout, progress=not a.quiet,
                          pace=a.pace, stall_timeout=a.stall_timeout, foxglove=foxglove_address(a.foxglove), refit=_refit_config(a), ros2=ros2_from_options(a),
                          standby=a.standby, expect_standby=a.expect_standby))


def cmd_router(a) -> int:
    if not a.listen and not a.zenoh_config:
        raise FleetError("--listen: give the endpoint(s) to serve, e.g. --listen tcp/0.0.0.0:7447 (or a --zenoh-config)")
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    cfg = TransportConfig(mode="router", listen=tuple(a.listen or ()), connect=tuple(a.connect or ()), config_file=a.zenoh_config, lease_ms=a.lease_ms)
    try:
        with Bus(cfg):
            where = ", ".join(a.listen) if a.listen else a.zenoh_config
            print(f"router: serving {where}; Ctrl-C stops it", flush=True)
            while not stop.wait(0.5):
                pass
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    print("router: stopped", flush=True)
    return 0


def cmd_mission(a) -> int:
    refit = _refit_config(a)  # the rest is checked by launch (check_launch) before any process starts
    ros2_from_options(a)  # a bad --ros2 domain too
    return launch(LaunchConfig(a.scenario, a.algorithm, a.log, a.seed, a.mission, a.timeout, quiet_robots=not a.verbose, zenoh_config=a.zenoh_config,
                               pace=a.pace, stall_timeout=a.stall_timeout, recover=a.recover, peer_wait=a.peer_wait,
                               foxglove=a.foxglove, refit=_refit_args(a) if refit is not None else (), ros2=ros2_args(a), standby=a.standby))


# ------------------------------------------------------------------ parser


def _refit_config(a):
    """The RefitConfig of --refit and its --refit-* options (None without --refit)."""
    given = [f for f in ("refit_every", "refit_seconds", "refit_min", "refit_margin") if getattr(a, f) is not None]
    if not a.refit:
        if given:
            raise FleetError(f"--{given[0].replace('_', '-')}: needs --refit")
        return None
    d = RefitConfig()
    try:
        return RefitConfig(every_reports=a.refit_every if a.refit_every is not None else d.every_reports,
                           every_seconds=a.refit_seconds if a.refit_seconds is not None else d.every_seconds,
                           min_los=a.refit_min if a.refit_min is not None else d.min_los,
                           min_nlos=a.refit_min if a.refit_min is not None else d.min_nlos,
                           margin=a.refit_margin if a.refit_margin is not None else d.margin)
    except FleetError as e:
        raise FleetError(f"--refit: {e}") from None


def _refit_args(a) -> tuple:
    """The --refit options as the base station's command line repeats them."""
    out = ["--refit"]
    for f in ("refit_every", "refit_seconds", "refit_min", "refit_margin"):
        if getattr(a, f) is not None:
            out += [f"--{f.replace('_', '-')}", str(getattr(a, f))]
    return tuple(out)


def _add_refit(p):
    d = RefitConfig()
    p.add_argument("--refit", action="store_true", help="refit the path-loss model to the robots' RSS reports while they deploy (the estimator "
                   "of fleet fit), record each fit on the refit topic, and replan the remaining goals when a fit breaks a link the plan relies on")
    p.add_argument("--refit-every", type=int, metavar="K", help=f"refit after K RSS reports (one per robot and tick; default {d.every_reports})")
    p.add_argument("--refit-seconds", type=float, metavar="S", help=f"... or after S simulated seconds, whichever first (default {d.every_seconds:g})")
    p.add_argument("--refit-min", type=int, metavar="M", help=f"LoS and NLoS samples each needed before the first refit (default {d.min_los})")
    p.add_argument("--refit-margin", type=float, metavar="Z", help="plan with each fit's loss terms (L0, exponents, wall and glass losses) raised by "
                   f"Z standard errors, so that a planned link holds unless the fit is off by more (default {d.margin:g}; 0: the fit itself)")


def _add_foxglove(p, what: str):
    p.add_argument("--foxglove", metavar="[HOST:]PORT", help=f"serve {what} live over the Foxglove WebSocket protocol on PORT "
                   "(127.0.0.1 unless HOST is given, e.g. 0.0.0.0:8765); open ws://HOST:PORT in the Foxglove app")


def _add_clock(p):
    p.add_argument("--pace", type=float, default=0.0, metavar="X", help="simulated seconds per wall-clock second "
                   "(1: real time; default 0: as fast as the robots report)")
    p.add_argument("--stall-timeout", type=float, default=30.0, metavar="S", help="abort the mission after S seconds "
                   "without a pose or path from any robot (default 30)")


def _exit_codes_help() -> str:
    return "exit status: " + "; ".join(f"{code} {what}" for code, what in sorted(base_run.EXIT_CODES.items())) + "."


def _add_scenario_command(sub) -> None:
    """``fleet scenario new``: write a random office."""
    sc = sub.add_parser("scenario", help="make scenario files")
    scs = sc.add_subparsers(dest="scenario_command", metavar="SUBCOMMAND")
    scs.required = True
    new = scs.add_parser("new", help="write a random office scenario (format v1)", description="Write a random office floor "
                         "(rooms, corridors, doors, concrete and glass walls) with goals in reachable free space. "
                         "The same seed gives the same file.")
    new.add_argument("--goals", type=int, required=True, help="number of goals")
    new.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    new.add_argument("--robots", type=int, default=None, metavar="K", help="team size, at most --goals (default one robot per goal); the floor and "
                     "goals are those of the full team, the team the first K start positions")
    new.add_argument("--width", type=float, default=70.0, help="map width [m] (default 70)")
    new.add_argument("--height", type=float, default=50.0, help="map height [m] (default 50)")
    new.add_argument("--resolution", type=float, default=0.25, help="cell size [m] (default 0.25)")
    new.add_argument("--name", default=None, help="scenario name (default <layout>-s<seed>-g<goals>)")
    new.add_argument("--layout", choices=LAYOUTS, default="office", help="office (default): a central passage crossed by two "
                     "corridors, rooms with two doors, open-plan areas, robots at an entrance apart from the base station; "
                     "tree: the layout of fleet 0.1, rooms with one door each and robots at the base station")
    new.add_argument("-o", "--output", required=True, help="output YAML file, or - for stdout")
    new.set_defaults(func=cmd_scenario_new)


def _add_plan_command(sub) -> None:
    """``fleet plan``: plan a scenario offline and print the metrics table."""
    pl = sub.add_parser("plan", help="plan a scenario and print the metrics table", description="Plan a scenario with one "
                        "or all planners, simulate the mission offline (one speed for all robots, replanning at "
                        "obstacle events) and print d_max, d_tot, T, C_mean, C_min, O_mean, R, goal_link as in the "
                        "paper's Table 1.")
    pl.add_argument("scenario", help="scenario YAML (format v1)")
    pl.add_argument("--algorithm", "-a", default="all", choices=("all",) + tuple(ALGORITHMS), help="planner (default all)")
    pl.add_argument("--json", metavar="FILE", help="write the plan/result JSON (v1) with timed trajectories: one planner's object, "
                    "or with --algorithm all {\"version\": 1, \"results\": [...]} (also when only one planner can plan the scenario)")
    pl.add_argument("--seed", type=int, default=0, help="recorded in the JSON; the planners themselves are deterministic")
    pl.add_argument("--signal", metavar="FILE", help="YAML with a signal: section (e.g. from fleet fit) overriding the scenario's")
    pl.set_defaults(func=cmd_plan)


def _add_experiment_command(sub) -> None:
    """``fleet experiment``: the paper's Table 3 sweep."""
    ex = sub.add_parser("experiment", help="the paper's Table 3 sweep", description="Random offices x goal counts x the five "
                        "planners (and the lower bound of routing without connectivity), in parallel over the cores (or on a Dask cluster: --scheduler), averaged as in the paper's Table 3; "
                        "the same --seed gives the same table whatever ran it.")
    ex.add_argument("--goals", type=int, nargs="+", default=[15, 20, 30], help="goal counts (default 15 20 30)")
    ex.add_argument("--runs", type=int, default=50, help="scenarios per goal count (default 50)")
    ex.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    ex.add_argument("--robots", type=int, default=None, metavar="K", help="team size of every scenario (default one robot per goal; "
                    "at most the smallest --goals); planners that need one robot per goal refuse, with their reason")
    ex.add_argument("--jobs", type=int, default=0, help="worker processes (default: all cores)")
    ex.add_argument("--scheduler", metavar="tcp://HOST:8786", help="run the cases on the workers of this Dask scheduler instead "
                    "(needs pip install 'fleet-deploy[cluster]' here and fleet-deploy on every worker)")
    ex.add_argument("--csv", metavar="FILE", help="write per-run rows as CSV")
    ex.add_argument("--json", metavar="FILE", help="write per-run rows as JSON")
    ex.add_argument("--quiet", action="store_true", help="no progress bar")
    ex.add_argument("--layout", choices=LAYOUTS, default="office", help="generated floor family (default office; tree: the layout "
                    "of fleet 0.1, rooms with one door and robots at the base station)")
    ex.set_defaults(func=cmd_experiment)


def _add_mission_command(sub) -> None:
    """``fleet mission``: a mission as real processes on loopback."""
    ms = sub.add_parser("mission", help="run a mission as real processes over Zenoh, recorded to MCAP", description="Start one "
                        "base-station process and one robot-agent process per robot on loopback (a free port, multicast "
                        "scouting off), run the mission to the end, print the metrics and the path of the MCAP log. "
                        "Ctrl-C stops every process and still leaves a readable log.", epilog=_exit_codes_help())
    ms.add_argument("scenario", help="scenario YAML (format v1)")
    ms.add_argument("--algorithm", "-a", default="dpa-fmm", choices=tuple(ALGORITHMS), help="planner (default dpa-fmm)")
    ms.add_argument("--log", metavar="FILE", help="MCAP log to write (default logs/<mission>.mcap)")
    ms.add_argument("--mission", help="mission name, the Zenoh namespace (default <scenario>-<pid>, each run of characters of the scenario's name other than [A-Za-z0-9_-] made a '-')")
    ms.add_argument("--seed", type=int, default=0, help="seeds the robots' multipath draws (default 0)")
    ms.add_argument("--timeout", type=float, default=3600.0, help="wall-time limit of the mission [s] (default 3600)")
    ms.add_argument("--verbose", action="store_true", help="show the robot processes' output")
    ms.add_argument("--recover", choices=("back", "hold"), default="back", help=RECOVER_HELP)
    ms.add_argument("--peer-wait", type=float, default=5.0, metavar="S", help="every robot's --peer-wait: seconds without a new "
                    "path from a peer that a CA-FMM leg waits for the peers' legs planned before it (default 5; raise it on a "
                    "loaded machine when the mission must equal the offline run)")
    _add_refit(ms)
    _add_clock(ms)
    _add_foxglove(ms, "the mission (map, robots, paths, links, goals, relays, events)")
    add_ros2_options(ms, "the mission (the base station publishes every robot's topics)")
    ms.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config for every process (user/password, TLS; see docs/security.md); "
                    "its mode then applies to every process (peer mode: each should listen on tcp/127.0.0.1:0 so robots can link "
                    "to each other; without a file the base station is the router and the robots its clients)")
    ms.add_argument("--standby", action="store_true", help="also start a standby base station that follows the mission and takes over "
                    "under a higher term if the primary dies or hangs (its own log: <log>-standby.mcap); the Zenoh router is then a "
                    "process of its own (fleet router) that both base stations and the robots are clients of (README, 'A standby base station')")
    ms.set_defaults(func=cmd_mission)


def _add_basestation_command(sub) -> None:
    """``fleet basestation``: the base-station process."""
    bs = sub.add_parser("basestation", help="the base-station process (field set-up)", description="Plan centrally, "
                        "send tasks, drive the clock, watch liveliness, replan on a lost robot or a new obstacle, and "
                        "record every message of the mission to MCAP. Robots join with `fleet robot`.", epilog=_exit_codes_help())
    bs.add_argument("scenario", help="scenario YAML (format v1); robots r0..rN-1 are expected, N from the scenario")
    bs.add_argument("--algorithm", "-a", default="dpa-fmm", choices=tuple(ALGORITHMS), help="planner (default dpa-fmm)")
    bs.add_argument("--mission", help="mission name, the Zenoh namespace (default: the scenario name, each run of characters other than [A-Za-z0-9_-] made a '-')")
    bs.add_argument("--log", metavar="FILE", help="MCAP log (default logs/<mission>-<time>.mcap)")
    bs.add_argument("--seed", type=int, default=0, help="recorded; seeds the robots' multipath draws (default 0)")
    bs.add_argument("--dt", type=float, default=0.5, help="simulation time per clock tick [s] (default 0.5)")
    bs.add_argument("--timeout", type=float, default=3600.0, help="wall-time limit [s] (default 3600)")
    bs.add_argument("--quiet", action="store_true", help="no progress lines")
    _add_refit(bs)
    _add_clock(bs)
    _add_foxglove(bs, "the mission (map, robots, paths, links, goals, relays, events)")
    add_ros2_options(bs, "the mission (every robot's topics, as the base station receives them)")
    add_transport_options(bs, "Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (default tcp/127.0.0.1:<any>)", "Zenoh endpoint to connect to, e.g. a zenohd router")
    bs.add_argument("--standby", action="store_true", help="join the mission as a standby: follow the primary base station (record every "
                    "message, keep a replica of its state), publish nothing, and take over under the next term when the primary's "
                    "liveliness token goes; the primary then steps down if it comes back (exit status 6)")
    bs.add_argument("--expect-standby", action="store_true", help="the primary's start-up also waits for a standby's token (what fleet mission --standby passes)")
    bs.set_defaults(func=cmd_basestation)


def _add_router_command(sub) -> None:
    """``fleet router``: a Zenoh router."""
    ro = sub.add_parser("router", help="a Zenoh router (stand-in for zenohd, field set-up)", description="Run a Zenoh "
                        "session in router mode: base station and robots connect to it in client mode (--mode client "
                        "--connect tcp/ROUTER:7447). In the field zenohd does the same job; this one needs nothing but "
                        "this package. Multicast scouting is off; it serves only the endpoints given.")
    ro.add_argument("--listen", action="append", metavar="ENDPOINT", help="endpoint to serve, e.g. tcp/0.0.0.0:7447 (repeatable)")
    ro.add_argument("--connect", action="append", metavar="ENDPOINT", help="another router to join (repeatable)")
    ro.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config used instead of the defaults (user/password, TLS)")
    ro.add_argument("--lease-ms", type=int, default=2000, help="Zenoh link lease [ms]: a silent client is dropped after it (default 2000)")
    ro.set_defaults(func=cmd_router)


def _add_demo_command(sub) -> None:
    """``fleet demo``: generate, plan with every planner, run as processes."""
    de = sub.add_parser("demo", help="generate an office, plan it with all five planners (the paper's four and chain-vrp), run it as processes")
    de.add_argument("--goals", type=int, default=15)
    de.add_argument("--seed", type=int, default=3)
    de.add_argument("--dir", default="logs", help="where to write the scenario, plan JSON and mission log (default logs/)")
    de.add_argument("--no-mission", action="store_true", help="plan only; do not run the mission as processes")
    de.set_defaults(func=cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    """The ``fleet`` parser: one subcommand per ``_add_*`` step, in the order ``--help`` lists them."""
    p = argparse.ArgumentParser(
        prog="fleet",
        description="Communication-aware deployment of robot teams: plan (FMM, CA-FMM, DP-FMM, DPA-FMM of the paper; CHAIN-VRP, ours), "
        "compare on the paper's metrics, sweep random offices.",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    _add_scenario_command(sub)
    _add_plan_command(sub)
    _add_experiment_command(sub)
    _add_mission_command(sub)
    _add_basestation_command(sub)
    add_robot_command(sub)
    _add_router_command(sub)
    register(sub)
    _add_demo_command(sub)
    return p


def main(argv=None) -> int:
    return run_command(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
