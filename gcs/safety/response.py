"""What the safety monitor does about a violation (docs/safety.md, "Predicted violations").

- An actual violation triggers the mission's `safety.policy`.
- A predicted one (a horizon ahead on the current commands) is a warning and a
  corrective action on the setpoints: the component that closes on the limit is taken
  out (brake, turn away), so the prediction that grazes a limit by centimetres on a
  vehicle that lags its command never ends a normal flight.
- A predicted one the vehicle can no longer avoid triggers the policy after all: when the
  gap left to the limit now is within the distance the vehicle needs to stop its closing
  speed, `closing * response_s + closing^2 / (2 a_brake)`.

Pure functions over (n, 3) NED arrays; shares no code with gcs.control.
"""

from __future__ import annotations

import numpy as np

from gcs.control.step import Obstacles
from gcs.mission import geometry
from gcs.safety import Limits, Violation


def stop_distance_m(closing_m_s: float, a_brake_m_s2: float, response_s: float) -> float:
    """Distance to cancel a closing speed: the response lag at that speed, then braking."""
    c = max(closing_m_s, 0.0)
    return c * response_s + c * c / (2.0 * a_brake_m_s2)


def _obstacle(lim: Limits, what: str, t_s: float | None, p: np.ndarray):
    """(centre (2,), velocity (2,), safe radius) of the obstacle with id `what` seen from
    p (2,): a polygon as the circle the controller sees of it there (Obstacles.seen_from)."""
    if what in lim.static_ids:
        k = lim.static_ids.index(what)
        core = lim.static_centre_m[lim.static_first[k]:lim.static_first[k + 1]] if len(lim.static_first) > k + 1 \
            else lim.static_centre_m[k:k + 1]
        vert, first = geometry.cores([core])
        none = np.zeros(0)
        one = Obstacles(vert, np.zeros(1), np.zeros(1), np.zeros((0, 2)), np.zeros((0, 2)), none, none, first)
        centre, shift = one.seen_from(p, 0)
        return centre, np.zeros(2), float(lim.static_safe_m[k] + shift)
    k = lim.moving_ids.index(what)
    centre = lim.moving_start_m[k] + (t_s or 0.0) * lim.moving_vel_m_s[k]
    return centre, lim.moving_vel_m_s[k], float(lim.moving_safe_m[k])


def _closing(v: Violation, pos: np.ndarray, vel: np.ndarray, lim: Limits, t_s: float | None):
    """(gap now to the limit in m, closing speed m/s, unit normal away from the limit (2,)
    for the first vehicle, for the pair's second vehicle or None, the velocity the closing
    is measured against (2,): the obstacle's, or zero); None when not geometric."""
    i = v.vehicles[0]
    if v.kind == "obstacle":
        c, vo, r = _obstacle(lim, v.what, t_s, pos[i, :2])
        d = pos[i, :2] - c
        dist = float(np.linalg.norm(d))
        n = d / max(dist, 1e-9)
        return dist - r, float(-(vel[i, :2] - vo) @ n), n, None, vo
    if v.kind == "separation":
        j = v.vehicles[1]
        d = pos[i, :2] - pos[j, :2]
        dist = float(np.linalg.norm(d))
        n = d / max(dist, 1e-9)
        return dist - lim.min_separation_m, float(-(vel[i, :2] - vel[j, :2]) @ n), n, -n, np.zeros(2)
    if v.kind == "geofence" and v.what == "polygon":         # the way in: towards the nearest fence polygon
        q, sd = geometry.nearest(pos[i:i + 1, :2], lim.fence_vert_m, lim.fence_first)
        k = int(np.argmin(sd[0]))
        d = q[0, k] - pos[i, :2]
        n = d / max(float(np.linalg.norm(d)), 1e-9) * (1.0 if sd[0, k] > 0 else -1.0)
        return float(lim.geofence_margin_m - sd[0, k]), float(-vel[i, :2] @ n), n, None, np.zeros(2)
    if v.kind == "geofence":
        n = {"north": (-1.0, 0.0), "south": (1.0, 0.0), "east": (0.0, -1.0), "west": (0.0, 1.0)}[v.what]
        n = np.array(n)
        m = lim.geofence_margin_m
        gap = {"north": lim.area_m[0] + m - pos[i, 0], "south": pos[i, 0] + m,
               "east": lim.area_m[1] + m - pos[i, 1], "west": pos[i, 1] + m}[v.what]
        return float(gap), float(-vel[i, :2] @ n), n, None, np.zeros(2)
    return None


def unavoidable(v: Violation, pos: np.ndarray, vel: np.ndarray, lim: Limits, t_s: float | None,
                a_brake_m_s2: float) -> bool:
    """True for an actual violation, and for a predicted one whose gap now is within the
    stopping distance of its closing speed; a predicted one with no geometry (a command
    over the speed limit, the altitude band) is never unavoidable: it is corrected."""
    if not v.predicted:
        return True
    c = _closing(v, pos, vel, lim, t_s)
    if c is None:
        return False
    gap, closing = c[0], c[1]
    return gap <= stop_distance_m(closing, a_brake_m_s2, lim.response_s)


def correct(cmd: np.ndarray, found: list[Violation], pos: np.ndarray, vel: np.ndarray, lim: Limits,
            t_s: float | None) -> np.ndarray:
    """Setpoints (n, 3) with each predicted violation's closing component removed: the
    velocity relative to the obstacle (or the other vehicle, or the fence) along the normal
    away from the limit made at least zero; commands over the speed limit scaled down;
    a vertical command into the altitude band's edge zeroed."""
    out = np.array(cmd, float, copy=True)
    for v in found:
        if not v.predicted:
            continue
        i = v.vehicles[0]
        if v.kind == "speed":
            s = float(np.linalg.norm(out[i, :2]))
            if s > lim.v_max_m_s:
                out[i, :2] *= lim.v_max_m_s / s
            continue
        if v.kind == "altitude":
            up = v.value > v.limit
            if (up and out[i, 2] < 0) or (not up and out[i, 2] > 0):
                out[i, 2] = 0.0
            continue
        c = _closing(v, pos, vel, lim, t_s)
        if c is None:
            continue
        _, _, n, n2, ref = c
        for k, normal in ((i, n), (v.vehicles[-1], n2)):
            if normal is None:
                continue
            rel = out[k, :2] - ref
            toward = float(rel @ normal)
            if toward < 0.0:
                out[k, :2] -= toward * normal
    return out
