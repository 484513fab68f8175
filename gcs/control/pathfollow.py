"""L1 path following's constants (eq. 17-18, docs/paper-reading.md §7); the law is compiled,
in gcs.control._kernel (nearest, l1_reference, l1_course_rate), and written in numpy from the
docs in tests/oracle/control.py.

Each vehicle follows its own table (gcs.planning.formation.PathTables); its progress is a
sample on the shared leader arc-length grid, searched in a window round the last one, so
that a vehicle keeps its place where a path comes back near itself.
"""

from __future__ import annotations

BACK_SAMPLES = 20            # how far behind its last place a vehicle may be found (samples)
AHEAD_SAMPLES = 240          # and how far ahead
L1_PACE_FLOOR = 0.5           # below pace 1 the L1 distance is l1_m x pace, down to this fraction of it
TURN_SPEED_FLOOR_M_S = 1.0    # the course turns at most a_max / this (rad/s): no spin at low speed
L1_MIN_M = 1e-6              # the L1 vector's length at least (a vehicle on its reference point)
