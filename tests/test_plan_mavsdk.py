"""Our .plan files read by a reader nobody here wrote: MAVSDK's QGroundControl importer
(mission_raw, C++ core). What gcs export --qgc writes, MAVSDK takes as the same fence
vertices, exclusion zones and waypoints to its 1e-7 degree integers; and what gcs
import reads from MAVSDK's own sample plans, MAVSDK's importer reads as the same route."""

import asyncio
import json

import numpy as np
import pymap3d
import pytest

from gcs import cli, mission
from sitl_stub.server import StubConfig, StubServer
from tests.conftest import ROOT
from tests.stubkit import free_udp_port

pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.component_type import ComponentType  # noqa: E402

pytestmark = pytest.mark.timeout(120)
FENCE_IN, FENCE_OUT, CIRCLE_IN, CIRCLE_OUT = 5001, 5002, 5003, 5004     # MAV_CMD_NAV_FENCE_*
PLANS = ROOT / "tests" / "data" / "plans"


async def _mavsdk_reads(texts: list[str]) -> list:
    """MAVSDK's import of each plan text (it needs a system: the bundled stub, on loopback)."""
    port = free_udp_port()
    server = StubServer(StubConfig(spawns_ned_m=np.zeros((1, 2)), in_ports=[0], out_ports=[port]))
    await server.start()
    task = asyncio.create_task(server.run())
    try:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await m.first_autopilot(timeout_s=10)
            assert system is not None
            raw = MissionRawAsync(system)
            return [await raw.import_qgroundcontrol_mission_from_string(t) for t in texts]
    finally:
        server.stop()
        await task
        server.close()


def _e7(lat_lon) -> tuple[int, int]:
    return round(lat_lon[0] * 1e7), round(lat_lon[1] * 1e7)


def test_mavsdk_reads_our_plan_as_the_same_zones_and_route(tmp_path):
    src = ROOT / "missions" / "scenarios" / "city_block.json"
    plan_f = tmp_path / "city.plan"
    assert cli.main(["export", str(src), "--qgc", str(plan_f)]) == 0          # in process: the suite's time
    plan = json.loads(plan_f.read_text())
    (data,) = asyncio.run(_mavsdk_reads([plan_f.read_text()]))
    fence = data.geofence_items
    want = []
    for p in plan["geoFence"]["polygons"]:
        cmd = FENCE_IN if p["inclusion"] else FENCE_OUT
        want += [(cmd, len(p["polygon"]), *_e7(v)) for v in p["polygon"]]
    want += [(CIRCLE_OUT, c["circle"]["radius"], *_e7(c["circle"]["center"])) for c in plan["geoFence"]["circles"]]
    got = [(f.command, f.param1, f.x, f.y) for f in fence]
    assert len(got) == len(want)
    for g, w in zip(sorted(got), sorted(want), strict=True):
        # MAVSDK truncates degrees to 1e-7 integers where we round: one unit (1 cm) apart at most
        assert g[:2] == w[:2] and abs(g[2] - w[2]) <= 1 and abs(g[3] - w[3]) <= 1, (g, w)
    m = mission.load(src)
    assert sum(1 for g in got if g[0] == FENCE_OUT) == sum(len(o.polygon_m) for o in m.obstacles if o.polygon_m)
    assert sum(1 for g in got if g[0] == FENCE_IN) == len(m.fence_m[0])
    route = np.array([(i.x, i.y) for i in data.mission_items if i.command in (16, 22)])
    want_route = np.array([_e7(it["params"][4:6]) for it in plan["mission"]["items"]])
    assert route.shape == want_route.shape and np.abs(route - want_route).max() <= 1


def test_mavsdk_and_gcs_read_the_same_route_from_mavsdks_own_plans(tmp_path):
    """The survey's transect waypoints and the sample's waypoints, in order, as MAVSDK's
    importer reads them and as gcs import does (to a centimetre)."""
    names = ["mavsdk_qgroundcontrol_sample.plan", "mavsdk_qgroundcontrol_sample_with_survey.plan"]
    texts = []
    for n in names:
        # MAVSDK v4's importer refuses its own samples' version-1 (empty) geofence and rally
        # sections; give it the empty version-2 ones it reads, the rest of the file as published
        plan = json.loads((PLANS / n).read_text())
        assert not plan["geoFence"].get("polygon") and not plan["rallyPoints"]["points"]
        plan["geoFence"] = {"version": 2, "polygons": [], "circles": []}
        plan["rallyPoints"] = {"version": 2, "points": []}
        texts.append(json.dumps(plan))
    reads = asyncio.run(_mavsdk_reads(texts))
    template = tmp_path / "solo.json"
    template.write_text(json.dumps({"vehicles": [{"id": "UAV1", "role": "leader", "offset_m": [0, 0, 0]}],
                                    "limits": {"desired_speed_m_s": 1.0, "v_min_m_s": 0, "v_max_m_s": 4,
                                               "a_max_m_s2": 4, "delta_v_m_s": 0.5}}))
    for name, data in zip(names, reads, strict=True):
        out_f = tmp_path / f"{name}.json"
        assert cli.main(["import", str(PLANS / name), "--out", str(out_f), "--template", str(template)]) == 0
        m = mission.load(out_f)
        o = m.geodetic_origin

        theirs = [pymap3d.geodetic2ned(i.x / 1e7, i.y / 1e7, o.alt_m, o.lat_deg, o.lon_deg, o.alt_m)[:2]
                  for i in data.mission_items if i.command in (16, 22) and (i.x or i.y)]
        ours = [m.start_m] + list(m.waypoints_m) + ([] if np.allclose(m.goal_m, m.start_m) else [m.goal_m])
        if "survey" in name:
            ours = ours[1:]                       # the route starts at the planned home, MAVSDK's items do not
        np.testing.assert_allclose(np.array(ours), np.array(theirs), atol=0.02)
