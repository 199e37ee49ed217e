"""Hypothesis profiles. CI (the CI environment variable set) runs the ``ci`` profile:
derandomized (each property draws the same examples on every run, so a CI failure
reproduces with ``HYPOTHESIS_PROFILE=ci python -m pytest ...``), a fixed example budget
(hypothesis' 100 unless a test sets its own ``max_examples``), no example database.
Elsewhere the ``dev`` profile draws new examples on every run. ``HYPOTHESIS_PROFILE``
chooses either."""

from __future__ import annotations

import collections
import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, max_examples=100, database=None, print_blob=True)
settings.register_profile("dev", max_examples=100)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))

# Processes the tests start (a recorder child run as a script, a bench, a harness
# helper) import harness/ as the tests do: pytest's ``pythonpath = ["."]`` reaches only
# this process, so the repository root goes on the children's PYTHONPATH too.
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ["PYTHONPATH"] = os.pathsep.join([_ROOT, *(p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and p != _ROOT)])


def pytest_collection_modifyitems(config, items):
    """Modules with slow tests (the missions of processes) first, those with the most
    slow tests first, each module's tests together and in their order: on several
    xdist workers the long missions start early and the run ends on short tests, not
    on one long mission that started last."""

    def module(it) -> str:
        return it.nodeid.split("::")[0]

    slow = collections.Counter(module(it) for it in items if it.get_closest_marker("slow") is not None)
    first = {m: k for k, m in enumerate(dict.fromkeys(module(it) for it in items))}
    items.sort(key=lambda it: (-slow[module(it)], first[module(it)]))
