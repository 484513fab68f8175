"""A flight in geodetic form for map tools: the run's tracks and the mission's
obstacles as GeoJSON (RFC 7946: WGS-84, [longitude, latitude, altitude]) and as KML.

Positions are the mission's NED frame about its geodetic origin (gcs.mission), converted
with pymap3d's ellipsoidal NED, the same conversion the links use the other way.
Altitudes are metres above mean sea level: the origin's altitude minus down.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING
from xml.sax.saxutils import escape

import numpy as np

from gcs.errors import GcsError
from gcs.mission import geometry
from gcs.mission.frames import ned_to_geodetic

if TYPE_CHECKING:
    from gcs.mission import Mission

CIRCLE_VERTICES = 48          # an obstacle's circle as a polygon
TRACK_EVERY_S = 0.2           # a track keeps one point per this much time (the series has 50 per s)


def read_tracks(run_dir: Path, mission: Mission, fields: tuple[str, ...] = ("n_m", "e_m", "d_m")
                ) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The run's timeseries.csv: time (T,) s, phase per row, and the mission's vehicles'
    `fields` (gcs.flight.recorder.SERIES_FIELDS; default the NED position) as (T, n, len(fields)),
    in mission order. A last line cut short (a flight killed mid-write) is left out; any
    other bad cell is a GcsError naming the file."""
    path = Path(run_dir) / "timeseries.csv"
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise GcsError(f"{path}: cannot read the run's time series ({e.strerror or e})") from None
    if rows and None in rows[-1].values():
        rows.pop()                                  # DictReader fills a short row's missing cells with None
    try:
        t = np.array([float(r["t_s"]) for r in rows])
        values = np.array([[[float(r[f"{v.id}_{q}"]) for q in fields] for v in mission.vehicles]
                           for r in rows]).reshape(len(rows), len(mission.vehicles), len(fields))
    except (KeyError, ValueError, TypeError) as e:
        raise GcsError(f"{path}: not a gcs fly time series for this mission ({e})") from None
    return t, [r["phase"] for r in rows], values


def _circle(origin, centre_m, radius_m: float) -> list:
    """A circle about centre_m (north, east) at the origin's altitude, as a closed ring."""
    a = np.linspace(0.0, 2 * math.pi, CIRCLE_VERTICES + 1)
    ned = np.stack([centre_m[0] + radius_m * np.cos(a), centre_m[1] + radius_m * np.sin(a), np.zeros_like(a)], axis=1)
    lat, lon, _ = ned_to_geodetic(origin, ned)
    ring = [[round(float(x), 8), round(float(y), 8)] for x, y in zip(lon, lat, strict=True)]
    ring[-1] = ring[0]                                  # closed exactly (RFC 7946 3.1.6)
    return [ring]


def _ring(origin, polygon_ne_m) -> list:
    """A polygon (v, 2) NED as a GeoJSON Polygon's coordinates: one closed ring, counter-
    clockwise as RFC 7946 asks for an exterior ring."""
    p = np.asarray(polygon_ne_m, float).reshape(-1, 2)
    lat, lon, _ = ned_to_geodetic(origin, np.column_stack([p, np.zeros(len(p))]))
    ring = [[round(float(b), 8), round(float(a), 8)] for a, b in zip(lat, lon, strict=True)]
    x, y = np.array([r[0] for r in ring]), np.array([r[1] for r in ring])
    if np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) < 0:       # clockwise in lon, lat
        ring = ring[::-1]
    return [ring + ring[:1]]


def _line(origin, ned_m: np.ndarray) -> list:
    lat, lon, alt = ned_to_geodetic(origin, ned_m)
    return [[round(float(x), 8), round(float(y), 8), round(float(z), 2)] for x, y, z in zip(lon, lat, alt, strict=True)]


