"""Tables and JSON for what the CLI prints; no computation beyond formatting."""

from __future__ import annotations

import asyncio
import contextlib
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from rich.console import Console
from rich.table import Table

if TYPE_CHECKING:
    from gcs.flight.snapshot import Snapshot
    from gcs.mission import Mission

PIPED_WIDTH = 400          # columns a table may take when stdout is not a terminal


def console() -> Console:
    """Where the tables go: the terminal at its width, or, piped or redirected, a console
    as wide as the widest table needs (rich would cut it to 80 columns: `vehic…`), plain
    characters and no colour, so a file or `grep` gets every header whole."""
    if sys.stdout.isatty():
        return Console()
    return Console(width=PIPED_WIDTH, color_system=None, legacy_windows=False, safe_box=True, emoji=False,
                   highlight=False, soft_wrap=False)


def plan_summary(plans: dict) -> dict:
    """{mode: LeaderPlan} -> the `gcs plan --json` object."""
    modes = {}
    for mode, p in plans.items():
        r = p.route
        modes[mode] = {
            "length_m": round(r.length_m, 3),
            "threat_cost": round(r.threat_cost, 3),
            "expanded": r.expanded,
            "time_ms": round(r.time_ms, 3),
            "collision_free": bool(p.collision_free),
            "curve_length_m": round(p.fitted.path.length_m, 3),
            "curve_knots": int(len(p.fitted.knots_m)),
            "curve_repairs": p.fitted.repairs,
            "curve_min_clearance_m": round(p.fitted.min_clearance_m, 3),
            "curve_min_turn_radius_m": round(p.fitted.min_turn_radius_m, 3),
        }
    return {"modes": modes}


def plan_table(summary: dict, console: Console) -> None:
    """Table 1 of the paper, every mode side by side, with ratios to `plain`."""
    modes = summary["modes"]
    base = modes.get("plain")
    table = Table(title="Leader route (Table 1)", title_justify="left")
    table.add_column("")
    for m in modes:
        table.add_column(m, justify="right")
    rows = [("length (m)", "length_m", "{:.2f}"), ("threat cost", "threat_cost", "{:.2f}"),
            ("cells expanded", "expanded", "{:d}"), ("time (ms)", "time_ms", "{:.2f}")]
    for label, key, fmt in rows:
        table.add_row(label, *(fmt.format(v[key]) for v in modes.values()))
        if base is not None and key != "time_ms":
            table.add_row("  vs plain", *(_ratio(v[key], base[key]) for v in modes.values()), style="dim")
    table.add_row("curve length (m)", *(f"{v['curve_length_m']:.2f}" for v in modes.values()))
    table.add_row("curve knots / repairs", *(f"{v['curve_knots']} / {v['curve_repairs']}" for v in modes.values()))
    table.add_row("min clearance (m)", *(f"{v['curve_min_clearance_m']:.2f}" for v in modes.values()))
    table.add_row("min turn radius (m)", *(f"{v['curve_min_turn_radius_m']:.1f}" for v in modes.values()))
    table.add_row("collision-free", *("yes" if v["collision_free"] else "NO" for v in modes.values()))
    console.print(table)


def _ratio(v: float, base: float) -> str:
    if base == 0:
        return "-" if v == 0 else "inf"
    return f"{100.0 * (v / base - 1.0):+.1f} %"


def sim_table(summary: dict, console: Console, mission: Mission) -> None:
    """One table per method and vehicle, its phases (gcs.sim.metrics.phases), then the
    improved/traditional ratio. Every error column names its span: holding (from the
    gathering to the end of the run) or the whole flight."""
    for method, m in summary["methods"].items():
        ph = m["phases"]
        t = Table(title=f"{method} (seed {m['seed']}, control {m['control_rate_hz']:g} Hz; formation error over "
                        f"the holding phase and over the whole flight; clearance to the nearest safe radius, "
                        f"negative inside)", title_justify="left")
        for col in ("vehicle", "err RMS holding (m)", "err max holding (m)", "err RMS whole (m)",
                    "err max whole (m)", "at the end (m)", "min to vehicle (m)", "min clearance (m)",
                    "max speed (m/s)", "max accel (m/s2)"):
            t.add_column(col, justify="right" if col != "vehicle" else "left")
        for vid, v in m["vehicles"].items():
            closest = min(v["clearance_m"].items(), key=lambda kv: kv[1]) if v.get("clearance_m") else None
            t.add_row(vid + (" (leader)" if vid == m["leader"] else ""), _f2(v["formation_error_rms_holding_m"]),
                      _f2(v["formation_error_max_holding_m"]), f"{v['formation_error_rms_whole_m']:.2f}",
                      f"{v['formation_error_max_whole_m']:.2f}", f"{v['final_error_m']:.2f}",
                      f"{v['min_vehicle_distance_m']:.1f}", f"{closest[1]:.1f} ({closest[0]})" if closest else "-",
                      f"{v['max_speed_m_s']:.2f}", f"{v['max_accel_m_s2']:.2f}")
        console.print(t)
        console.print(phases_line(ph))
        if "violations" in m:
            listed = "".join(f"\n    {v}" for v in m["violation_list"])
            console.print(f"  safety: {m['violations']} violation(s)" + listed,
                          style="red" if m["violations"] else "green")
        for e in m["events"]:
            console.print(f"  {e}", style="dim")
    if "ratio_improved_to_traditional" in summary:
        console.print("formation error RMS over the whole flight, improved / traditional: " + ", ".join(
            f"{k} {_f2(v)}" for k, v in summary["ratio_improved_to_traditional"].items()))


