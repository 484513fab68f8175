"""`gcs` command line: parse, load the mission, run, print. Thin by design."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys

from gcs import __version__
from gcs.errors import GcsError, MissionError
from px4wire.errors import WireError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gcs", description="Leader-follower formation ground station (PX4 over MAVLink).")
    p.add_argument("--version", action="version", version=f"gcs {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_plan(sub)
    _add_sim(sub)
    _add_sweep(sub)
    _add_fly(sub)
    _add_view(sub)
    _add_sitl(sub)
    _add_export(sub)
    _add_import(sub)
    _add_schema(sub)
    _add_check(sub)
    _add_warm(sub)
    return p


def _add_plan(sub) -> None:
    """`gcs plan`'s arguments."""
    plan = sub.add_parser("plan", help="plan the leader's route (threat-aware A* + Hermite curve)",
                          description="Plan the leader's global route and print Table 1 for each planner mode.")
    plan.add_argument("mission", help="mission JSON file")
    plan.add_argument("--mode", choices=("plain", "paper", "cost", "all"), default="all",
                      help="planner mode (default: all, side by side)")
    plan.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    plan.add_argument("--plot", metavar="FILE.png", help="save a picture like the paper's Fig. 8")
    plan.set_defaults(run=_plan)


def _add_sim(sub) -> None:
    """`gcs sim`'s arguments."""
    sim = sub.add_parser("sim", help="fly the mission in process (the paper's simulation) and print metrics",
                         description="Simulate the formation flight with the improved method, the traditional "
                                     "leader-follower baseline, or both, and print per-vehicle metrics.")
    sim.add_argument("mission", help="mission JSON file")
    sim.add_argument("--method", choices=("improved", "traditional", "both"), default="both")
    sim.add_argument("--seed", type=int, help="noise seed (default: the mission's)")
    sim.add_argument("--control-rate", type=float, metavar="HZ", help="control rate (default: the mission's)")
    sim.add_argument("--settle", type=float, default=10.0, metavar="S",
                     help="formation error statistics from this time on (default 10 s)")
    sim.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    sim.add_argument("--vehicle", choices=("px4", "paper"), default="px4",
                     help="vehicle model: PX4's velocity control over SIH's quadrotor (default: what flight sees), "
                          "or the paper's double integrator (eq. 1-2)")
    sim.add_argument("--laws", choices=("ours", "printed"), default="ours",
                     help="the controller gcs fly flies (default), or the paper's laws exactly as printed (no "
                          "formation level, conflict prediction, guards, leak or arrival taper)")
    sim.add_argument("--formation-level", choices=("sidestep", "timing", "off"),
                     help="the formation-level layer (default: the mission's control.formation_level)")
    sim.add_argument("--duration", type=float, metavar="S",
                     help="the run's time limit (default: the mission's sim.duration_s); it ends earlier "
                          "when the formation has arrived")
    sim.add_argument("--start", choices=("mission", "hover"), default="mission",
                     help="the vehicles' velocities at the start: the mission's (default, the paper's initial "
                          "conditions) or at rest, as gcs fly starts the formation")
    sim.add_argument("--plot", metavar="DIR", help="write Fig. 9 and Fig. 10 style pictures here")
    sim.set_defaults(run=_sim)


