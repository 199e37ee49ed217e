"""Zenoh TLS with mutual authentication (mTLS), with real processes.

A throwaway PKI made with ``trustme``: a CA, a router certificate for 127.0.0.1 and
localhost, client certificates from the same CA for the base station and the robots,
and an unrelated "rogue" CA with its own client certificate. PEM files in tmp_path.

- ``test_mission_over_mtls_refuses_rogues``: ``fleet router`` listens on
  ``tls/127.0.0.1:PORT`` only, with ``enable_mtls``; the base station, the robots and a
  watcher are its clients with CA-signed certificates. While the mission starts and
  runs, three rogues dial the router: (a) TLS, right CA, no client certificate;
  (b) TLS with a client certificate from the rogue CA; (c) plain TCP to the same port.
  In client mode every attempt fails to open (zenoh.open raises); in peer mode the
  session opens but links to nobody, and what it publishes (a stop clock, a plan for
  r0, a valid pose of a robot r7, marked payloads) reaches nobody. The mission
  completes, the log is complete, holds no rogue payload and has the offline metrics.
  Positive control: the watcher (same endpoint, same config but for nothing) links to
  the router, receives the mission's clock, and its own r7 pose is in the log.
- ``test_client_refuses_a_router_it_cannot_verify``: the other direction. A proper
  client refuses a router whose certificate comes from another CA, or from the right
  CA but for another name (zenoh checks IP addresses against the certificate's IP
  SANs); with ``verify_name_on_connect: false`` the wrong name is accepted.

All traffic on 127.0.0.1. Every subprocess is bounded by timeouts and killed in a
``finally``. See docs/security.md.
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
import trustme  # in the [test] extra: a missing one is an error, not a skip
import yaml
from test_isolation_auth import _metrics, _pose, _rogue_messages  # the same rogue, over TLS

from fleet.generate import random_office
from fleet.messages import decode, key_for
from fleet.mission import run_mission
from fleet.recording import read_log
from fleet.scenario import load_scenario, scenario_to_dict
from fleet.transport import Bus, TransportConfig, TransportError, free_port
from harness.procs import processes_named, reap
from harness.procs import wait_listening as _wait_listening
from harness.procs import wait_scenario as _wait_scenario

METRICS = ("d_max", "d_tot", "T", "C_mean", "C_min", "O_mean", "R", "goal_link")
SCN = (3, 4)  # a small office (goals, seed), as in tests/test_isolation_auth.py
ROGUES = ("no-cert", "rogue-ca", "plain-tcp")
# Why the router's TLS layer drops each rogue (rustls errors, in its RUST_LOG=zenoh_link_tls=warn output).
REFUSAL = {"no-cert": "peer sent no certificates", "rogue-ca": "invalid peer certificate: UnknownIssuer", "plain-tcp": "InvalidContentType"}


# ------------------------------------------------------------------ certificates and configs


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> dict:
    """PEM files: the fleet CA, the router's cert/key (127.0.0.1, localhost), a client
    cert/key for the base station and one for the robots, and an unrelated CA with its
    own client cert/key (the rogue)."""
    d = tmp_path_factory.mktemp("pki")
    ca = trustme.CA(organization_name="fleet test CA")
    rogue_ca = trustme.CA(organization_name="rogue CA")
    out = {"ca": d / "ca.pem", "rogue_ca": d / "rogue-ca.pem"}
    ca.cert_pem.write_to_path(str(out["ca"]))
    rogue_ca.cert_pem.write_to_path(str(out["rogue_ca"]))
    for name, issuer, ids in (
        ("router", ca, ("127.0.0.1", "localhost")),
        ("base", ca, ("base.fleet.test",)),
        ("robot", ca, ("robot.fleet.test",)),
        ("rogue", rogue_ca, ("robot.fleet.test",)),
        ("fake_router", rogue_ca, ("127.0.0.1", "localhost")),  # right names, wrong CA
        ("misnamed_router", ca, ("elsewhere.fleet.test",)),  # right CA, wrong name
    ):
        cert = issuer.issue_cert(*ids)
        out[name] = d / f"{name}.pem"
        out[name + "_key"] = d / f"{name}.key"
        cert.cert_chain_pems[0].write_to_path(str(out[name]))
        cert.private_key_pem.write_to_path(str(out[name + "_key"]))
        out[name + "_key"].chmod(0o600)
    return out


def _config(mode: str, *, listen=(), connect=(), tls: dict | None = None) -> dict:
    """A Zenoh config: multicast scouting off, 2 s lease, optional transport/link/tls."""
    link = {"tx": {"lease": 2000}}
    if tls is not None:
        link["tls"] = {k: str(v) if isinstance(v, Path) else v for k, v in tls.items()}
    return {
        "mode": mode,
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": link},
    }


def _write(path: Path, cfg: dict) -> Path:
    path.write_text("// written by tests/test_tls.py\n" + json.dumps(cfg, indent=2) + "\n")
    return path


def _router_tls(pki, cert="router") -> dict:
    return {"root_ca_certificate": pki["ca"], "listen_certificate": pki[cert], "listen_private_key": pki[cert + "_key"], "enable_mtls": True}


def _client_tls(pki, who: str) -> dict:
    # enable_mtls on the client too: without it, zenoh does not present the client certificate.
    return {"root_ca_certificate": pki["ca"], "connect_certificate": pki[who], "connect_private_key": pki[who + "_key"], "enable_mtls": True}


def _configs(d: Path, pki, port: int) -> dict:
    """router, base, robot, watch, and each rogue in client and in peer mode. A rogue's
    config is the robot's with only the certificate part (or the scheme) changed."""
    ep = f"tls/127.0.0.1:{port}"
    robot = _config("client", connect=[ep], tls=_client_tls(pki, "robot"))
    rogue = {
        # (a) right CA (it can check the router), no client certificate
        "no-cert": _config("client", connect=[ep], tls={"root_ca_certificate": pki["ca"]}),
        # (b) a client certificate from an unrelated CA; it still checks the router with the right CA
        "rogue-ca": _config("client", connect=[ep], tls=dict(_client_tls(pki, "robot"), connect_certificate=pki["rogue"], connect_private_key=pki["rogue_key"])),
        # (c) plain TCP to the router's port
        "plain-tcp": _config("client", connect=[f"tcp/127.0.0.1:{port}"]),
    }
    out = {
        "router": _write(d / "router.json5", _config("router", listen=[ep], tls=_router_tls(pki))),
        "base": _write(d / "base.json5", _config("client", connect=[ep], tls=_client_tls(pki, "base"))),
        "robot": _write(d / "robot.json5", robot),
        "watch": _write(d / "watch.json5", robot),
    }
    for name, cfg in rogue.items():
        out[name] = _write(d / f"rogue-{name}-client.json5", cfg)
        peer = copy.deepcopy(cfg)
        peer["mode"] = "peer"  # a peer does not give up: it opens, then keeps redialling
        out[name + "/peer"] = _write(d / f"rogue-{name}-peer.json5", peer)
    return out


