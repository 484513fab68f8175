"""Every picture the project draws lives here (matplotlib, imported only on demand).

Each picture is a function that returns a matplotlib Figure, built without pyplot: it never
selects or changes the caller's backend (a notebook's stays as it is) and needs no display.
The *_figure(s) functions save them for the command line and the run folder."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from gcs.mission import Mission
    from gcs.sim.result import SimResult


def _figure(**kw):
    """A Figure with no pyplot and no backend switch (savefig renders it with Agg)."""
    from matplotlib.figure import Figure

    return Figure(**kw)


def _circle(xy, r, **kw):
    from matplotlib.patches import Circle

    return Circle(xy, r, **kw)


def _zones(ax, mission: Mission, obstacles) -> None:
    """Every static obstacle (a circle, or a polygon with its safe margin's outline, dashed)
    and the fence polygons, on axes whose x is east and y north."""
    import numpy as np
    from matplotlib.patches import Polygon

    from gcs.mission import geometry

    for o in obstacles:
        if o.polygon_m:
            body = np.array(o.polygon_m)
            ax.add_patch(Polygon(body[:, ::-1], closed=True, color="k"))
            safe = geometry.outline(body, o.safe_radius_m)
            ax.add_patch(Polygon(safe[:, ::-1], closed=True, fill=False, ls="--", color="k"))
            top = (float(safe[:, 1].mean()), float(safe[:, 0].max()) + 1)
        else:
            ax.add_patch(_circle((o.center_m[1], o.center_m[0]), o.radius_m, color="k"))
            ax.add_patch(_circle((o.center_m[1], o.center_m[0]), o.safe_radius_m, fill=False, ls="--", color="k"))
            top = (o.center_m[1], o.center_m[0] + o.safe_radius_m + 1)
        ax.annotate(o.id, top, ha="center", fontsize=8)
    for f in mission.fence_m:
        ax.add_patch(Polygon(np.array(f)[:, ::-1], closed=True, fill=False, color="tab:red", lw=1.5))


def _save(fig, path: str | Path, dpi: int, **kw) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, **kw)
    return path


def plan_figure(mission: Mission, plans: dict, out: str | Path) -> Path:
    """plan_fig saved as a PNG at `out`."""
    return _save(plan_fig(mission, plans), out, 120, bbox_inches="tight")


def plan_fig(mission: Mission, plans: dict) -> Figure:
    """Fig. 8: threat map as a colour field, obstacles, grid routes and Hermite curves;
    plans: {mode: gcs.planning.LeaderPlan}."""
    grid = next(iter(plans.values())).grid
    fig = _figure(figsize=(7.5, 7))
    ax = fig.subplots()
    n, e = mission.area.size_m
    # imshow with x = east, y = north, so the picture reads like a map
    im = ax.imshow(grid.threat, origin="lower", extent=(0, e, 0, n), cmap="YlOrRd", alpha=0.85)
    fig.colorbar(im, ax=ax, label="threat T (eq. 6)", shrink=0.8)
    _zones(ax, mission, mission.obstacles)
    colours = {"plain": "tab:blue", "paper": "tab:green", "cost": "tab:purple"}
    for mode, p in plans.items():
        c = colours.get(mode, "tab:gray")
        r = p.route
        ax.plot(r.path_m[:, 1], r.path_m[:, 0], ":", color=c, lw=1, alpha=0.9)
        _, pts = p.fitted.path.sample(0.5)
        ax.plot(pts[:, 1], pts[:, 0], "-", color=c, lw=2,
                label=f"{mode}: {r.length_m:.0f} m, threat {r.threat_cost:.0f}")
        ax.plot(p.fitted.knots_m[:, 1], p.fitted.knots_m[:, 0], "o", color=c, ms=3)
    ax.plot(*mission.start_m[::-1], "g^", ms=10, label="start")
    ax.plot(*mission.goal_m[::-1], "r*", ms=14, label="goal")
    ax.set(xlim=(0, e), ylim=(0, n), xlabel="east (m)", ylabel="north (m)",
           title=f"{mission.name}: leader route by planner mode (dotted: grid, solid: Hermite)")
    ax.set_aspect("equal")
    ax.legend(loc="lower right", fontsize=8)
    return fig


def sim_figures(mission: Mission, results: dict, out_dir: str | Path) -> list[Path]:
    """Fig. 9 (trajectories over the threat map with obstacles, the moving obstacle's track
    and the formation at a few instants; formation error over time) for each method, and
    Fig. 10 (per vehicle, the formation error of every method that ran: traditional
    against improved when both did)."""
    from gcs.planning.grid import build_grid

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    grid = build_grid(mission.area, mission.obstacles, mission.fence_m)
    paths = [_save(fig9(mission, method, r, grid), out / f"fig9_{method}.png", 110, bbox_inches="tight")
             for method, r in results.items()]
    if results:
        paths.append(_save(fig10(mission, results), out / "fig10_comparison.png", 110, bbox_inches="tight"))
    return paths


def fig9(mission: Mission, method: str, r: SimResult, grid=None) -> Figure:
    """One method's trajectories over the threat map, and its formation error over time
    (grid: the mission's gcs.planning.grid, built here when not given)."""
    import numpy as np

    if grid is None:
        from gcs.planning.grid import build_grid

        grid = build_grid(mission.area, mission.obstacles, mission.fence_m)
    n_, e_ = mission.area.size_m
    ids = [v.id for v in mission.vehicles]
    fig = _figure(figsize=(14, 6.2))
    ax, bx = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.1, 1]})
    ax.imshow(grid.threat, origin="lower", extent=(0, e_, 0, n_), cmap="YlOrRd", alpha=0.6)
    _zones(ax, mission, mission.obstacles_known_at(np.inf))
    for _, tables in r.tables:
        ax.plot(tables.points_m[:, :, 1].T, tables.points_m[:, :, 0].T, ":", color="gray", lw=0.8)
    for i, vid in enumerate(ids):
        ax.plot(r.pos_m[:, i, 1], r.pos_m[:, i, 0], lw=1.6, label=vid)
    for j, mv in enumerate(mission.moving_obstacles):
        ax.plot(r.moving_m[:, j, 1], r.moving_m[:, j, 0], "k--", lw=1, label=f"{mv.id} track")
    for t in np.linspace(r.t_s[0], r.t_s[-1], 6):
        k = min(int(np.searchsorted(r.t_s, t)), len(r.t_s) - 1)
        p = r.pos_m[k]
        ax.plot(np.append(p[:, 1], p[0, 1]), np.append(p[:, 0], p[0, 0]), "b-", lw=0.6, alpha=0.6)
        for j, mv in enumerate(mission.moving_obstacles):
            c = r.moving_m[k, j]
            ax.add_patch(_circle((c[1], c[0]), mv.safe_radius_m, fill=False, color="m", alpha=0.5))
    ax.set(xlim=(0, e_), ylim=(0, n_), xlabel="east (m)", ylabel="north (m)", title=f"{method}: trajectories")
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="lower right")
    err = np.linalg.norm(r.zeta_m, axis=2)
    for i, vid in enumerate(ids):
        bx.plot(r.t_s, np.maximum(err[:, i], 0.05), label=vid)
    for t, _ in r.events:
        bx.axvline(t, color="gray", ls=":", lw=1)
    bx.set(xlabel="time (s)", ylabel="|formation error| (m)", title="formation error (eq. 15)")
    bx.set_yscale("log")
    bx.legend(fontsize=8)
    return fig


