"""Writing output files all or nothing: a crash or an error never leaves half a file."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from .errors import FleetError

__all__ = ["atomic_path", "write_atomic"]


@contextmanager
def atomic_path(path):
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


def write_atomic(path, data: str | bytes) -> None:
    """Write text or bytes to ``path`` all or nothing."""
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data)
        else:
            tmp.write_bytes(data)