def _add_sweep(sub) -> None:
    """`gcs sweep`'s arguments."""
    sweep = sub.add_parser("sweep", help="simulate missions x seeds x methods in parallel; CSV, table, picture",
                           description="Simulate every mission (files, or every *.json in a folder) for each seed "
                                       "and method on Dask (a local cluster, or --scheduler); stream one CSV row "
                                       "per run as it finishes (a rerun skips the runs already done), a summary "
                                       "table and a picture.")
    sweep.add_argument("missions", nargs="+", help="mission files or folders (e.g. missions/scenarios)")
    sweep.add_argument("--seeds", type=int, default=3, metavar="N", help="seeds 0 .. N-1 (default 3)")
    sweep.add_argument("--method", choices=("improved", "traditional", "both"), default="improved")
    sweep.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", dest="overrides",
                       help="override a mission field for every run, e.g. --set control.l1_m=20 (repeatable)")
    sweep.add_argument("--vehicle", choices=("px4", "paper"), default="px4", help="vehicle model (default px4)")
    sweep.add_argument("--workers", type=int, default=2, metavar="N",
                       help="worker processes of the local Dask cluster (default 2)")
    sweep.add_argument("--scheduler", metavar="tcp://HOST:8786",
                       help="run on this existing Dask cluster instead (its workers need this package installed)")
    sweep.add_argument("--settle", type=float, default=10.0, metavar="S",
                       help="the 'settled' formation error from this time on (default 10 s)")
    sweep.add_argument("--duration", type=float, metavar="S", help="cut every run to S seconds (default the mission's)")
    sweep.add_argument("--out", metavar="DIR", default="sweep", help="where runs.csv, summary.json and "
                                                                    "sweep.png go (default ./sweep)")
    sweep.add_argument("--json", action="store_true", help="print the summary as JSON instead of a table")
    sweep.set_defaults(run=_sweep)


def _add_fly(sub) -> None:
    """`gcs fly`'s arguments."""
    fly = sub.add_parser("fly", help="fly the formation over MAVLink (the bundled stub or real PX4 vehicles)",
                         description="Connect, arm, take off, fly the formation in OFFBOARD, land; "
                                     "writes a run folder.")
    fly.add_argument("mission", help="mission JSON file, or a bundled mission by name (paper, head_on, ...)")
    fly.add_argument("--speed-factor", type=float, default=1.0, metavar="K",
                     help="simulated seconds per real second (stub vehicles only)")
    fly.add_argument("--out", metavar="DIR", help="run folder (default runs/<timestamp>/)")
    fly.add_argument("--hold", action="store_true", help="hold at the end instead of landing")
    fly.add_argument("--quiet", action="store_true", help="no live view, only the result")
    fly.add_argument("--no-plots", dest="plots", action="store_false",
                     help="write no figures into the run folder (the data, metrics and logs are written)")
    fly.add_argument("--stub-arg", action="append", default=[], metavar="ARG",
                     help="pass ARG to the bundled sitl-stub (fault injection, e.g. --stub-arg=--deny-arm=1)")
    fly.add_argument("--forward", action="append", default=[], metavar="URL",
                     help="send every vehicle's frames to URL too, and what comes back to the vehicle it names "
                          "(QGroundControl beside gcs: udpout://127.0.0.1:14550); repeatable")
    fly.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file (64 hex digits or a "
                     "passphrase, mode 600); overrides the mission's flight.signing_key_file")
    _add_web(fly, "a live map of the flight in the browser at http://HOST:PORT/ (HOST: 127.0.0.1 unless given; "
                  "PORT 0: any free one)", "after the flight")
    fly.set_defaults(run=_fly)


def _add_web(p, what: str, after: str) -> None:
    """--web and --web-linger (gcs fly, gcs view)."""
    p.add_argument("--web", metavar="[HOST:]PORT", help=what)
    p.add_argument("--web-linger", type=float, default=None, metavar="S",
                   help=f"keep serving the map this many seconds {after} (default: until Ctrl-C)")


def _add_view(sub) -> None:
    """`gcs view`'s arguments."""
    view = sub.add_parser("view", help="replay a gcs fly run folder on the live map's page, with a time slider",
                          description="Serve a run folder (mission.json, plans.json, timeseries.csv) on the page "
                                      "gcs fly --web shows live, with a time slider and play button.")
    view.add_argument("run_dir", metavar="RUN", help="gcs fly run folder")
    _add_web(view, "where to serve the page (default 127.0.0.1:8765; PORT 0: any free one)", "after it starts")
    view.set_defaults(run=_view)


def _view(args) -> int:
    import asyncio
    from pathlib import Path

    from gcs.ui.web import run as web_run
    from gcs.ui.web.address import parse_address

    address = parse_address(args.web or "127.0.0.1:8765")
    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(web_run.view(Path(args.run_dir), address, args.web_linger))
    return 0