def fig10(mission: Mission, results: dict) -> Figure:
    """Per vehicle, the formation error of every method that ran ({method: SimResult})."""
    import numpy as np

    ids = [v.id for v in mission.vehicles]
    fig = _figure(figsize=(5 * len(ids), 3.6))
    axes = fig.subplots(1, len(ids), sharey=True, squeeze=False)
    axes = axes[0]
    styles = {"traditional": "r-", "improved": "b-"}
    for i, vid in enumerate(ids):
        for method, r in results.items():
            axes[i].plot(r.t_s, np.maximum(np.linalg.norm(r.zeta_m[:, i], axis=1), 0.05), styles.get(method, "g-"),
                         lw=1, label=method)
        lead = " (leader)" if i == mission.leader_index else ""
        axes[i].set(title=f"{vid}{lead}", xlabel="time (s)")
        axes[i].set_yscale("log")
    axes[0].set_ylabel("|formation error| (m)")
    axes[0].legend(fontsize=8)
    return fig


def sweep_figure(summary: list[dict], out: str | Path) -> Path:
    """sweep_fig saved as a PNG at `out`."""
    return _save(sweep_fig(summary), out, 110)


def sweep_fig(summary: list[dict]) -> Figure:
    """`gcs sweep`: worst clearance to any safe radius and median follower error per mission."""
    names = [f"{r['mission']}\n{r['method']}" if len({x['method'] for x in summary}) > 1 else r["mission"]
             for r in summary]
    clear = [min([c for c in (r["min_clearance_static_m"], r["min_clearance_moving_m"]) if c is not None],
                 default=float("nan")) for r in summary]
    err = [r["err_rms_whole_median_m"] if r["err_rms_whole_median_m"] is not None else float("nan") for r in summary]
    fig = _figure(figsize=(max(6.0, 0.7 * len(names)), 6.5))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    a1.bar(names, clear, color=["tab:red" if c < 0 else "tab:green" for c in clear])
    a1.axhline(0.0, color="k", lw=0.8)
    a1.set_ylabel("worst clearance to a\nsafe radius (m)")
    a2.bar(names, err, color="tab:blue")
    a2.set_ylabel("followers' formation error\nRMS, whole flight (m)")
    a2.tick_params(axis="x", rotation=60, labelsize=8)
    fig.tight_layout()
    return fig
