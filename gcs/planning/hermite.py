"""The leader's route as a parametric piecewise cubic Hermite curve (eq. 7-12, docs/paper-reading.md §4).

P(u) = (north(u), east(u)), u the cumulative chord length between knots, built on
scipy's CubicHermiteSpline (the paper's y = H(x) cannot turn back; the parametric form
uses the same cubic basis, eq. 12, per coordinate). Queries are what the controllers
need: position, unit tangent, heading, curvature, arc length, nearest parameter, the
point a distance ahead, and a window of the path (what the leader broadcasts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from gcs.mission import geometry

_TABLE_STEP_M = 0.25      # arc-length table resolution


def turning_points(path_m: np.ndarray) -> np.ndarray:
    """Indices of the vertices where a (k, 2) grid polyline changes direction, ends included."""
    d = np.diff(path_m, axis=0)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.abs(d[1:, 0] * d[:-1, 1] - d[1:, 1] * d[:-1, 0]) > 1e-9
    turn |= np.einsum("ij,ij->i", d[1:], d[:-1]) < 0          # a reversal is a turn too
    return np.concatenate([[0], 1 + np.flatnonzero(turn), [len(path_m) - 1]])


def tangents_eq7(points_m: np.ndarray, rule: str = "bisector") -> np.ndarray:
    """Unit tangents at (m+1, 2) knots, eq. 7: ends along the end segments; inside,
    perpendicular to the bisector of the turn, oriented forward (docs/paper-reading.md §4).

    rule "bisector" (default) uses the true angle bisector, as the paper's text says
    (the tangent is the mean of the unit incoming and outgoing directions). rule
    "midpoint" is the printed formula, perpendicular to (P_{i-1} + P_{i+1})/2 - P_i,
    which equals it only for equal chords: with unequal chords it tilts the tangent
    towards the short side, up to perpendicular to the path on a slight turn.
    Collinear knots take P_{i+1} - P_{i-1} under either rule.
    """
    p = np.asarray(points_m, float)
    t = np.empty_like(p)
    t[0], t[-1] = p[1] - p[0], p[-1] - p[-2]
    if len(p) > 2:
        d_in, d_out = p[1:-1] - p[:-2], p[2:] - p[1:-1]
        fwd = p[2:] - p[:-2]
        if rule == "bisector":
            perp = _unit(d_in) + _unit(d_out)
        elif rule == "midpoint":
            bis = 0.5 * (p[:-2] + p[2:]) - p[1:-1]
            perp = np.stack([-bis[:, 1], bis[:, 0]], axis=1)
            perp *= np.sign(np.einsum("ij,ij->i", perp, fwd))[:, None]
        else:
            raise ValueError(f"unknown tangent rule {rule!r} (bisector or midpoint)")
        cross = np.abs(d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0])
        straight = (cross <= 1e-9 * np.linalg.norm(d_in, axis=1) * np.linalg.norm(d_out, axis=1)) | \
            (np.linalg.norm(perp, axis=1) < 1e-9)
        perp[straight] = fwd[straight]
        t[1:-1] = perp
    return _unit(t)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True)
class PathParams:
    """What the leader broadcasts: knots, their parameters and derivatives (docs/paper-reading.md §4)."""
    u: np.ndarray             # (m+1,) knot parameters (metres of chord)
    points_m: np.ndarray      # (m+1, 2) NED
    derivs: np.ndarray        # (m+1, 2) dP/du at the knots


class HermitePath:
    """A C1 parametric cubic Hermite curve in the NED plane; u in [u0, u_end]."""

    def __init__(self, params: PathParams):
        self.params = params
        self._p = CubicHermiteSpline(params.u, params.points_m, params.derivs, axis=0)
        self._d1 = self._p.derivative(1)
        self._d2 = self._p.derivative(2)
        u = params.u
        n = np.maximum(2, np.ceil(np.diff(u) / _TABLE_STEP_M).astype(int))
        self._u_tab = np.concatenate([np.linspace(a, b, k, endpoint=False)
                                      for a, b, k in zip(u[:-1], u[1:], n, strict=True)] + [u[-1:]])
        self._p_tab = self._p(self._u_tab)
        speed = np.linalg.norm(self._d1(self._u_tab), axis=1)
        self._s_tab = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(self._u_tab))])

    @classmethod
    def through(cls, points_m: np.ndarray, tangents: np.ndarray | None = None,
                rule: str = "bisector") -> HermitePath:
        """Fit through (m+1, 2) distinct knots over chord length; unit tangents by eq. 7
        (with `rule`) unless given. Unit slopes in a chord-length parameter keep each
        segment from looping (docs/paper-reading.md §4)."""
        p = np.asarray(points_m, float)
        u = geometry.arc_lengths(p)
        t = tangents_eq7(p, rule) if tangents is None else np.asarray(tangents, float)
        return cls(PathParams(u, p, t))

    # geometry --------------------------------------------------------------------
    @property
    def u_range(self) -> tuple[float, float]:
        return float(self.params.u[0]), float(self.params.u[-1])

    @property
    def length_m(self) -> float:
        return float(self._s_tab[-1])

    def position(self, u: float | np.ndarray) -> np.ndarray:
        """NED point(s), (..., 2), at parameter(s) u."""
        return self._p(self._clip(u))

    def tangent(self, u: float | np.ndarray) -> np.ndarray:
        """Unit tangent(s), (..., 2)."""
        d = self._d1(self._clip(u))
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def heading_rad(self, u: float | np.ndarray) -> np.ndarray:
        """Course of the tangent, NED: atan2(east, north), clockwise from north."""
        t = self.tangent(u)
        return np.arctan2(t[..., 1], t[..., 0])

    def curvature(self, u: float | np.ndarray) -> np.ndarray:
        """Signed curvature 1/m: positive turning clockwise seen from above (north to east)."""
        uu = self._clip(u)
        d1, d2 = self._d1(uu), self._d2(uu)
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return cross / np.linalg.norm(d1, axis=-1) ** 3

    def arc_length(self, u: float | np.ndarray) -> np.ndarray:
        """Arc length from the start, metres."""
        return np.interp(self._clip(u), self._u_tab, self._s_tab)

    def u_at(self, s_m: float | np.ndarray) -> np.ndarray:
        """Parameter at arc length s_m (clamped to the path)."""
        return np.interp(s_m, self._s_tab, self._u_tab)

    def point_ahead(self, u: float | np.ndarray, distance_m: float | np.ndarray) -> np.ndarray:
        """Parameter of the point an arc distance ahead of u (clamped at the end)."""
        return self.u_at(self.arc_length(u) + distance_m)

    def nearest(self, points_m: np.ndarray, u_hint: np.ndarray | None = None,
                window_m: float | None = None) -> np.ndarray:
        """Parameter of the nearest path point to each of (k, 2) points -> (k,).

        With u_hint (k,) and window_m, only the arc within window_m of the hint is
        searched, so a vehicle keeps its place where the path comes back near itself.
        """
        q = np.atleast_2d(np.asarray(points_m, float))
        d2 = np.sum((q[:, None, :] - self._p_tab[None, :, :]) ** 2, axis=-1)     # (k, N)
        if u_hint is not None and window_m is not None:
            s_hint = self.arc_length(np.broadcast_to(u_hint, (len(q),)))
            d2 = np.where(np.abs(self._s_tab[None, :] - s_hint[:, None]) <= window_m, d2, np.inf)
        k = np.argmin(d2, axis=1)
        # refine on the better neighbouring table segment by projection
        lo = np.clip(k - 1, 0, len(self._u_tab) - 2)
        hi = np.clip(k, 0, len(self._u_tab) - 2)
        best_u = self._u_tab[k].copy()
        best_d = d2[np.arange(len(q)), k]
        for a in (lo, hi):
            pa, pb = self._p_tab[a], self._p_tab[a + 1]
            seg = pb - pa
            t = np.clip(np.einsum("ij,ij->i", q - pa, seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12), 0, 1)
            d = np.sum((pa + t[:, None] * seg - q) ** 2, axis=1)
            better = d < best_d
            best_u = np.where(better, self._u_tab[a] + t * (self._u_tab[a + 1] - self._u_tab[a]), best_u)
            best_d = np.minimum(d, best_d)
        return best_u

    def window(self, u: float, length_m: float) -> HermitePath:
        """The exact sub-curve from u to an arc length_m ahead: knots inside plus the two
        cut points with their derivatives (a cubic is fixed by its end values and slopes)."""
        u0 = float(self._clip(u))
        u1 = float(self.point_ahead(u0, length_m))
        if u1 - u0 < 1e-9:
            u1 = min(self.u_range[1], u0 + 1e-6)
            u0 = u1 - 1e-6
        knots = self.params.u
        inner = knots[(knots > u0 + 1e-9) & (knots < u1 - 1e-9)]
        uu = np.concatenate([[u0], inner, [u1]])
        return HermitePath(PathParams(uu, self._p(uu), self._d1(uu)))

    def sample(self, step_m: float = _TABLE_STEP_M) -> tuple[np.ndarray, np.ndarray]:
        """(u (N,), points (N, 2)) evenly spaced in arc length, ends included."""
        n = max(2, int(np.ceil(self.length_m / step_m)) + 1)
        u = self.u_at(np.linspace(0.0, self.length_m, n))
        return u, self.position(u)

    def _clip(self, u):
        return np.clip(u, self.params.u[0], self.params.u[-1])