def _add_sitl(sub) -> None:
    """`gcs sitl`'s arguments."""
    sitl = sub.add_parser("sitl", help="start real PX4 SITL (SIH) for a mission's vehicles",
                          description="Start one PX4 SIH instance per vehicle, each at its mission position, write "
                                      "the mission with every connection filled in, and stop them all on Ctrl-C.")
    sitl.add_argument("mission", help="mission JSON file")
    sitl.add_argument("--px4", metavar="PATH", help="PX4 build folder (bin/px4 + etc/) or its bin/px4 "
                                                    "(default: $PX4_SITL)")
    sitl.add_argument("--out", metavar="MISSION_OUT", help="where to write the mission for these vehicles "
                                                          "(default: MISSION_px4.json beside it)")
    sitl.add_argument("--first-instance", type=int, default=0, metavar="N",
                      help="PX4 instance of the first vehicle (default 0: ports 14540 + i)")
    sitl.set_defaults(run=lambda a: __import__("gcs.flight.sitl", fromlist=["run"]).run(a.mission, a.px4, a.out,
                                                                                  a.first_instance))


def _add_export(sub) -> None:
    """`gcs export`'s arguments."""
    export = sub.add_parser("export", help="a run for map tools (KML), or a mission for QGroundControl (.plan)",
                            description="RUN --kml: a gcs fly run folder's tracks and the mission's obstacles as "
                                        "KML (Google Earth), from its tracks.geojson, or rebuilt from its "
                                        "timeseries.csv and mission.json. MISSION --qgc: the mission's area, "
                                        "obstacles and the leader's planned route as a QGroundControl plan.")
    export.add_argument("source", metavar="RUN|MISSION", help="gcs fly run folder (--kml) or mission file (--qgc)")
    what = export.add_mutually_exclusive_group(required=True)
    what.add_argument("--kml", metavar="FILE.kml", help="write the run as KML")
    what.add_argument("--qgc", metavar="FILE.plan", help="write the mission as a QGroundControl plan")
    export.set_defaults(run=_export)


def _add_import(sub) -> None:
    """`gcs import`'s arguments."""
    imp = sub.add_parser("import", help="a mission from a QGroundControl plan, a KML or a GeoJSON file",
                         description="Make a mission from what a planning tool drew: a QGroundControl .plan, a "
                                     "KML or a GeoJSON file, or several of them (zones from one, the route from "
                                     "another). Inclusion zones make the fence, exclusion zones the obstacles, the "
                                     "mission items with a position the route through its waypoints; vehicles, "
                                     "limits and gains come from --template. Every item not taken is listed "
                                     "(docs/zones.md).")
    imp.add_argument("plans", nargs="+", metavar="FILE", help="a .plan, .kml or .geojson file")
    imp.add_argument("--out", metavar="MISSION.json", required=True, help="where to write the mission")
    imp.add_argument("--template", metavar="MISSION", help="mission whose vehicles, limits and gains to fly "
                                                          "(default: a leader with a follower 20 m either side)")
    imp.set_defaults(run=_import)


def _add_schema(sub) -> None:
    """`gcs schema`'s arguments."""
    schema = sub.add_parser("schema", help="print the mission format's JSON Schema",
                            description="Print the JSON Schema of mission files (draft 2020-12), for an editor "
                                        "(a mission may name it in \"$schema\"). --from: the schema the given "
                                        "mission files' keys make (how the published one is made).")
    schema.add_argument("--from", dest="sources", nargs="+", metavar="MISSION",
                        help="mission files or folders to make it from")
    schema.set_defaults(run=_schema)


def _add_warm(sub) -> None:
    """`gcs warm`'s arguments."""
    warm = sub.add_parser("warm", help="compile the numba kernels once (make setup does; after pipx install, run it)",
                          description="Plan and simulate the bundled paper mission once, so that numba compiles "
                                      "the planner's, the control law's and the simulation's kernels into its disk "
                                      "cache now (10-30 s), not in the first gcs plan, sim or fly.")
    warm.set_defaults(run=_warm)


def _warm(args) -> int:
    from gcs.sim import warm

    print(f"kernels compiled and cached in {warm(5.0):.1f} s")
    return 0


def _add_check(sub) -> None:
    """`gcs check`'s arguments."""
    check = sub.add_parser("check", help="validate a mission file and say what is wrong",
                           description="Load and validate a mission file; exit 0 if it is valid.")
    check.add_argument("mission", help="mission JSON file")
    check.set_defaults(run=_check)


