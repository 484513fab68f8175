"""Leader-follower formation ground station (Hu et al. 2021) for PX4 over MAVLink.

The notebook API is gcs.api. Most of it is also here (gcs.load_mission, gcs.plan,
gcs.simulate, gcs.figure), imported on first use, so that `gcs --version` and the command
line do not pay for numpy and numba. sweep is only gcs.api.sweep, because gcs.sim.sweep is
the sweep's module."""

__version__ = "0.4.0"

_API = ("load_mission", "plan", "simulate", "figure", "Plan", "Simulation", "SweepResult")


def __getattr__(name: str):
    if name in _API:
        from gcs import api

        return getattr(api, name)
    raise AttributeError(f"module 'gcs' has no attribute {name!r}")
