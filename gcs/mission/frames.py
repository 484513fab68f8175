"""The mission's NED frame and latitude/longitude, about its geodetic origin: pymap3d's
ellipsoidal NED, the one conversion the mission's `_deg` keys, the run folder's map files
and the importers use (the links convert their fixes with it too, gcs.link.state)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pymap3d

if TYPE_CHECKING:
    from gcs.mission import GeodeticOrigin


def ned_to_geodetic(origin: GeodeticOrigin, ned_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat_deg, lon_deg, alt_m) of NED points (..., 3) about origin (gcs.mission.GeodeticOrigin)."""
    ned_m = np.asarray(ned_m, float)
    lat, lon, alt = pymap3d.ned2geodetic(ned_m[..., 0], ned_m[..., 1], ned_m[..., 2], origin.lat_deg,
                                         origin.lon_deg, origin.alt_m)
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def geodetic_to_ned(origin: GeodeticOrigin, latlon_deg: np.ndarray) -> np.ndarray:
    """(..., 2) NED (north, east) metres of [latitude, longitude] points (..., 2) at the
    origin's altitude: a zone drawn on a map, in the mission's frame."""
    p = np.asarray(latlon_deg, float)
    n, e, _ = pymap3d.geodetic2ned(p[..., 0], p[..., 1], origin.alt_m, origin.lat_deg, origin.lon_deg, origin.alt_m)
    return np.stack([np.asarray(n), np.asarray(e)], axis=-1)
