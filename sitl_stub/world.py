"""All of the stub's vehicles as arrays: physics state, the setpoints their PX4 logic
asks for, and each one's geodetic home. Stepped once per physics tick for all."""

from __future__ import annotations

from dataclasses import replace
from functools import cached_property

import numpy as np
import pymap3d

from px4wire import physics


class World:
    """n vehicles; vehicle i's local NED origin is its home on the ground at spawn."""

    def __init__(self, homes_lla: np.ndarray, params: physics.VehicleParams, seed: int = 0,
                 wind_ned_m_s=None, pos_sigma_m: float = 0.0, vel_sigma_m_s: float = 0.0):
        self.homes_lla = np.asarray(homes_lla, float).reshape(-1, 3)      # (n, 3) lat deg, lon deg, alt m
        n = len(self.homes_lla)
        self.n = n
        self.params = params
        self.state = physics.State.at_rest(n)
        self.pos_sp = np.full((n, 3), np.nan)                             # NaN: component not held
        self.pos_sp[:, 2] = 0.0                                           # on the ground until told
        self.vel_sp = np.zeros((n, 3))
        self.armed = np.zeros(n, bool)
        self.yaw_rad = np.zeros(n)
        self.accel_ned_m_s2 = np.zeros((n, 3))
        self.wind = None if wind_ned_m_s is None else np.asarray(wind_ned_m_s, float)
        self.rng = np.random.default_rng(seed)
        self.pos_sigma_m, self.vel_sigma_m_s = pos_sigma_m, vel_sigma_m_s
        self._lla_cache: tuple[float, np.ndarray] | None = None

    def set_vehicle_params(self, i: int, values: dict[str, float]) -> None:
        """Vehicle i's model parameters (VehicleParams fields) from its PX4 parameters: a
        field that differs between vehicles becomes an (n,) array."""
        changes = {}
        for name, value in values.items():
            cur = np.broadcast_to(np.asarray(getattr(self.params, name), float), (self.n,)).copy()
            if cur[i] != value:
                cur[i] = value
                changes[name] = float(cur[0]) if np.all(cur == cur[0]) else cur
        if changes:
            self.params = replace(self.params, **changes)  # type: ignore[arg-type]  # names checked above

    def step(self, dt_s: float) -> None:
        before = self.state.vel_ned_m_s
        cmd = physics.Command(self.pos_sp, self.vel_sp)
        self.state = physics.step(self.state, cmd, dt_s, self.params, self.wind, self.armed)
        self.accel_ned_m_s2 = (self.state.vel_ned_m_s - before) / dt_s
        speed = np.linalg.norm(self.state.vel_ned_m_s[:, :2], axis=1)
        moving = speed > 0.5                                              # nose follows the course
        self.yaw_rad = np.where(moving, np.arctan2(self.state.vel_ned_m_s[:, 1], self.state.vel_ned_m_s[:, 0]),
                                self.yaw_rad)
        self._lla_cache = None

    def estimate(self) -> physics.State:
        """What the vehicles' estimators report (with the configured sensor noise)."""
        if self.pos_sigma_m == 0 and self.vel_sigma_m_s == 0:
            return self.state
        return physics.measure(self.state, self.rng, self.pos_sigma_m, self.vel_sigma_m_s)

    def geodetic(self, est: physics.State) -> np.ndarray:
        """(n, 3) lat deg, lon deg, alt m (WGS-84) of every vehicle: its local NED from its home."""
        p = est.pos_ned_m
        lat, lon, alt = pymap3d.ned2geodetic(p[:, 0], p[:, 1], p[:, 2],
                                             self.homes_lla[:, 0], self.homes_lla[:, 1], self.homes_lla[:, 2])
        return np.stack([lat, lon, alt], axis=1)


def homes_from_spawns(origin_lla: tuple[float, ...], spawns_ned_m: np.ndarray) -> np.ndarray:
    """Each vehicle's home: one reference lat/lon/alt plus its spawn offset (NED, m), through
    a real geodetic conversion."""
    s = np.asarray(spawns_ned_m, float).reshape(-1, 3)
    lat, lon, alt = pymap3d.ned2geodetic(s[:, 0], s[:, 1], s[:, 2], origin_lla[0], origin_lla[1], origin_lla[2])
    return np.stack([lat, lon, alt], axis=1)


class TelemetryFrame:
    """This tick's telemetry fields for every vehicle, each computed (vectorised) only if
    some stream needs it: what the vehicles' estimators would report."""

    def __init__(self, world: World, est):
        self.world, self.est = world, est

    @cached_property
    def lla(self) -> np.ndarray:
        return self.world.geodetic(self.est)

    @cached_property
    def lat_lon_e7(self) -> np.ndarray:
        return np.rint(self.lla[:, :2] * 1e7).astype(np.int64)

    @cached_property
    def alt_mm(self) -> np.ndarray:
        return np.rint(self.lla[:, 2] * 1e3).astype(np.int64)

    @cached_property
    def rel_alt_mm(self) -> np.ndarray:
        return np.rint(-self.est.pos_ned_m[:, 2] * 1e3).astype(np.int64)

    @cached_property
    def vel_cm_s(self) -> np.ndarray:
        return np.rint(self.est.vel_ned_m_s * 100).astype(np.int64)

    @cached_property
    def ground_speed_cm_s(self) -> np.ndarray:
        return np.rint(np.hypot(self.est.vel_ned_m_s[:, 0], self.est.vel_ned_m_s[:, 1]) * 100).astype(np.int64)

    @cached_property
    def heading_cdeg(self) -> np.ndarray:
        return (np.rint(np.degrees(self.world.yaw_rad) * 100).astype(np.int64) % 36000)

    @cached_property
    def roll_pitch(self) -> np.ndarray:
        """(n, 2) tilt that produces the horizontal acceleration, about the current yaw."""
        a, yaw = self.world.accel_ned_m_s2, self.world.yaw_rad
        c, s = np.cos(yaw), np.sin(yaw)
        fwd, right = c * a[:, 0] + s * a[:, 1], -s * a[:, 0] + c * a[:, 1]
        return np.stack([np.arctan2(right, 9.81), -np.arctan2(fwd, 9.81)], axis=1)