def tracks_geojson(mission: Mission, t_s: np.ndarray, pos_ned_m: np.ndarray, moving_s: float) -> dict:
    """A FeatureCollection: each vehicle's track, t_s (T,) and pos_ned_m (T, n, 3), as a
    LineString thinned to TRACK_EVERY_S; every static and pop-up obstacle's safe radius as
    a Polygon at the origin's altitude (its radius and influence radius in the properties); each moving obstacle's
    track over moving_s seconds from its start (the formation phase) as a LineString."""
    o = mission.geodetic_origin
    feats = []
    if len(t_s):
        keep = np.flatnonzero(np.diff(np.floor((t_s - t_s[0]) / TRACK_EVERY_S), prepend=-1.0) > 0)
        keep = np.unique(np.append(keep, len(t_s) - 1))
        for i, v in enumerate(mission.vehicles):
            feats.append({"type": "Feature",
                          "geometry": {"type": "LineString", "coordinates": _line(o, pos_ned_m[keep, i])},
                          "properties": {"kind": "track", "id": v.id, "role": v.role,
                                         "t_start_s": round(float(t_s[0]), 3), "t_end_s": round(float(t_s[-1]), 3)}})
    for ob in list(mission.obstacles) + list(mission.popup_obstacles):
        props = {"kind": "obstacle", "id": ob.id, "radius_m": ob.radius_m, "safe_radius_m": ob.safe_radius_m,
                 "influence_m": ob.influence_m}
        if ob.known_at_s > 0:
            props["known_at_s"] = ob.known_at_s
        if ob.polygon_m:                # the polygon as drawn, and the zone its safe margin keeps clear
            props["shape"] = "polygon"
            feats.append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": _ring(o, ob.polygon_m)},
                          "properties": {**props, "kind": "obstacle_body"}})
            zone = _ring(o, geometry.outline(np.array(ob.polygon_m), ob.safe_radius_m))
        else:
            zone = _circle(o, ob.center_m, ob.safe_radius_m)
        feats.append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": zone}, "properties": props})
    for k, f in enumerate(mission.fence_m):
        feats.append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": _ring(o, f)},
                      "properties": {"kind": "fence", "id": f"fence{k + 1}", "inclusion": True}})
    for mv in mission.moving_obstacles:
        ends = np.array([mv.start_m, np.asarray(mv.start_m) + moving_s * np.asarray(mv.velocity_ne_m_s)])
        feats.append({"type": "Feature",
                      "geometry": {"type": "LineString", "coordinates": _line(o, np.column_stack([ends, [0.0, 0.0]]))},
                      "properties": {"kind": "moving_obstacle", "id": mv.id, "speed_m_s": mv.speed_m_s,
                                     "heading_deg": mv.heading_deg, "safe_radius_m": mv.safe_radius_m}})
    return {"type": "FeatureCollection", "name": mission.name, "features": feats}


def write_tracks(run_dir: Path, mission: Mission) -> Path:
    """run_dir/tracks.geojson from its timeseries.csv."""
    t, phase, pos = read_tracks(run_dir, mission)
    formation = t[[p == "formation" for p in phase]] if len(t) else t
    moving_s = float(formation[-1] - formation[0]) if len(formation) else 0.0
    out = Path(run_dir) / "tracks.geojson"
    out.write_text(json.dumps(tracks_geojson(mission, t, pos, moving_s)))
    return out


def geojson_to_kml(collection: dict) -> str:
    """KML 2.2 of tracks_geojson's collection: tracks and moving obstacles as LineStrings
    (absolute altitude), obstacles as Polygons clamped to the ground."""
    def coords(points) -> str:
        return " ".join(",".join(f"{c:.8f}" if k < 2 else f"{c:.2f}" for k, c in enumerate(p)) for p in points)

    marks = []
    for f in collection.get("features", []):
        g, p = f["geometry"], f.get("properties", {})
        name = escape(str(p.get("id", "")))
        desc = escape(", ".join(f"{k}: {v}" for k, v in p.items() if k != "id"))
        if g["type"] == "LineString":
            body = (f"<LineString><altitudeMode>absolute</altitudeMode><coordinates>{coords(g['coordinates'])}"
                    f"</coordinates></LineString>")
        elif g["type"] == "Polygon":
            body = (f"<Polygon><outerBoundaryIs><LinearRing><coordinates>{coords(g['coordinates'][0])}"
                    f"</coordinates></LinearRing></outerBoundaryIs></Polygon>")
        else:
            continue
        marks.append(f"<Placemark><name>{name}</name><description>{desc}</description>{body}</Placemark>")
    title = escape(str(collection.get("name", "gcs flight")))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
            f"<name>{title}</name>" + "".join(marks) + "</Document></kml>\n")
