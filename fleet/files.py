"""Reading input and writing output files: YAML inputs whose every failure is one line
naming the file, and outputs written all or nothing (a crash or an error never leaves
half a file)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .errors import FleetError, ScenarioError

__all__ = ["atomic_path", "read_yaml_file", "write_atomic", "write_output"]


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it becomes ``path``
    (os.replace), on any error it is removed and ``path`` is left as it was."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        raise FleetError(f"{path}: cannot write: {e.strerror or e}") from None
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write text or bytes to ``path`` all or nothing."""
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data)
        else:
            tmp.write_bytes(data)


def write_output(path: str | Path, data: str | bytes) -> None:
    """Write a command's output file all or nothing, after checking that ``path`` is not a
    directory and that its folder exists (each a one-line :class:`FleetError`)."""
    path = Path(path)
    if path.is_dir():
        raise FleetError(f"{path}: is a directory")
    if not path.parent.exists():
        raise FleetError(f"{path}: folder {path.parent} does not exist")
    write_atomic(path, data)


def read_yaml_file(path: str | Path, what: str = "scenario YAML file") -> Any:
    """Parse a YAML file; every failure is a one-line :class:`ScenarioError` naming it."""
    path = Path(path)
    if not path.exists():
        raise ScenarioError(f"{path}: no such {what}")
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory, expected a {what}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot read: {e}") from None
    import yaml  # here, not at the top: a robot agent, which reads no file, does not load it (~30 ms)

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ScenarioError(f"{path}: not valid YAML: {first}") from None