# ------------------------------------------------------------------ helpers


def _try_client(cfg: Path) -> str:
    """Open a client-mode session; 'refused' if zenoh.open raises, else what it linked to."""
    try:
        bus = Bus(TransportConfig(config_file=str(cfg))).__enter__()
    except TransportError:
        return "refused"
    try:
        return f"opened, routers={list(bus.session.info.routers_zid())}"
    finally:
        bus.close()


def _links(bus: Bus) -> int:
    return len(list(bus.session.info.routers_zid())) + len(list(bus.session.info.peers_zid()))


def _tail(path: Path, n: int = 2000) -> str:
    try:
        return path.read_text(errors="replace")[-n:]
    except OSError:
        return ""


# ------------------------------------------------------------------ the mission over mTLS


@pytest.mark.slow
def test_mission_over_mtls_refuses_rogues(tmp_path, pki):
    scn_path = tmp_path / "scn.yaml"
    scn_path.write_text(yaml.safe_dump(scenario_to_dict(random_office(*SCN))))
    scn = load_scenario(scn_path)
    off = run_mission(scn, "dpa-fmm")
    n = len(scn.robots)
    port = free_port()
    cfg = _configs(tmp_path, pki, port)
    mission = f"tls-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    log = tmp_path / f"{mission}.mcap"
    marker = f"ROGUE-{uuid.uuid4().hex}"
    msgs = _rogue_messages(scn, mission, marker)
    env = dict(os.environ, RUST_LOG="zenoh_link_tls=warn")  # the router says why it refuses (on stdout)
    procs, buses, rogues, files = [], [], {}, []
    attempts = {name: [] for name in ROGUES}  # client-mode opens during the mission
    sent = {name: 0 for name in ROGUES}
    stop = threading.Event()
    errors = []

    def flood():
        # Peer-mode rogues publish every 0.1 s; a client-mode rogue tries to open about every 1 s.
        last_open = 0.0
        try:
            while not stop.is_set():
                for name, rogue in rogues.items():
                    for key, data in msgs:
                        rogue.put(key, data)
                        sent[name] += 1
                if time.monotonic() - last_open > 1.0:
                    for name in ROGUES:
                        attempts[name].append(_try_client(cfg[name]))
                    last_open = time.monotonic()
                stop.wait(0.1)
        except Exception as e:  # surfaced by the asserts below
            errors.append(repr(e))

    def err(name: str):
        files.append(open(tmp_path / f"{name}.stderr", "w"))
        return files[-1]

    flooder = threading.Thread(target=flood, daemon=True)
    t0 = time.monotonic()
    try:
        router = subprocess.Popen([sys.executable, "-m", "fleet", "router", "--zenoh-config", str(cfg["router"])],
                                  stdout=err("router"), stderr=subprocess.STDOUT, env=env)
        procs.append(router)
        _wait_listening(port, router, timeout=30)
        # (d) positive control: a proper client links to the router.
        watch = Bus(TransportConfig(config_file=str(cfg["watch"]))).__enter__()
        buses.append(watch)
        watch_routers = list(watch.session.info.routers_zid())
        base = subprocess.Popen([sys.executable, "-m", "fleet_basestation", str(scn_path), "--zenoh-config", str(cfg["base"]), "--mission", mission,
                                 "--log", str(log), "--timeout", "90", "--stall-timeout", "10", "--quiet"],
                                stdout=subprocess.DEVNULL, stderr=err("base"))
        procs.append(base)
        _wait_scenario(watch, mission, timeout=30, alive=procs)
        watch.subscribe(f"fleet/{mission}/**")
        # The rogues, before the robots start and until the mission ends.
        for name in ROGUES:
            attempts[name].append(_try_client(cfg[name]))
            rogues[name] = Bus(TransportConfig(config_file=str(cfg[name + "/peer"]))).__enter__()
            buses.append(rogues[name])
        flooder.start()
        # The control's valid pose of r7 is recorded: the log check can see an intruder.
        watch.put(key_for(mission, "pose", "r7"), _pose(mission, "r7", 4.321))
        t_flood = time.monotonic() + 2.0
        while time.monotonic() < t_flood:
            assert all(p.poll() is None for p in procs), "a process ended while the rogues published"
            time.sleep(0.1)
        robots = [subprocess.Popen([sys.executable, "-m", "fleet_robot_agent", "--id", f"r{i}", "--zenoh-config", str(cfg["robot"]), "--mission", mission],
                                   stdout=subprocess.DEVNULL, stderr=err(f"r{i}")) for i in range(n)]
        procs += robots
        # Until the base station ends; a stop clock that got through makes the robots leave early.
        deadline, gone_at = time.monotonic() + 90, None
        while base.poll() is None and time.monotonic() < deadline:
            if gone_at is None and all(r.poll() is not None for r in robots):
                gone_at = time.monotonic()
            if gone_at is not None and time.monotonic() - gone_at > 10:
                break
            time.sleep(0.2)
        code = base.poll()
        rcodes = [r.wait(timeout=20) if code is not None else r.poll() for r in robots]
        stop.set()
        flooder.join(timeout=20)
        rogue_links = {name: _links(r) for name, r in rogues.items()}
        watched = []
        item = watch.get(0.0)
        while item is not None:
            watched.append(item)
            item = watch.get(0.0)
    finally:
        stop.set()
        reap(procs)
        for bus in buses:
            bus.close()
        for f in files:
            f.close()
    elapsed = time.monotonic() - t0
    why = "\n".join(f"--- {p.name}\n{_tail(p)}" for p in sorted(tmp_path.glob("*.stderr")))
    assert not errors, errors
    assert watch_routers, "positive control: a client with a CA-signed certificate did not link to the router"
    # Every rogue was refused, every time, and published into the void.
    for name in ROGUES:
        assert len(attempts[name]) >= 2 and set(attempts[name]) == {"refused"}, f"{name}: client-mode opens {attempts[name]}"
    assert rogue_links == {name: 0 for name in ROGUES}, f"peer-mode rogues linked to {rogue_links}"
    assert min(sent.values()) > 10 * len(msgs), sent
    router_log = (tmp_path / "router.stderr").read_text(errors="replace")
    missing = {name: text for name, text in REFUSAL.items() if text not in router_log}
    assert not missing, f"the router did not log these refusals: {missing}\n{_tail(tmp_path / 'router.stderr')}"
    assert code == 0, f"the mission over mTLS did not complete (base exit {code}, robots {rcodes})\n{why}"
    assert rcodes == [0] * n, f"robot exit codes {rcodes}\n{why}"
    lg = read_log(log)
    assert lg.complete, lg.error
    assert not [m.topic for m in lg.messages if marker.encode() in m.data], "a rogue's payload reached the base station"
    r7 = [decode(m.topic, m.data)["pose"]["position"]["x"] for m in lg.messages if m.topic == key_for(mission, "pose", "r7")]
    assert r7 == [4.321], f"r7 poses in the log (4.321 the control's, 6.789 the rogues'): {r7}"
    # The control received the mission (the base station's clock through the router) and nothing forged.
    assert any(it.key == key_for(mission, "clock") for it in watched), "positive control: the watcher received no clock"
    forged = {d for _, d in msgs}
    assert not [it.key for it in watched if it.payload in forged], "a rogue's message reached a proper client"
    assert lg.metadata["fleet.result"]["invalid_messages"] == "0"
    assert _metrics(lg) == {k: str(v) for k, v in off.metrics.as_dict().items()}
    assert not processes_named(mission), processes_named(mission)
    print(f"mission over mTLS: {elapsed:.1f} s, rogue client opens refused {[len(attempts[k]) for k in ROGUES]}, "
          f"peer-mode puts {sent}")


