"""Every picture the project draws lives here (matplotlib, Agg; imported only on demand)."""

from __future__ import annotations

from pathlib import Path



def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plan_figure(mission, plans: dict, out: str | Path) -> Path:
    """Fig. 8: threat map as a colour field, obstacles, grid routes and Hermite curves."""
    plt = _plt()
    grid = next(iter(plans.values())).grid
    fig, ax = plt.subplots(figsize=(7.5, 7))
    n, e = mission.area.size_m
    # imshow with x = east, y = north, so the picture reads like a map
    im = ax.imshow(grid.threat, origin="lower", extent=(0, e, 0, n), cmap="YlOrRd", alpha=0.85)
    fig.colorbar(im, ax=ax, label="threat T (eq. 6)", shrink=0.8)
    for o in mission.obstacles:
        ax.add_patch(plt.Circle((o.center_m[1], o.center_m[0]), o.radius_m, color="k"))
        ax.add_patch(plt.Circle((o.center_m[1], o.center_m[0]), o.safe_radius_m, fill=False, ls="--", color="k"))
        ax.annotate(o.id, (o.center_m[1], o.center_m[0] + o.safe_radius_m + 1), ha="center", fontsize=8)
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
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


