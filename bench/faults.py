"""Fault campaign on multi-host missions (network namespaces; needs root).

Every fault of harness/faultlab.py (robot killed, hung, link cut, link cut and restored,
robot killed and restarted, base station killed; issue 11's: a robot killed or cut
before the first visit, two robots killed at once, a robot that drives back into
coverage), injected once per seed at a random mission time, on a mission
whose base station, router and robots each run in a network namespace of their own.
Prints one line per run and the faults table of docs/robustness.md.

Usage: sudo python bench/faults.py [--seeds 5] [--faults kill stop ...] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: harness/

from harness import netlab  # noqa: E402
from harness.faultlab import FAULTS, run_fault, table  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="runs per fault (seeds 0..N-1, default 5)")
    ap.add_argument("--faults", nargs="+", choices=FAULTS, default=list(FAULTS))
    ap.add_argument("--json", metavar="FILE", help="write every run as JSON")
    a = ap.parse_args(argv)
    why = netlab.available()
    if why:
        print(f"faults: {why}", file=sys.stderr)
        return 2
    runs = []
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(a.seeds):
            for f in a.faults:
                r = run_fault(f, seed, Path(tmp) / f"{f}-{seed}")
                runs.append(r)
                det = "-" if r.detect_s is None else f"{r.detect_s:.3f} s"
                rej = "" if r.rejoin_s is None else f", rejoined {r.rejoin_s:.2f} s after the {'restart' if f == 'kill-restart' else 'restore'}"
                print(f"{f:<12} seed {seed}  {r.victim:<4} at t = {r.t_fault_sim:5.1f} s  detected {det}{rej}; "
                      f"{r.outcome}; lost {r.lost}/{r.observed} msgs; {r.wall_s:.0f} s", flush=True)
    print()
    print(table(runs))
    print(f"\n{len(runs)} missions in {time.monotonic() - t0:.0f} s")
    if a.json:
        Path(a.json).write_text(json.dumps([asdict(r) for r in runs], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
