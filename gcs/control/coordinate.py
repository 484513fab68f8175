"""Consensus speed coordination's constants (eq. 19, docs/paper-reading.md §7), with the
formation's pace (docs/avoidance.md, "Timing"): the shared path parameter's speed as a
fraction of the plan's. The law is compiled, in gcs.control._kernel.coordinate, and written
in numpy from the docs in tests/oracle/control.py:

    V_r = pace V_d - dv f(e) along V_d,  f(x) = 2 / (1 + e^-x) - 1,

e the along-track formation error (ahead of the slot: positive, so it slows), plus beyond
the paper a catch-up term past CATCH_FREE_M, and below pace 1 a follower behind its slot
keeps its catch-up speed, the leader's speed-up is scaled by the pace, and a vehicle off its
path keeps CROSS_FLOOR_1_S per metre off it.
"""

from __future__ import annotations

CROSS_FLOOR_1_S = 0.5      # below pace 1, a vehicle off its path keeps this much speed per metre off it
CATCH_FREE_M = 4.0         # the catch-up term acts on the along-track error beyond this (eq. 19 alone within it)
