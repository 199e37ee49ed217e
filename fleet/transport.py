"""Zenoh transport adapter: one session per process, samples handed to a queue.

Defaults (docs/contracts.md): peer mode, multicast scouting off, explicit loopback
endpoints, a 2 s link lease (a hung peer is noticed after ~2 s, a killed one at once).
Any Zenoh JSON5 config file can replace the defaults (client mode to a zenohd router,
TLS, user/password), given with ``config_file``; ``listen``/``connect``, when given,
replace the file's endpoints.

Zenoh callbacks never block and never call Zenoh: they put ``Inbound`` records on a
``queue.Queue`` that the node's thread drains. Sessions are context managers and are
always closed.
"""

from __future__ import annotations

import fnmatch
import json
import os
import queue
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from .errors import FleetError

__all__ = ["TransportConfig", "Inbound", "Bus", "free_port", "TransportError", "DROP_ENV", "MISS_ENV", "add_transport_options", "transport_from_options"]

DROP_ENV = "FLEET_TEST_DROP"  # test hook: key patterns whose samples and query replies a process drops (Bus)
MISS_ENV = "FLEET_TEST_MISS"  # test hook: key patterns whose samples a process misses (as if put before it subscribed); queries still reach them


class TransportError(FleetError):
    """The Zenoh session could not be opened or configured."""


