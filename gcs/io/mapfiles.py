"""KML and GeoJSON drawings read as a gcs.io.drawn.Drawn (docs/zones.md).

What each shape means, since neither format says:
- a polygon is an exclusion zone (a building, a no-fly area), unless its name, or its
  GeoJSON "kind" or "inclusion" property, says fence, inclusion or keep-in: then it is
  part of the fence. A polygon's holes: a fence's hole is an exclusion zone, an exclusion
  zone's hole is left in it (flying into a courtyard is not taken);
- a line (KML LineString, GeoJSON LineString) is the route: its first vertex the start,
  its last the end, the rest waypoints; one route per drawing;
- a point is not taken (a line says the route's order), nor is anything else, each with
  one line in Drawn.skipped.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from typing import Any

from gcs.errors import MissionError
from gcs.io.drawn import Drawn, Zone
from gcs.mission._schema import number

FENCE_WORDS = re.compile(r"\b(fence|inclusion|keep[- ]?in|geofence)\b", re.IGNORECASE)
MAX_KML_BYTES = 20_000_000


def _tag(e: ET.Element) -> str:
    return e.tag.rsplit("}", 1)[-1]


def _coords(text: str | None, where: str) -> list[tuple[float, float]]:
    """KML coordinates "lon,lat[,alt] ..." as (lat, lon)."""
    out = []
    for k, tup in enumerate((text or "").split()):
        parts = tup.split(",")
        if len(parts) < 2:
            raise MissionError(f"{where}: coordinate {k} {tup!r} is not lon,lat[,alt]")
        try:
            lon, lat = float(parts[0]), float(parts[1])
        except ValueError:
            raise MissionError(f"{where}: coordinate {k} {tup!r} is not lon,lat[,alt]") from None
        out.append((number(lat, f"{where}[{k}] latitude", lo=-90, hi=90),
                    number(lon, f"{where}[{k}] longitude", lo=-180, hi=180)))
    return out


def read_kml(text: str | bytes, source: str = "a KML file") -> Drawn:
    """The zones and the route of a KML document (module docstring)."""
    if len(text) > MAX_KML_BYTES:
        raise MissionError(f"{source}: larger than {MAX_KML_BYTES // 1_000_000} MB")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise MissionError(f"not KML: {e}") from None
    if _tag(root) != "kml":
        raise MissionError(f"not KML: the document's root is <{_tag(root)}>, not <kml>")
    drawn = Drawn(source)
    marks = [e for e in root.iter() if _tag(e) == "Placemark"]
    for k, mark in enumerate(marks):
        name = next((c.text or "" for c in mark if _tag(c) == "name"), "")
        where = f"Placemark {k} ({name or 'unnamed'})"
        fence = bool(FENCE_WORDS.search(name))
        shapes = [e for e in mark.iter() if _tag(e) in ("Polygon", "LineString", "Point", "LinearRing", "Model",
                                                          "Track")]
        if not shapes:
            drawn.skipped.append(f"{where}: no geometry, not taken")
        for shape in shapes:
            tag = _tag(shape)
            if tag == "Polygon":
                _polygon_kml(shape, where, fence, drawn)
            elif tag == "LineString":
                coords = next((c.text for c in shape.iter() if _tag(c) == "coordinates"), None)
                _route(_coords(coords, f"{where} LineString"), where, drawn)
            elif tag == "Point":
                drawn.skipped.append(f"{where}: a point, not taken (the route is a line)")
            elif tag in ("Model", "Track"):
                drawn.skipped.append(f"{where}: a {tag}, not taken")
    if not marks:
        raise MissionError(f"{source}: no Placemark (nothing drawn)")
    return drawn


def _polygon_kml(shape: ET.Element, where: str, fence: bool, drawn: Drawn) -> None:
    rings = []
    for b in shape:
        if _tag(b) in ("outerBoundaryIs", "innerBoundaryIs"):
            coords = next((c.text for c in b.iter() if _tag(c) == "coordinates"), None)
            rings.append((_tag(b) == "outerBoundaryIs", _coords(coords, f"{where} {_tag(b)}")))
    outer = [r for is_outer, r in rings if is_outer]
    if not outer:
        raise MissionError(f"{where}: a Polygon with no outerBoundaryIs")
    _zone(outer[0], [r for is_outer, r in rings if not is_outer], where, fence, drawn)


def _zone(outer: list, holes: list, where: str, fence: bool, drawn: Drawn) -> None:
    if fence:
        drawn.fence.append(Zone(where, polygon=outer))
        for j, h in enumerate(holes):
            drawn.exclusions.append(Zone(f"{where} hole {j}", polygon=h))
        return
    drawn.exclusions.append(Zone(where, polygon=outer))
    for j, _ in enumerate(holes):
        drawn.skipped.append(f"{where}: hole {j} is kept out of (an exclusion zone is taken whole)")


def _route(points: list, where: str, drawn: Drawn) -> None:
    if drawn.start is not None or drawn.waypoints:
        drawn.skipped.append(f"{where}: a second line, not taken (the first line is the route)")
        return
    if len(points) < 2:
        raise MissionError(f"{where}: a line of {len(points)} point; a route needs two")
    drawn.start, drawn.end = points[0], points[-1]
    drawn.waypoints = [(f"{where} vertex {j + 1}", p) for j, p in enumerate(points[1:-1])]


def read_geojson(doc: Any, source: str = "a GeoJSON file") -> Drawn:
    """The zones and the route of a GeoJSON document (RFC 7946: [longitude, latitude])."""
    if not isinstance(doc, dict) or doc.get("type") not in ("FeatureCollection", "Feature"):
        raise MissionError("type: not a GeoJSON FeatureCollection or Feature")
    feats = doc.get("features") if doc["type"] == "FeatureCollection" else [doc]
    if not isinstance(feats, list) or not feats:
        raise MissionError("features: no features (nothing drawn)")
    drawn = Drawn(source)
    for k, f in enumerate(feats):
        props = (f.get("properties") if isinstance(f, dict) else None) or {}
        name = str(props.get("name") or props.get("id") or "")
        where = f"features[{k}]" + (f" ({name})" if name else "")
        geom = f.get("geometry") if isinstance(f, dict) else None
        if not isinstance(geom, dict):
            drawn.skipped.append(f"{where}: no geometry, not taken")
            continue
        kind = str(props.get("kind", ""))
        fence = props.get("inclusion") is True or kind in ("fence", "geofence") or bool(FENCE_WORDS.search(name))
        gtype, coords = geom.get("type"), geom.get("coordinates")
        if gtype in ("Polygon", "MultiPolygon"):
            for j, poly in enumerate([coords] if gtype == "Polygon" else (coords or [])):
                rings = [_lonlat(r, f"{where}.geometry ring {i}") for i, r in enumerate(poly or [])]
                if not rings:
                    raise MissionError(f"{where}.geometry: a polygon with no ring")
                _zone(rings[0], rings[1:], where if gtype == "Polygon" else f"{where} polygon {j}", fence, drawn)
        elif gtype == "LineString":
            _route(_lonlat(coords, f"{where}.geometry"), where, drawn)
        else:
            drawn.skipped.append(f"{where}: a {gtype}, not taken (zones are polygons, the route is a line)")
    return drawn


def _lonlat(ring: Any, where: str) -> list[tuple[float, float]]:
    if not isinstance(ring, list):
        raise MissionError(f"{where}: expected a list of [longitude, latitude] positions")
    out = []
    for k, p in enumerate(ring):
        if not isinstance(p, list) or len(p) < 2:
            raise MissionError(f"{where}[{k}]: expected [longitude, latitude], got {p!r}")
        out.append((number(p[1], f"{where}[{k}] latitude", lo=-90, hi=90),
                    number(p[0], f"{where}[{k}] longitude", lo=-180, hi=180)))
    return out