def _emit(summary, as_json: bool, table) -> None:
    """One JSON object on stdout, or table(console) for people."""
    if as_json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return
    from gcs.ui import report

    table(report.console())


def _read_json(path, what: str):
    """A JSON file, or a one-line GcsError naming it."""
    from pathlib import Path

    try:
        return json.loads(Path(path).read_text())
    except OSError as e:
        raise GcsError(f"{path}: cannot read {what} ({e.strerror or e})") from None
    except ValueError as e:
        raise GcsError(f"{path}: not JSON ({e})") from None


def _export(args) -> int:
    from pathlib import Path

    from gcs import mission
    from gcs.io import geo

    if args.qgc:
        from gcs.io import qgc
        from gcs.planning import plan_leader_path

        m = mission.load(args.source)
        route = plan_leader_path(m).fitted.path.params.points_m
        plan = qgc.to_plan(m, route)
        Path(args.qgc).write_text(json.dumps(plan, indent=2) + "\n")
        print(f"QGroundControl plan: {args.qgc} ({len(plan['mission']['items'])} mission items, "
              f"{len(plan['geoFence']['circles'])} exclusion circles)")
        return 0
    run = Path(args.source)
    if not run.is_dir():
        raise GcsError(f"{run}: not a run folder")
    tracks = run / "tracks.geojson"
    if not tracks.exists():
        if not (run / "mission.json").exists():
            raise GcsError(f"{run}: has neither tracks.geojson nor mission.json (not a gcs fly run folder?)")
        geo.write_tracks(run, mission.load(run / "mission.json"))
    try:
        collection = json.loads(tracks.read_text())
    except (OSError, ValueError) as e:
        raise GcsError(f"{tracks}: not readable GeoJSON ({e})") from None
    Path(args.kml).write_text(geo.geojson_to_kml(collection))
    print(f"KML: {args.kml} ({len(collection.get('features', []))} placemarks)")
    return 0


def _import(args) -> int:
    from pathlib import Path

    from gcs import mission
    from gcs.errors import PlanningError
    from gcs.io import drawn as drawing
    from gcs.planning import plan_leader_path
    from gcs.planning.leader import WaypointTurnError

    template = _read_json(args.template, "the template mission") if args.template else None
    merged = None
    for f in args.plans:
        try:
            one = _read_drawing(Path(f))
        except MissionError as e:
            raise GcsError(f"{f}: {e}") from None
        merged = one if merged is None else merged.merged(one)
    assert merged is not None
    where = ", ".join(args.plans)
    try:
        doc = drawing.to_mission(merged, template, Path(args.out).stem)
        m = mission.parse(doc)
    except MissionError as e:
        raise GcsError(f"{where}: {e}") from None
    try:                                       # refused, naming the item, when its route cannot be flown
        plan_leader_path(m)
    except WaypointTurnError as e:
        item = drawing.route_of(merged)[1][e.index][0]
        raise GcsError(f"{where}: {item}: {e.why}; fly slower (--template with a lower limits.desired_speed_m_s) "
                       f"or move it") from None
    except PlanningError as e:
        raise GcsError(f"{where}: the imported route cannot be planned: {e}") from None
    Path(args.out).write_text(json.dumps(doc, indent=2) + "\n")
    polys = sum(1 for o in m.obstacles if o.polygon_m)
    print(f"mission: {args.out} ({len(m.obstacles)} obstacles, {polys} of them polygons; "
          f"{len(m.fence_m)} fence polygons; {len(m.waypoints_m)} waypoints; area {m.area.size_m[0]:g} x "
          f"{m.area.size_m[1]:g} m; route {list(m.start_m)} -> {list(m.goal_m)} m)")
    for line in merged.skipped:
        print(f"not taken: {line}")
    return 0


