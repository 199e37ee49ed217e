"""The base-station process: wires :class:`basestation.node.BaseStation` to Zenoh and to
the MCAP recorder. ``run(config)`` is the whole process; ``__main__`` parses arguments.
"""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from fleet.errors import FleetError
from fleet.live import live_view, tee
from fleet.messages import MessageError, decode, encode, key_for, parse_key, schema_for_kind
from fleet.recording import Recorder
from fleet.refit import RefitConfig
from fleet.scenario import load_scenario, scenario_to_dict
from fleet.transport import Bus, TransportConfig

from .node import DT, BaseStation, _index

__all__ = ["BaseConfig", "run", "EXIT_OK", "EXIT_ABORTED", "EXIT_UNVISITED", "EXIT_INTERRUPTED", "EXIT_CODES"]

# The exit status of `fleet basestation` and of `fleet mission` (which returns the base
# station's). A robot agent has its own: 3 no mission found, 4 base station lost.
EXIT_OK = 0  # the mission ended with every goal visited
EXIT_ABORTED = 1  # aborted: robots never came, a stalled tick, the wall-time limit, a base-station error
EXIT_UNVISITED = 5  # the mission ended with goals unvisited (no robot left can serve them connected, or walls shut them off)
EXIT_INTERRUPTED = 130  # Ctrl-C (SIGINT) or SIGTERM
EXIT_CODES = {EXIT_OK: "every goal visited", EXIT_ABORTED: "aborted (robots did not join, a stall, the wall-time limit, a base-station error)",
              2: "usage error (bad arguments or input file)", EXIT_UNVISITED: "ended with goals unvisited (the output and the log name them and say why)",
              EXIT_INTERRUPTED: "interrupted (Ctrl-C)"}


@dataclass(frozen=True)
class BaseConfig:
    scenario: str
    algorithm: str = "dpa-fmm"
    mission: str | None = None
    transport: TransportConfig = field(default_factory=TransportConfig)
    log: str | None = None
    seed: int = 0
    dt: float = DT
    startup_timeout: float = 120.0  # [s] wall time to wait for every robot
    stall_timeout: float = 30.0  # [s] wall time without a pose or path from any robot before the mission is aborted
    timeout: float = 3600.0  # [s] wall time of the whole mission
    progress: bool = True
    pace: float = 0.0  # simulated seconds per wall-clock second; 0: as fast as the robots go
    foxglove: tuple[str, int] | None = None  # (host, port) of a live view, fed what the log gets
    refit: RefitConfig | None = None  # --refit: refit the signal model to the robots' RSS, replan when it breaks the plan


class _Stop(Exception):
    def __init__(self, why: str, code: int = EXIT_ABORTED):
        super().__init__(why)
        self.code = code


def refit_summary(refits: list, prior, world=None) -> str:
    """What --refit did, for the terminal: refits, replans, the last model next to the prior
    (and the world's, when the scenario gives it)."""
    ok = [r for r in refits if not r.get("error")]
    lines = [f"refits: {len(refits)} ({len(refits) - len(ok)} failed), replans they triggered: {sum(1 for r in ok if r['replan'])}"]
    if ok:
        last = ok[-1]
        lines.append(f"  last fit at t = {last['sim_time']:g} s, {last['samples']} samples ({last['samples_los']} LoS, {last['samples_nlos']} NLoS):")
        for k in ("l0_db", "n_los", "n_nlos", "wall_db", "glass_db", "sigma2_los", "sigma2_nlos"):
            se = last["stderr"].get(k)
            w = f"   world {getattr(world, k):8.3f}" if world is not None else ""
            lines.append(f"    {k:<12} {last['params'][k]:8.3f} {f'+- {se:.3f}' if se is not None else '(prior)':>10}   prior {getattr(prior, k):8.3f}{w}")
    return "\n".join(lines)


