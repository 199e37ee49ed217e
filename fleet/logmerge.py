"""One log of a mission from the logs of its two base stations (``fleet recover --merge``).

A mission with a standby (``fleet mission --standby``) has two logs: the primary's,
possibly cut short by its crash (read by salvage, :func:`fleet.recording.read_log`),
and the standby's, complete from the moment it joined. Both recorded most messages:
the merged log holds each message as many times as the log that holds it most often
(a path published twice, a confirmation, stays twice), never a copy from each. A
base-station message of the primary's of a term that had already been replaced when
it was recorded (an old primary that came back after a takeover) is left out: no robot
obeyed it. Messages are in receive-time order; the standby's metadata wins (its
``fleet.result`` is the mission's end), the primary's fills what it lacks, and a
``fleet.merge`` record says what came from where.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

from .recording import LogMessage, Recorder, read_log

__all__ = ["merge_logs"]


def _term(m: LogMessage) -> int | None:
    """The term of a base-station message (1 when it has none), None for any other."""
    if "/base/" not in m.topic:
        return None
    try:
        t = json.loads(m.data).get("term")
    except (ValueError, AttributeError):
        return None
    return 1 if t is None else int(t)


def merge_logs(primary: str | os.PathLike, standby: str | os.PathLike, dst: str | os.PathLike) -> dict[str, int]:
    """Write the merged log of ``primary`` and ``standby`` to ``dst`` (which must not
    exist); returns the counts of the ``fleet.merge`` record."""
    p, s = read_log(primary), read_log(standby)
    # When each term began (its first message in either log) [receive time, ns].
    began: dict[int, int] = {}
    for m in s.messages + p.messages:
        t = _term(m)
        if t is not None:
            began[t] = min(began.get(t, m.log_time_ns), m.log_time_ns)

    def stale(m: LogMessage) -> bool:
        t = _term(m)
        return t is not None and any(u > t and b <= m.log_time_ns for u, b in began.items())

    have = Counter((m.topic, m.data) for m in s.messages)
    out = list(s.messages)
    dup = stale_n = 0
    for m in p.messages:
        k = (m.topic, m.data)
        if have[k] > 0:
            have[k] -= 1
            dup += 1
        elif stale(m):
            stale_n += 1
        else:
            out.append(m)
    out.sort(key=lambda m: m.log_time_ns)
    counts = {"messages": len(out), "from_standby": len(s.messages), "from_primary": len(out) - len(s.messages), "duplicates_dropped": dup,
              "stale_dropped": stale_n}
    with Recorder(Path(dst)) as rec:
        for name, info in {**p.schemas, **s.schemas}.items():
            rec.register_schema(name, info.data, info.encoding)
        for name, md in {**p.metadata, **s.metadata}.items():
            rec.add_metadata(name, md)
        rec.add_metadata("fleet.merge", {"primary": str(primary), "standby": str(standby), "primary_complete": str(p.complete).lower(),
                                         "primary_error": p.error or "", **{k: str(v) for k, v in counts.items()}})
        for m in out:
            rec.write(m.topic, m.schema_name, m.data, m.log_time_ns, m.publish_time_ns)
    return counts
