"""The shared package's one user-facing error."""


class WireError(Exception):
    """A failure a user can act on (a key file, a datagram): one line naming the thing at fault.
    gcs.errors.GcsError derives from it, so the ground station's CLI reports both alike."""