def phases_line(ph: dict) -> str:
    """The run's phases in one line (gcs.sim.metrics.phases)."""
    arrived = f"arrived at {ph['arrival_s']:.1f} s" if ph["arrived"] else \
        f"NOT ARRIVED by the time limit ({ph['end_s']:.0f} s; leader {ph['leader_to_goal_m']:.1f} m from its goal)"
    reform = ", ".join("never" if r is None else f"{r:.1f} s" for r in ph["reform_s"]) or "-"
    return (f"  {arrived}; gathering {_f1(ph['gathering_s'])} s; followers' error over the holding phase: "
            f"RMS {_f2(ph['holding_rms_m'])} m, max {_f2(ph['holding_max_m'])} m (in encounters "
            f"{_f2(ph['holding_encounter_rms_m'])}, outside {_f2(ph['holding_outside_rms_m'])}); whole flight RMS "
            f"{_f2(ph['whole_rms_m'])} m; re-formed after each of {ph['encounters']} encounter(s): {reform}")


def _f1(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


async def live_status(snapshot: Callable[[], Snapshot], done: asyncio.Event,
                      print_through: Callable[[Callable], None]) -> None:
    """The live view of `gcs fly` (rich) until done: per vehicle mode, armed, position,
    speed, formation error and link age, and the phase and progress, from the flight's
    snapshots (gcs.flight.fly.Flight.snapshot); print_through(console.print) routes the
    flight's log through the view meanwhile."""
    from rich.live import Live

    with Live(flight_status(snapshot()), refresh_per_second=4, transient=True) as live:
        print_through(live.console.print)
        while not done.is_set():
            live.update(flight_status(snapshot()))
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(done.wait(), 0.25)


def flight_status(snap: Snapshot) -> Table:
    """The live table of `gcs fly` (reads a snapshot; computes nothing)."""
    progress = "" if snap.progress_m is None else f", {snap.progress_m[0]:.0f} of {snap.progress_m[1]:.0f} m"
    t = Table(title=f"{snap.mission.name}: {snap.phase} at {snap.t_s:.1f} s{progress}", title_justify="left")
    for col in ("vehicle", "mode", "armed", "north (m)", "east (m)", "alt (m)", "speed (m/s)", "form. err (m)",
                "link age (s)"):
        t.add_column(col, justify="left" if col in ("vehicle", "mode") else "right")
    for i, vid in enumerate(snap.ids):
        pos, vel = snap.pos_ned_m[i], snap.vel_ned_m_s[i]
        heard = not np.isnan(pos).any()
        t.add_row(vid + (" *" if i == snap.leader else ""), snap.modes[i] if i < len(snap.modes) else "-",
                  "yes" if i < len(snap.armed) and snap.armed[i] else "no",
                  *((f"{pos[0]:.1f}", f"{pos[1]:.1f}", f"{-pos[2]:.1f}") if heard else ("-",) * 3),
                  f"{np.hypot(vel[0], vel[1]):.1f}" if heard else "-",
                  "-" if snap.error_m is None else f"{snap.error_m[i]:.1f}",
                  "-" if np.isnan(snap.link_age_s[i]) else f"{snap.link_age_s[i]:.2f}")
    return t


def _f2(x: float | None) -> str:
    """x to 2 decimals; "-" for a figure a run did not have (ended before settling)."""
    return "-" if x is None else f"{x:.2f}"


def sweep_table(summary: list[dict], console: Console) -> None:
    """`gcs sweep`'s table: one row per mission and method (gcs.sim.sweep.summarise). Followers'
    formation error: holding phase (worst run's RMS and maximum), whole flight (median RMS)."""
    t = Table(title="sweep (clearance to the safe radius: negative = inside it; followers' formation error: "
                    "holding = from the gathering to the arrival)", title_justify="left")
    cols = [("mission", "mission", "{}"), ("method", "method", "{}"), ("runs", "runs", "{}"),
            ("arrived", "arrived", "{}"), ("arrival max (s)", "arrival_max_s", "{:.0f}"),
            ("with violation", "runs_with_violation", "{}"), ("static clear. (m)", "min_clearance_static_m", "{:.1f}"),
            ("moving clear. (m)", "min_clearance_moving_m", "{:.1f}"), ("min sep. (m)", "min_separation_m", "{:.1f}"),
            ("gathering max (s)", "gathering_max_s", "{:.1f}"),
            ("holding RMS max (m)", "holding_rms_max_m", "{:.2f}"),
            ("holding max (m)", "holding_max_m", "{:.2f}"),
            ("whole RMS median (m)", "err_rms_whole_median_m", "{:.2f}"),
            ("errors", "errors", "{}")]
    for label, _, _ in cols:
        t.add_column(label, justify="left" if label in ("mission", "method") else "right")
    for r in summary:
        bad = r["runs_with_violation"] or r["errors"] or r["arrived"] < r["runs"] - r["errors"]
        t.add_row(*("-" if r[k] is None else f.format(r[k]) for _, k, f in cols), style="red" if bad else None)
    console.print(t)
