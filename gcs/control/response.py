"""Each vehicle's velocity response, fitted in flight (not in the paper).

The braking guard (docs/avoidance.md §2) looks one response time ahead:
control.response_s, 0.8 s, what the controller was tuned with on the PX4-like model. A
real vehicle can be slower (a heavier airframe, a payload, lower MPC_XY_VEL_P_ACC), and
then the guard brakes late. So gcs fly fits each vehicle's response while it flies, as
a first-order lag from its setpoints to its measured velocity over windows of WINDOW_S:

    v(t + h) - v(t) = c (mean of V_sp over [t, t + h) - v(t)),   c = 1 - exp(-h / tau)

c by least squares over every window so far, weighted by exp(-age / FORGET_S); tau is
given only once the fit has seen MIN_SEEN_S of samples and an RMS setpoint-to-velocity
gap of MIN_GAP_M_S (a vehicle in steady flight says nothing about its lag).

That fit is not the guard's response_s: PX4's loop undershoots and creeps, and a first-
order lag fitted to it is longer than the 63 % step time. Measured on the paper mission,
the fit at the flight's end came to 1.08-1.38 s on PX4 1.16 SIH and at most 1.75 s at any
time of 9 flights (3 vehicles each), 2.22 s on head_on (whose leader brakes hard);
1.01-1.49 s on the stub's PX4-like model. So a vehicle's guards count response_s until its
fit exceeds REFERENCE_S, above that range, and response_s x tau / TYPICAL_S (the fit's
middle there) from RAMP_S above it on; a vehicle like those keeps response_s, and gcs sim,
which flies the model, predicts the flight. The stub with MPC_XY_VEL_P_ACC at 0.4 (PX4's
default 1.8) fits at 2.8-3.0 s, 6 s into the formation; with response_s its UAV1 entered O1's
safe radius, with the fit's 1.7-1.8 s it kept 2.5 m outside (tests/test_fly.py). At a
third of the default it fits at 2.3-2.4 s, as close to PX4's top as the fit can tell
apart. Velocity noise biases the fit a little short (v(t) is in both sides): the side that
leaves response_s as it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

WINDOW_S = 0.5          # h
FORGET_S = 20.0
MIN_SEEN_S = 5.0
MIN_GAP_M_S = 0.3
REFERENCE_S = 2.3       # above the fit's top on PX4 SIH and on the model (above)
RAMP_S = 0.5
TYPICAL_S = 1.25        # the fit's middle on PX4 SIH and the model: what response_s was tuned against


@dataclass(frozen=True)
class ResponseFit:
    """The fit's state: the last window's setpoints and velocities (h, n, 2), how many
    ticks were pushed, and the weighted sums of x.y, x.x and of the weights (n,)."""
    sp_m_s: np.ndarray
    vel_m_s: np.ndarray
    pushed: int
    s_xy: np.ndarray
    s_xx: np.ndarray
    seen_s: np.ndarray

    @classmethod
    def empty(cls, n: int, rate_hz: float) -> ResponseFit:
        h = max(1, int(round(WINDOW_S * rate_hz)))
        z = np.zeros(n)
        return cls(np.zeros((h, n, 2)), np.zeros((h, n, 2)), 0, z, z, z)


def update(fit: ResponseFit, sp_m_s: np.ndarray, vel_m_s: np.ndarray, dt_s: float,
           fresh: np.ndarray | None = None) -> ResponseFit:
    """The fit after one tick: vel_m_s (n, 2) measured now, sp_m_s (n, 2) the setpoint
    sent now; fresh (n,) bool: whose velocity sample is fresh (stale ones add nothing)."""
    h = len(fit.sp_m_s)
    k = fit.pushed % h                                  # the oldest slot: the window's start
    s_xy, s_xx, seen = fit.s_xy, fit.s_xx, fit.seen_s
    if fit.pushed >= h:
        x = fit.sp_m_s.mean(axis=0) - fit.vel_m_s[k]
        y = vel_m_s - fit.vel_m_s[k]
        use = np.ones(len(x), bool) if fresh is None else np.asarray(fresh, bool)
        lam = np.exp(-dt_s / FORGET_S)
        s_xy = np.where(use, lam * s_xy + dt_s * np.sum(x * y, axis=1), s_xy)
        s_xx = np.where(use, lam * s_xx + dt_s * np.sum(x * x, axis=1), s_xx)
        seen = np.where(use, lam * seen + dt_s, seen)
    sp_hist, vel_hist = fit.sp_m_s.copy(), fit.vel_m_s.copy()
    sp_hist[k], vel_hist[k] = sp_m_s, vel_m_s
    return ResponseFit(sp_hist, vel_hist, fit.pushed + 1, s_xy, s_xx, seen)


def tau_s(fit: ResponseFit, rate_hz: float) -> np.ndarray:
    """Each vehicle's fitted response time (n,), s; NaN where the fit has seen too little."""
    h_s = len(fit.sp_m_s) / rate_hz
    c = fit.s_xy / np.maximum(fit.s_xx, 1e-12)
    enough = (fit.seen_s >= MIN_SEEN_S) & (fit.s_xx >= MIN_GAP_M_S ** 2 * np.maximum(fit.seen_s, 1e-12))
    ok = enough & (c > 0.0) & (c < 1.0)
    return np.where(ok, -h_s / np.log(1.0 - np.where(ok, c, 0.5)), np.nan)