# ------------------------------------------------------------------ the client checks the router


@pytest.mark.parametrize("router_cert, verify_name, linked", [
    ("router", None, True),            # the real router: the control
    ("fake_router", None, False),      # 127.0.0.1/localhost, but signed by another CA
    ("misnamed_router", None, False),  # the right CA, but not issued for 127.0.0.1
    ("misnamed_router", False, True),  # ... accepted once verify_name_on_connect is off
], ids=["genuine", "other-ca", "wrong-name", "wrong-name-unverified"])
def test_client_refuses_a_router_it_cannot_verify(tmp_path, pki, router_cert, verify_name, linked):
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    router_cfg = _write(tmp_path / "router.json5", _config("router", listen=[ep], tls=_router_tls(pki, router_cert)))
    tls = _client_tls(pki, "robot")
    if verify_name is not None:
        tls["verify_name_on_connect"] = verify_name
    client_cfg = _write(tmp_path / "client.json5", _config("client", connect=[ep], tls=tls))
    got = []
    with Bus(TransportConfig(config_file=str(router_cfg))) as router:
        router.session.declare_subscriber("tls/**", lambda s: got.append(s.payload.to_bytes()))
        try:
            with Bus(TransportConfig(config_file=str(client_cfg))) as client:
                deadline = time.monotonic() + 5.0
                while not got and time.monotonic() < deadline:
                    client.put("tls/check", b"hello")  # again until it arrives (declarations propagate)
                    time.sleep(0.2)
                result = (True, bool(got) and set(got) == {b"hello"})
        except TransportError:
            result = (False, bool(got))
    assert result == ((True, True) if linked else (False, False)), f"(opened, put received) = {result}"