def _read_drawing(path):
    """A .plan, .kml or .geojson file as a gcs.io.drawn.Drawn, by its suffix (a .json by its content)."""
    from gcs.io import mapfiles, qgc

    suffix = path.suffix.lower()
    if suffix == ".kml":
        try:
            data = path.read_bytes()
        except OSError as e:
            raise GcsError(f"{path}: cannot read the KML file ({e.strerror or e})") from None
        return mapfiles.read_kml(data, f"{path.name} (KML)")
    doc = _read_json(path, "the plan")
    if suffix == ".plan" or (isinstance(doc, dict) and doc.get("fileType") == "Plan"):
        return qgc.read_plan(doc, path.name)
    if suffix in (".geojson", ".json"):
        return mapfiles.read_geojson(doc, f"{path.name} (GeoJSON)")
    raise GcsError(f"{path}: not a .plan, .kml or .geojson file")


def _schema(args) -> int:
    from pathlib import Path

    from gcs import mission

    if not args.sources:
        print(json.dumps(mission.json_schema(), indent=2))
        return 0
    files = [f for src in map(Path, args.sources) for f in (sorted(src.rglob("*.json")) if src.is_dir() else [src])]
    docs = [_read_json(f, "the mission") for f in files]
    for f, d in zip(files, docs, strict=True):                       # each valid, or its own one-line error
        try:
            mission.parse(d)
        except MissionError as e:
            raise GcsError(f"{f}: {e}") from None
    print(json.dumps(mission.json_schema(docs), indent=2))
    return 0


def _check(args) -> int:
    from gcs import mission

    m = mission.load(args.mission)
    print(f"{args.mission}: valid mission {m.name!r}: {len(m.vehicles)} vehicles, "
          f"{len(m.obstacles)} obstacles (+{len(m.popup_obstacles)} pop-up, {len(m.moving_obstacles)} moving)")
    return 0


def _plan(args) -> int:
    from gcs import mission
    from gcs.planning import plan_leader_path
    from gcs.ui import report

    m = mission.load(args.mission)
    modes = ("plain", "paper", "cost") if args.mode == "all" else (args.mode,)
    plans = {mode: plan_leader_path(m, mode=mode) for mode in modes}
    summary = report.plan_summary(plans)
    if args.plot:
        from gcs.ui import plot

        plot.plan_figure(m, plans, args.plot)
    def table(console):
        report.plan_table(summary, console)
        if args.plot:
            console.print(f"plot: {args.plot}")

    _emit(summary, args.json, table)
    return 0


def _sim(args) -> int:
    from gcs import mission
    from gcs.sim import metrics, simulate
    from gcs.ui import report

    m = mission.load(args.mission)
    if args.control_rate is not None and args.control_rate <= 0:
        raise GcsError(f"--control-rate: must be > 0, got {args.control_rate:g}")
    methods = ("improved", "traditional") if args.method == "both" else (args.method,)
    if args.duration is not None and args.duration <= 0:
        raise GcsError(f"--duration: must be > 0, got {args.duration:g}")
    results = {k: simulate(m, k, seed=args.seed, control_rate_hz=args.control_rate,
                            vehicle=args.vehicle, start=args.start, formation_level=args.formation_level,
                            laws=args.laws, duration_s=args.duration) for k in methods}
    summary = {"methods": {k: metrics.method_metrics(r, m, args.settle) for k, r in results.items()}}
    if len(methods) == 2:
        summary["ratio_improved_to_traditional"] = metrics.ratios(summary["methods"]["improved"],
                                                                 summary["methods"]["traditional"])
    pictures = []
    if args.plot:
        from gcs.ui import plot

        pictures = plot.sim_figures(m, results, args.plot)
    def table(console):
        report.sim_table(summary, console, m)
        for p in pictures:
            console.print(f"plot: {p}")

    _emit(summary, args.json, table)
    return 0