def guard_response_s(tau: np.ndarray, nominal_s: float) -> np.ndarray:
    """The response time each vehicle's guards count (n,): nominal_s up to a fit of
    REFERENCE_S, nominal_s x tau / TYPICAL_S from REFERENCE_S + RAMP_S on, in between
    a linear blend (no jump for a fit that wanders across REFERENCE_S); NaN: nominal."""
    t = np.nan_to_num(tau, nan=0.0)
    blend = np.clip((t - REFERENCE_S) / RAMP_S, 0.0, 1.0)
    out: np.ndarray = nominal_s * (1.0 + blend * np.maximum(t / TYPICAL_S - 1.0, 0.0))
    return out


class GuardResponse:
    """gcs fly's use of the fit: per vehicle the response time its guards count
    (response_s, (n,)), and one notice per vehicle when that first rises above nominal."""

    def __init__(self, names: list[str], nominal_s: float, rate_hz: float):
        self.names, self.nominal_s, self.rate_hz = names, nominal_s, rate_hz
        self.fit = ResponseFit.empty(len(names), rate_hz)
        self.response_s = np.full(len(names), nominal_s)
        self._told: set[int] = set()

    def step(self, sp_m_s: np.ndarray, vel_m_s: np.ndarray, dt_s: float,
             fresh: np.ndarray | None = None) -> list[str]:
        """Fit one tick (update's arguments); the notices it gives rise to."""
        self.fit = update(self.fit, sp_m_s, vel_m_s, dt_s, fresh)
        tau = tau_s(self.fit, self.rate_hz)
        self.response_s = guard_response_s(tau, self.nominal_s)
        out = []
        for i in np.flatnonzero(self.response_s > 1.05 * self.nominal_s):
            if i not in self._told:
                self._told.add(int(i))
                out.append(f"{self.names[i]}: velocity response fitted at {tau[i]:.2f} s, slower than "
                           f"{REFERENCE_S:g} s: its guards count {self.response_s[i]:.2f} s, not "
                           f"{self.nominal_s:g} s")
        return out

    def summary(self) -> dict[str, Any]:
        """{vehicle: {"fitted_s": the fit or None, "guard_s": what its guards count}}."""
        tau = tau_s(self.fit, self.rate_hz)
        return {n: {"fitted_s": None if np.isnan(t) else round(float(t), 3), "guard_s": round(float(g), 3)}
                for n, t, g in zip(self.names, tau, self.response_s, strict=True)}
