"""A Foxglove WebSocket protocol client for tests and benchmarks, on ``websockets``.

The protocol (https://github.com/foxglove/ws-protocol): the server sends JSON
``serverInfo`` and ``advertise`` (its channels); the client sends
``{"op": "subscribe", "subscriptions": [{"id": S, "channelId": C}]}``; the server then
sends binary frames: opcode 0x01, uint32 subscription id, uint64 log time [ns], payload.
The foxglove-sdk server speaks it under the subprotocol ``foxglove.sdk.v1`` (older
servers: ``foxglove.websocket.v1``); the client offers both.
"""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time
from dataclasses import dataclass, field

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01
RESUBSCRIBE_TRIES = 20


@dataclass
class Received:
    topic: str
    schema_name: str
    log_time_ns: int
    payload: bytes


@dataclass
class Watch:
    """Subscribe to the channels whose topic satisfies ``wanted`` and collect what
    arrives, in a thread, until ``stop_after`` messages or ``timeout`` seconds."""

    url: str
    wanted: object = staticmethod(lambda topic: True)
    stop_after: int | None = None
    timeout: float = 60.0
    messages: list = field(default_factory=list)
    channels: dict = field(default_factory=dict)  # channel id -> advertised channel
    server_info: dict | None = None
    subprotocol: str | None = None
    error: BaseException | None = None
    connected: threading.Event = field(default_factory=threading.Event)
    subscribed: threading.Event = field(default_factory=threading.Event)

    def start(self) -> Watch:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> Watch:
        self._stop.set()
        self._thread.join(timeout)
        return self

    def join(self, timeout: float | None = None) -> Watch:
        self._thread.join(timeout)
        return self

    def topics(self) -> set[str]:
        return {m.topic for m in self.messages}

    async def _run(self) -> None:
        import websockets

        deadline = time.monotonic() + self.timeout
        ws = None
        while ws is None:  # the server may not be up yet
            try:
                ws = await websockets.connect(self.url, subprotocols=SUBPROTOCOLS, open_timeout=2, max_size=None)
            except (OSError, asyncio.TimeoutError, websockets.exceptions.InvalidHandshake) as e:
                if time.monotonic() > deadline or self._stop.is_set():
                    self.error = e
                    return
                await asyncio.sleep(0.1)
        self.subprotocol = ws.subprotocol
        self.connected.set()
        subs: dict[int, dict] = {}
        retries: dict[int, int] = {}  # channel id -> subscriptions sent again
        try:
            while not self._stop.is_set() and time.monotonic() < deadline:
                if self.stop_after is not None and len(self.messages) >= self.stop_after:
                    break
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    continue
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "serverInfo":
                        self.server_info = msg
                    elif msg.get("op") == "status" and str(msg.get("message", "")).startswith("Unknown channel ID: "):
                        # The SDK can advertise a new channel a moment before it accepts
                        # subscriptions to it (seen under load): subscribe again, a few times.
                        cid = int(msg["message"].rsplit(":", 1)[1])
                        sid = next((k for k, ch in subs.items() if ch["id"] == cid), None)
                        if sid is not None and retries.get(cid, 0) < RESUBSCRIBE_TRIES:
                            retries[cid] = retries.get(cid, 0) + 1
                            await asyncio.sleep(0.1)
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sid, "channelId": cid}]}))
                    elif msg.get("op") == "advertise":
                        new = []
                        for ch in msg["channels"]:
                            self.channels[ch["id"]] = ch
                            if self.wanted(ch["topic"]):
                                sid = len(subs) + 1
                                subs[sid] = ch
                                new.append({"id": sid, "channelId": ch["id"]})
                        if new:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                            self.subscribed.set()
                elif frame and frame[0] == MESSAGE_DATA:
                    sid, t_ns = struct.unpack_from("<IQ", frame, 1)
                    ch = subs.get(sid)
                    if ch is not None:
                        self.messages.append(Received(ch["topic"], ch.get("schemaName", ""), t_ns, bytes(frame[13:])))
        except websockets.exceptions.ConnectionClosed:
            pass  # the server stopped: what arrived is in self.messages
        finally:
            await ws.close()
