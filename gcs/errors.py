"""The one exception type the CLI turns into a one-line error and a non-zero exit."""

from px4wire.errors import WireError


class GcsError(WireError):
    """A user-facing failure: its message is one line that names the thing at fault (a
    WireError, as the shared package's own: a key file, say, is reported alike)."""


class MissionError(GcsError):
    """A mission file that cannot be loaded; the message starts with the JSON path."""


class PlanningError(GcsError):
    """No route: start or goal blocked, goal unreachable, or a repair that cannot converge."""