def _sweep(args) -> int:
    from pathlib import Path

    from gcs.sim import sweep, sweep_dask
    from gcs.ui import report

    if args.seeds < 1 or args.workers < 1:
        raise GcsError("--seeds and --workers: must be at least 1")
    methods = ("improved", "traditional") if args.method == "both" else (args.method,)
    specs = sweep.grid(args.missions, args.seeds, methods, [sweep.parse_set(s) for s in args.overrides],
                       args.vehicle, args.settle, args.duration)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise GcsError(f"--out {out}: cannot write there ({e.strerror or e})") from None
    on_row, close = sweep_dask.progress_printer(args.json)
    try:
        rows, skipped = sweep_dask.run(specs, out / "runs.csv", args.scheduler, args.workers, on_row)
    finally:
        close()
    if skipped:
        print(f"{skipped} of {len(specs)} runs were already in {out / 'runs.csv'}: skipped", file=sys.stderr)
    summary = sweep.summarise(rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    from gcs.ui import plot

    picture = plot.sweep_figure(summary, out / "sweep.png")
    def table(console):
        report.sweep_table(summary, console)
        console.print(f"runs: {out / 'runs.csv'}  summary: {out / 'summary.json'}  plot: {picture}")

    _emit(summary, args.json, table)
    return 0 if all(not r["error"] for r in rows) else 2


def _fly(args) -> int:
    import asyncio
    import shutil
    import signal
    import time as _time
    from pathlib import Path

    from gcs import mission
    from gcs.flight.fly import Flight
    from gcs.ui.web.address import parse_address

    m = _fly_mission(args)
    # a bad --web stops here, before a run folder exists
    address = None if args.web is None else parse_address(args.web)
    out = Path(args.out) if args.out else Path("runs") / _time.strftime("%Y%m%d-%H%M%S")
    try:
        out.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(mission.resolve(args.mission), out / "mission.json")     # the run folder says what was flown
    except shutil.SameFileError:
        pass
    except OSError as e:
        raise GcsError(f"{out}: cannot write the run folder ({e.strerror or e})") from None
    web = None
    if address is not None:                         # aiohttp only with --web
        from gcs.ui.web.server import MapServer

        web = MapServer("live")
    flight = Flight(m, out, args.speed_factor, "hold" if args.hold else None, args.quiet,
                    log=lambda s: print(s, flush=True), stub_args=args.stub_arg, plots=args.plots,
                    forward=args.forward, web=web)

    async def go():
        task = asyncio.current_task()
        asyncio.get_running_loop().add_signal_handler(signal.SIGINT, task.cancel)
        if address is None:
            return await flight.run()
        from gcs.ui.web import run as web_run  # aiohttp only with --web

        return await web_run.fly_with_map(flight, address, args.web_linger)

    try:
        summary = asyncio.run(go())
    except asyncio.CancelledError:
        raise GcsError(f"interrupted: vehicles left in {m.flight.on_abort}; run folder {out}") from None
    return _fly_outcome(summary, args, m, out)


def _fly_mission(args):
    """gcs fly's mission with its options applied, every option checked before anything starts."""
    from dataclasses import replace

    from gcs import mission
    from gcs.link import forward

    m = mission.load(args.mission)
    if args.signing_key:
        m = replace(m, flight=replace(m.flight, signing_key_file=args.signing_key))
    if args.speed_factor <= 0:
        raise GcsError(f"--speed-factor: must be > 0, got {args.speed_factor:g}")
    if args.speed_factor != 1.0 and any(v.connection != "stub" for v in m.vehicles):
        raise GcsError("--speed-factor: only for missions flown entirely on the bundled stub")
    for url in args.forward:                       # named before anything starts
        forward.endpoint(url)
    return m


def _fly_outcome(summary: dict, args, m, out) -> int:
    """gcs fly's report and exit code: 0 arrived, 3 not completed, 4 completed but not arrived."""
    from gcs.ui import report

    if "metrics" in summary and not args.quiet:
        report.sim_table({"methods": {"flight": summary["metrics"]}}, report.console(), m)
    print(f"run folder: {out}" + ("" if summary["completed"] else " (flight did not complete)"))
    if not summary["completed"]:
        return 3
    if not summary.get("arrived", False):
        print(f"gcs: the formation did not arrive at its goal slots within the time limit "
              f"(sim.duration_s = {m.sim.duration_s:g} s)", file=sys.stderr)
        return 4
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return args.run(args)
    except WireError as e:                       # GcsError, or the shared package's (a key file)
        print(f"gcs: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:                          # a socket, a file: one line, never a traceback
        print(f"gcs: error: {e.strerror or e}{f': {e.filename}' if getattr(e, 'filename', None) else ''}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gcs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