def run(cfg: BaseConfig, out=sys.stdout) -> int:
    scn = load_scenario(cfg.scenario)
    mission = cfg.mission or scn.name
    log_path = Path(cfg.log) if cfg.log else Path("logs") / f"{mission}-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    node = BaseStation(scn, cfg.algorithm, mission, cfg.seed, cfg.dt, refit=cfg.refit)
    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    pfx = f"fleet/{mission}/"
    status = EXIT_OK
    try:
        with live_view(cfg.foxglove, out) as live, Recorder(log_path) as rec, Bus(cfg.transport) as bus:
            rec = tee(rec, live)  # the live view (if any) is fed every message the log gets
            rec.add_metadata(
                "fleet.scenario",
                {"yaml": yaml.safe_dump(scenario_to_dict(scn), sort_keys=False), "mission": mission, "algorithm": cfg.algorithm, "seed": str(cfg.seed)},
            )

            def publish(items):
                for kind, robot, obj in items:
                    key = key_for(mission, kind, robot)
                    data = encode(schema_for_kind(kind), obj)
                    bus.put(key, data)
                    rec.write(key, schema_for_kind(kind), data, time.time_ns())

            def log(level: int, text: str):
                now = time.time_ns()
                obj = {"timestamp": {"sec": now // 10**9, "nsec": now % 10**9}, "level": level, "message": text[:4000], "name": "basestation", "file": "basestation/run.py", "line": 0}
                rec.write("/log", "foxglove.Log", encode("foxglove.Log", obj), now)

            def aborted_in_log(why: str) -> None:
                try:
                    publish([("event", None, node.event("mission_aborted", None, sorted(set(range(len(scn.goals))) - node.visited), why))])
                    log(4, f"mission aborted: {why}")
                except Exception:
                    pass  # the transport may be gone: the stderr line still says it

            scen = encode("fleet.Scenario", node.scenario_msg())
            bus.subscribe(pfx + "robot/**")
            bus.watch_liveliness(pfx + "alive/*")
            bus.queryable(key_for(mission, "scenario"), lambda: scen)
            bus.token(key_for(mission, "alive"))
            bus.put(key_for(mission, "scenario"), scen)
            rec.write(key_for(mission, "scenario"), "fleet.Scenario", scen, time.time_ns())
            print(f"base station: mission {mission}, {node.n} robots expected, {cfg.algorithm}, log {log_path}", file=out, flush=True)

            progress = {"t": time.monotonic()}  # last pose or path from a robot

            def handle(item) -> None:
                if item.kind in ("alive", "gone"):
                    try:
                        _, _, who = parse_key(item.key)
                    except MessageError:
                        return
                    i = None if who is None else _index(who, node.n)
                    if i is None:
                        return
                    items = node.on_alive(i) if item.kind == "alive" else node.on_gone(i)
                    for _, _, ev in items:
                        log(3 if item.kind == "gone" else 2, ev["detail"])
                    publish(items)
                    return
                try:
                    _, kind, who = parse_key(item.key)
                    schema = schema_for_kind(kind)
                except MessageError as e:
                    node.invalid += 1
                    log(3, f"dropped message: {e}")
                    return
                rec.write(item.key, schema, item.payload, item.recv_ns)
                try:
                    msg = decode(item.key, item.payload)
                except MessageError as e:
                    node.invalid += 1
                    log(3, f"dropped invalid message: {e}")
                    return
                try:
                    if kind == "pose":
                        publish(node.on_pose(msg))
                        progress["t"] = time.monotonic()
                    elif kind == "path":
                        node.on_path(msg)
                        progress["t"] = time.monotonic()
                    elif kind == "obstacle":
                        publish(node.on_obstacle(msg))
                    elif kind == "rss":
                        node.on_rss(msg)
                except (FleetError, ValueError) as e:
                    node.invalid += 1
                    log(3, f"dropped {kind} message it cannot act on: {e}")

            try:
                # Start-up: every robot alive (its subscriptions are declared before its token).
                t0 = time.monotonic()
                while len(node.alive) < node.n:
                    if stop["flag"]:
                        raise _Stop("interrupted during start-up", EXIT_INTERRUPTED)
                    if time.monotonic() - t0 > cfg.startup_timeout:
                        missing = sorted(set(range(node.n)) - node.alive)
                        raise _Stop(f"robots {[f'r{i}' for i in missing]} did not join within {cfg.startup_timeout:g} s")
                    item = bus.get(0.2)
                    if item is not None:
                        handle(item)
                startup = time.monotonic() - t0
                print(f"base station: all {node.n} robots joined in {startup:.1f} s", file=out, flush=True)
                publish([("event", None, node.event("mission_start", None, [], f"{node.n} robots, {len(scn.goals)} goals"))])
                publish(node.plan_round("initial plan"))
                publish(node.next())
                t_start = time.monotonic()
                t_tick = t_start
                last_print = 0.0
                while not node.done:
                    if stop["flag"]:
                        raise _Stop("interrupted", EXIT_INTERRUPTED)
                    now = time.monotonic()
                    if now - t_start > cfg.timeout:
                        raise _Stop(f"mission ran past its {cfg.timeout:g} s wall-time limit")
                    if now - max(t_tick, progress["t"]) > cfg.stall_timeout:
                        late = sorted(i for i in node.alive if node.reported.get(i, -1) < node.tick)
                        raise _Stop(f"tick {node.tick} stalled for {cfg.stall_timeout:g} s waiting for {[f'r{i}' for i in late]}")
                    item = bus.get(0.05)
                    if item is not None:
                        handle(item)
                        # Drain what is queued before deciding on the tick.
                        while True:
                            more = bus.get(0.0)
                            if more is None:
                                break
                            handle(more)
                    if node.tick_complete():
                        # --pace: a tick no sooner than dt / pace after the previous one
                        due = t_tick + node.dt / cfg.pace if cfg.pace > 0 else 0.0
                        if time.monotonic() >= due:
                            items = node.next()
                            publish(items)
                            for kind, _, obj in items:
                                if kind == "refit":
                                    log(3 if obj.get("error") else 2, obj["detail"])
                            t_tick = time.monotonic()
                        else:
                            time.sleep(min(0.01, due - time.monotonic()))
                    if cfg.progress and (time.monotonic() - last_print > 1.0 or node.done):
                        last_print = time.monotonic()
                        c, n = node.connected_now()
                        print(f"  t = {node.tick * node.dt:7.1f} s   goals {len(node.visited)}/{len(scn.goals)}   connected {c}/{n}   lost {len(node.lost)}", file=out, flush=True)
                if node.aborted is not None:  # its mission_aborted event is out already
                    log(4, f"mission aborted: {node.aborted}")
                    raise _Stop(node.aborted)
                wall = time.monotonic() - t_start
                m = node.metrics()
                m_prior = None if scn.world_signal == scn.signal else node.metrics(scn.signal)
                log(2, f"mission done: {m.as_dict()}")
                rec.add_metadata("fleet.result", {k: str(v) for k, v in m.as_dict().items()} | {"wall_s": f"{wall:.3f}", "startup_s": f"{startup:.3f}", "invalid_messages": str(node.invalid)})
            except _Stop as e:
                if node.aborted is None:
                    aborted_in_log(str(e))
                raise
    except _Stop as e:
        print(f"base station: mission aborted: {e}", file=sys.stderr, flush=True)
        status = e.code
        m = None
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if m is not None:
        from fleet.report import metrics_table

        world = " (links judged under the world's radio, scenario world.signal)" if m_prior is not None else ""
        print(metrics_table([(cfg.algorithm, m.as_dict())], title=f"mission {mission}: {len(scn.goals)} goals, {node.n} robots, {wall:.1f} s wall time{world}"), file=out)
        if m_prior is not None:
            print(metrics_table([(cfg.algorithm, m_prior.as_dict())], title="the same mission as the planner's prior sees it (scenario signal)"), file=out)
        if cfg.refit is not None:
            print(refit_summary(node.refits, scn.signal, scn.world_signal if scn.world is not None else None), file=out)
        lost = ", ".join(f"r{i} at t = {t:g} s" for i, t in sorted(node.lost.items()))
        if lost:
            print(f"robots lost: {lost}", file=out)
        back = ", ".join(f"r{i} lost at t = {a:g} s, back at t = {b:g} s" for i, a, b in node.rejoined)
        if back:
            print(f"robots rejoined: {back}", file=out)
        left = node.unvisited()
        if left:
            print(f"goals not visited: {left}", file=out)
            shadow = node.shadowed()
            for name, goals in (("cannot be served connected by the robots left", node.unserved - shadow), ("shut off by walls", node.cut_off),
                                ("shadowed (its robots drove back out of coverage twice)", shadow)):
                if goals - node.visited:
                    print(f"  {name}: {sorted(goals - node.visited)}", file=out)
            status = EXIT_UNVISITED
        if node.invalid:
            print(f"invalid messages dropped: {node.invalid}", file=out)
    print(f"log: {log_path}", file=out, flush=True)
    return status
