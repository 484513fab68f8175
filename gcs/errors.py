"""The one exception type the CLI turns into a one-line error and a non-zero exit."""

from px4wire.errors import WireError


class GcsError(WireError):
    """A user-facing failure: its message is one line that names the thing at fault (a
    WireError, as the shared package's own: a key file, say, is reported alike)."""


class MissionError(GcsError):
    """A mission file that cannot be loaded; the message starts with the JSON path."""


class PlanningError(GcsError):
    """No route: start or goal blocked, goal unreachable, or a repair that cannot converge."""


class LinkError(GcsError):
    """A request to a vehicle that failed. Every one names the vehicle (`vehicle`); the
    three kinds below are what a caller tells apart."""

    def __init__(self, vehicle: str, text: str, where: str = ""):
        super().__init__(f"vehicle {vehicle}{where}: {text}")
        self.vehicle = vehicle


class LinkTimeout(LinkError):
    """Nothing answered: `what` was asked `tries` times, each waited for timeout_s."""

    def __init__(self, vehicle: str, what: str, tries: int, timeout_s: float, text: str | None = None,
                 where: str = ""):
        super().__init__(vehicle, text or f"no answer to {what} after {tries} {'try' if tries == 1 else 'tries'} "
                                          f"of {timeout_s:g} s", where)
        self.what, self.tries, self.timeout_s = what, tries, timeout_s


class CommandRejected(LinkError):
    """The vehicle answered a command with a MAV_RESULT other than accepted: `result` the
    code (None for a parameter kept at another value), `reason` what the vehicle said and
    the code's name."""

    def __init__(self, vehicle: str, command: str, result: int | None, reason: str):
        super().__init__(vehicle, f"{command} rejected ({reason})")
        self.command, self.result, self.reason = command, result, reason


class LinkLost(LinkError):
    """The transport under the link failed (a serial port unplugged, a TCP connection
    closed, a socket error): `cause` says which."""

    def __init__(self, vehicle: str, cause: str):
        super().__init__(vehicle, f"link lost ({cause})")
        self.cause = cause