@dataclass(frozen=True)
class TransportConfig:
    """How a process joins the mission's Zenoh network.

    listen / connect: Zenoh endpoints such as ``tcp/127.0.0.1:7447``.
    config_file: a Zenoh JSON5 config used instead of the defaults.
    lease_ms: link lease [ms]; a peer silent this long is dropped.
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    lease_ms: int = 2000

    def zenoh_config(self):
        if self.config_file:
            p = Path(self.config_file)
            if not p.is_file():
                raise TransportError(f"{p}: no such Zenoh config file")
            try:
                cfg = zenoh.Config.from_file(str(p))
            except Exception as e:  # zenoh raises its own ZError types
                raise TransportError(f"{p}: not a valid Zenoh config: {str(e).splitlines()[0]}") from None
        else:
            cfg = zenoh.Config()
            cfg.insert_json5("mode", json.dumps(self.mode))
            cfg.insert_json5("scouting/multicast/enabled", "false")
            cfg.insert_json5("transport/link/tx/lease", str(int(self.lease_ms)))
            if not self.listen:
                # Zenoh's default listens on every interface: never rely on it.
                cfg.insert_json5("listen/endpoints", json.dumps([] if self.mode == "client" else ["tcp/127.0.0.1:0"]))
        try:
            if self.listen:
                cfg.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
            if self.connect:
                cfg.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        except Exception as e:
            raise TransportError(f"bad endpoint in {list(self.listen) + list(self.connect)}: {str(e).splitlines()[0]}") from None
        return cfg


@dataclass(frozen=True)
class Inbound:
    """A received sample. kind: 'put' (payload set) or 'alive' / 'gone' (liveliness)."""

    kind: str
    key: str
    payload: bytes = b""
    recv_ns: int = 0


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` now (for loopback missions and tests)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


@dataclass
class Bus:
    """A Zenoh session with queued subscriptions. Use as a context manager."""

    config: TransportConfig
    inbox: queue.Queue[Inbound] = field(default_factory=queue.Queue)

    def __post_init__(self):
        self._session = None
        self._decls = []
        self._pubs = {}
        # Test hook: samples on keys matching a pattern of $FLEET_TEST_DROP (comma-separated,
        # fnmatch: `*` matches across `/` too) are dropped on arrival and counted, as a
        # lost message would be, and so are replies to its queries on them; samples on keys
        # matching $FLEET_TEST_MISS only are dropped the same way, but queries reach them
        # (a message put before the process subscribed). Set only by tests, on the one
        # process they aim at.
        self.drop_patterns = tuple(p for p in os.environ.get(DROP_ENV, "").split(",") if p)
        self.miss_patterns = self.drop_patterns + tuple(p for p in os.environ.get(MISS_ENV, "").split(",") if p)
        self.dropped_by_hook = 0

    def __enter__(self) -> Bus:
        if os.environ.get("RUST_LOG"):
            zenoh.try_init_log_from_env()  # Zenoh's own log on stderr, e.g. RUST_LOG=zenoh=debug
        try:
            self._session = zenoh.open(self.config.zenoh_config())
        except TransportError:
            raise
        except Exception as e:
            raise TransportError(f"cannot open the Zenoh session: {str(e).splitlines()[0]}") from None
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        if self._session is not None:
            for d in self._decls:
                try:
                    d.undeclare()
                except Exception:
                    pass  # already gone with a dying session
            self._decls.clear()
            self._pubs.clear()
            try:
                self._session.close()
            except Exception:
                pass  # a close that times out (a peer hung mid-close) must not fail the run
            finally:
                self._session = None

    @property
    def session(self):
        return self._session

    def subscribe(self, key_expr: str, remote_only: bool = False) -> None:
        """Queue every sample on ``key_expr``; ``remote_only``: not this session's own puts."""
        q = self.inbox

        def cb(sample):
            # No Zenoh calls and no blocking here: copy out and queue.
            key = str(sample.key_expr)
            if self._hooked(key, self.miss_patterns):
                return
            q.put(Inbound("put", key, sample.payload.to_bytes(), time.time_ns()))

        if remote_only:
            self._decls.append(self._session.declare_subscriber(key_expr, cb, allowed_origin=zenoh.Locality.REMOTE))
        else:
            self._decls.append(self._session.declare_subscriber(key_expr, cb))

    def watch_liveliness(self, key_expr: str) -> None:
        q = self.inbox

        def cb(sample):
            kind = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
            q.put(Inbound(kind, str(sample.key_expr), b"", time.time_ns()))

        self._decls.append(self._session.liveliness().declare_subscriber(key_expr, history=True, handler=cb))

    def token(self, key: str) -> None:
        self._decls.append(self._session.liveliness().declare_token(key))

    def put(self, key: str, payload: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            # Block rather than drop when the link is congested: a lost pose would stall
            # the lockstep clock, a lost plan would strand a robot.
            pub = self._session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._pubs[key] = pub
            self._decls.append(pub)
        pub.put(payload)

    def queryable(self, key: str, answer) -> None:
        """Answer queries on ``key`` with ``answer()`` bytes (called in Zenoh's thread:
        it must only read prepared bytes)."""
        self.queryable_all(key, lambda: [answer()])

    def queryable_all(self, key: str, answer) -> None:
        """Answer queries on ``key`` with one reply for each bytes of ``answer()`` (a list;
        called in Zenoh's thread: it must only read prepared bytes)."""

        def cb(query):
            for payload in answer():
                query.reply(key, payload)

        self._decls.append(self._session.declare_queryable(key, cb))

    def query(self, key: str, timeout: float = 1.0) -> bytes | None:
        for reply in self._session.get(key, timeout=timeout):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        return None

    def query_all(self, key_expr: str, timeout: float = 1.0) -> list[tuple[str, bytes]]:
        """Every reply to a query on ``key_expr``, (key, payload): not consolidated, so the
        several replies of one queryable on one key all come. The test hook drops replies
        as it drops samples (a message that never arrives)."""
        out = []
        for reply in self._session.get(key_expr, consolidation=zenoh.ConsolidationMode.NONE, timeout=timeout):
            if reply.ok is None:
                continue
            key = str(reply.ok.key_expr)
            if self._hooked(key, self.drop_patterns):
                continue
            out.append((key, reply.ok.payload.to_bytes()))
        return out

    def _hooked(self, key: str, patterns: tuple[str, ...]) -> bool:
        """The test hook drops what arrives on ``key`` (counted): it matches a pattern."""
        if patterns and any(fnmatch.fnmatchcase(key, p) for p in patterns):
            self.dropped_by_hook += 1
            return True
        return False

    def get(self, timeout: float) -> Inbound | None:
        try:
            return self.inbox.get(timeout=timeout)
        except queue.Empty:
            return None


def add_transport_options(parser, listen_help: str, connect_help: str) -> None:
    """Add the Zenoh options of a process to an argparse ``parser``: --listen, --connect,
    --zenoh-config, --mode, --lease-ms (read back with :func:`transport_from_options`)."""
    parser.add_argument("--listen", action="append", metavar="ENDPOINT", help=listen_help)
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", help=connect_help)
    parser.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config file used instead of the defaults (client mode to a zenohd router, TLS, user/password)")
    parser.add_argument("--mode", default="peer", choices=("peer", "client", "router"), help="Zenoh mode without --zenoh-config (default peer)")
    parser.add_argument("--lease-ms", type=int, default=2000, help="Zenoh link lease [ms]: a hung peer is dropped after it (default 2000)")


def transport_from_options(options) -> TransportConfig:
    """The :class:`TransportConfig` of parsed :func:`add_transport_options` options."""
    return TransportConfig(mode=options.mode, listen=tuple(options.listen or ()), connect=tuple(options.connect or ()),
                           config_file=options.zenoh_config, lease_ms=options.lease_ms)
