"""Domain exceptions. Every failure the user can cause names the offending item."""

__all__ = ["FleetError", "ScenarioError", "NoPathError", "InfeasibleDeployment", "key_name"]


def key_name(k: object) -> str:
    """A mapping key as an error message names it: as written when it is printable text,
    else its repr, so a key with a newline or a control character cannot split or garble
    the one-line message."""
    return k if isinstance(k, str) and k.isprintable() else repr(k)


class FleetError(Exception):
    """Base of all errors the toolkit raises on purpose (the CLI exits 2 on these)."""


class ScenarioError(FleetError, ValueError):
    """A scenario file or scenario value is malformed; the message names the key or item."""


class NoPathError(FleetError):
    """No collision-free path joins two points (an enclosed goal, a blocked corridor)."""


class InfeasibleDeployment(FleetError):
    """The robots given cannot serve every goal connected.

    ``unserved`` lists the goal indices that cannot be reached with a link to the
    base station.
    """

    def __init__(self, message: str, unserved: tuple[int, ...] = ()):
        super().__init__(message)
        self.unserved = tuple(unserved)
