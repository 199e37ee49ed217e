"""The README's command examples against the code, so the two cannot drift.

- Every ``fleet ...`` command in the README's code blocks parses with the real argument
  parser (``fleet_tools.cli.build_parser``).
- The quick ones run for real, in order, in a scratch folder (each one's input is what
  the one before wrote): ``fleet scenario new`` and ``fleet plan`` on its office.
  The others are only parsed; ``_PARSE_ONLY`` says why for each subcommand.
- Every ``--option`` that an inline ``fleet SUBCOMMAND ... --option`` span of the prose
  names is an option of that subcommand.
- The exit codes the README lists are the ones the code returns and ``--help`` prints.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import shlex
from pathlib import Path

import pytest

from fleet.planning import ALGORITHMS
from fleet_tools.cli import build_parser, main

README = Path(__file__).resolve().parent.parent / "README.md"

# Subcommands whose README examples are parsed but not run, and why.
_PARSE_ONLY = {
    "demo": "runs a whole mission of real processes (about a minute); tests/test_cli.py runs it",
    "experiment": "a 450-case sweep (or a Dask cluster)",
    "mission": "real processes over Zenoh; tests/test_runtime.py runs missions",
    "basestation": "a field process that waits for robots on a network endpoint",
    "robot": "a field process that waits for a base station",
    "router": "serves until Ctrl-C",
    "replay": "needs a mission log (logs/M.mcap in the README); tests/test_tools_logs.py",
    "metrics": "needs mission logs (logs/A.mcap ...)",
    "fit": "needs a mission log",
    "recover": "needs a damaged log",
    "figure": "needs a mission log or plan.json and matplotlib; tests/test_tools_logs.py",
    "export": "needs a mission log (ROS 2 bags: the ROS 2 tests)",
}
# Examples that would run quickly but name a file no earlier example writes.
_NEEDS_ELSEWHERE = ("--signal fitted.yaml",)  # fitted.yaml is what `fleet fit LOG` writes


def _code_blocks(text: str) -> list[str]:
    """The shell code blocks (```sh)."""
    return re.findall(r"^```sh\n(.*?)^```", text, flags=re.S | re.M)


def _fleet_commands(block: str) -> list[list[str]]:
    """argv (after ``fleet``) of each fleet command of a shell code block."""
    out = []
    for line in block.splitlines():
        for part in line.split("&&"):
            words = shlex.split(part, comments=True)
            if words and Path(words[0]).name == "fleet":
                out.append(words[1:])
    return out


def _examples() -> list[list[str]]:
    return [argv for block in _code_blocks(README.read_text()) for argv in _fleet_commands(block)]


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _parse(argv: list[str]) -> argparse.Namespace:
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return build_parser().parse_args(argv)
    except SystemExit:
        raise AssertionError(f"README example `fleet {' '.join(argv)}` does not parse: {err.getvalue().strip().splitlines()[-1:]}") from None


def test_the_readme_has_the_examples_this_test_expects():
    subs = {argv[0] for argv in _examples()}
    assert {"scenario", "plan", "experiment", "mission", "basestation", "robot", "replay", "metrics", "fit", "figure", "recover", "demo"} <= subs
    assert subs <= set(_PARSE_ONLY) | {"scenario", "plan"}, "a new subcommand in the README: run it here or say why not"


@pytest.mark.parametrize("argv", _examples(), ids=lambda argv: " ".join(argv)[:60])
def test_every_readme_example_parses(argv):
    _parse(argv)


def test_the_quick_readme_examples_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ran = []
    for argv in _examples():
        if argv[0] in _PARSE_ONLY or any(x in " ".join(argv) for x in _NEEDS_ELSEWHERE):
            continue
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            rc = main(argv)
        assert rc == 0, f"fleet {' '.join(argv)}: exit {rc}\n{out.getvalue()[-2000:]}"
        ran.append(argv[:2])
    assert ["scenario", "new"] in ran and ["plan", "office.yaml"] in ran
    doc = json.loads((tmp_path / "plan.json").read_text())
    assert doc["version"] == 1 and [r["algorithm"] for r in doc["results"]] == list(ALGORITHMS)


def _inline_commands(text: str) -> list[list[str]]:
    """argv of each inline code span of the prose that is a fleet command with options."""
    prose = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    out = []
    for span in re.findall(r"`([^`\n]+)`", prose):
        words = span.split()
        if len(words) > 2 and words[0] in ("fleet", ".venv/bin/fleet") and any(w.startswith("--") for w in words):
            out.append(words[1:])
    return out


def test_every_option_an_inline_command_names_exists():
    parsers = _subparsers(build_parser())
    checked = 0
    for argv in _inline_commands(README.read_text()):
        if argv[0].isupper():  # `fleet COMMAND --help`: a placeholder
            continue
        sub = parsers.get(argv[0])
        assert sub is not None, f"README names `fleet {' '.join(argv)}`: no subcommand {argv[0]!r}"
        nested = _subparsers(sub)
        if nested and len(argv) > 1 and argv[1] in nested:
            sub = nested[argv[1]]
        known = {o for a in sub._actions for o in a.option_strings}
        for w in argv:
            if w.startswith("--"):
                assert w.split("=")[0] in known, f"README names `fleet {' '.join(argv)}`: {argv[0]} has no option {w}"
                checked += 1
    assert checked >= 10


def _help(argv: list[str]) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        main([*argv, "--help"])
    return " ".join(out.getvalue().split())


def test_the_exit_codes_of_the_readme_are_the_code_s_and_the_help_s():
    from fleet_basestation.run import EXIT_CODES
    from fleet_robot_agent.run import EXIT_BASE_LOST, EXIT_NO_MISSION, EXIT_OK

    text = README.read_text()
    table = re.search(r"^\| status \| the mission \|\n\|---\|---\|\n((?:\|.*\n)+)", text, flags=re.M)
    assert table is not None
    assert {int(row.split("|")[1]) for row in table.group(1).splitlines()} == set(EXIT_CODES)
    for code in EXIT_CODES:
        assert f" {code} " in _help(["mission"]) and f" {code} " in _help(["basestation"])
    robot = re.search(r"A robot agent \(`fleet robot`\) exits (.*?)\.\n\n", text, flags=re.S)
    assert robot is not None
    named = {int(c) for c in re.findall(r"(?<![\w.])(\d+) (?:at\b|when\b|on\b|\()", robot.group(1))}
    assert named >= {EXIT_OK, 1, 2, EXIT_NO_MISSION, EXIT_BASE_LOST}, named
    robot_help = _help(["robot"])
    for code in named:
        assert f" {code} " in robot_help, code


def test_ci_runs_the_readme_s_checks_and_test_command():
    """.ci/run runs the lint, types and tests exactly as the README's check line has them."""
    (line,) = [ln for block in _code_blocks(README.read_text()) for ln in block.splitlines() if "ruff check" in ln]
    steps = [s.strip() for s in line.split("&&")]
    assert re.match(r"\.venv/bin/python -m pytest -q -n \d+$", steps[-1]), steps  # on pytest-xdist workers
    ci = [ln.strip() for ln in (README.parent / ".ci" / "run").read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    assert ci[-len(steps):] == steps, (ci, steps)
