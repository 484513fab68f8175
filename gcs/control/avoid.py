"""Avoidance's constants: the artificial potential field (eq. 20-25, docs/paper-reading.md §8)
and the layers below it (docs/avoidance.md). The laws themselves are compiled, in
gcs.control._kernel, and nowhere else in the product; tests/oracle/control.py writes them in
numpy from the paper and docs, and the kernel is held to it.

- Repulsion is the force -grad J of J = b / tanh((d - R_min) / c) on R_min < d < R_max
  (eq. 20): magnitude (b / c)(1 - tanh^2) / tanh^2 (eq. 21), pointing from the source to
  the vehicle; summed over neighbours with a_ij (eq. 22) and over every obstacle, each
  source capped at a_max f_m before the sum.
- The 90-degree rule (eq. 23-24) turns a moving obstacle's repulsion so the vehicle passes
  behind it.
- Conflict prediction (docs/avoidance.md §1) puts a vehicle's velocity relative to a
  moving obstacle on the collision cone's edge that passes behind it.
- The braking guard (docs/avoidance.md §2-3) limits each vehicle's approach to every
  obstacle and every other vehicle to what it can stop within.
"""

from __future__ import annotations

EPS = 1e-9                 # the floor under every norm the laws divide by
REPULSION_X_FLOOR = 1e-3   # (d - R_min) / c floored: at or inside R_min the force of a point just outside
GUARD_MARGIN_M = 0.5       # the braking guard stops this far outside the safe radius
RECOVER_MAX_M_S = 2.0      # inside its gap, the guard's outward speed at most
EVADE_MIN_CLOSING_M_S = 1.0   # the prediction horizon's closing speed at least (a slow approach is still seen)
EVADE_LAG = 0.5            # the cone's radius grows by this x response_s x |w|: a lagging vehicle cuts inside its edge
EVADE_STILL_M2_S2 = 1e-6   # |w|^2 under this: no relative motion, no conflict
EVADE_TIE = 0.2            # edges whose behind-scores differ by less than this are a head-on: turn right
