"""Load benchmark: one mission with 50 robot processes on this machine (figures printed).

The run, the memory sampling and the log check are harness/load.py's (shared with
tests/test_load.py); see its docstring for what is measured.

Usage: python bench/load.py [--robots 50] [--goals G] [--seed 2] [-a dpa-fmm] [--keep DIR]
       python bench/load.py --idle-sessions 10 25 50
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: harness/

from harness.load import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
