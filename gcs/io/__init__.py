"""Interchange with other tools: geodetic conversion and map files, QGroundControl plans,
KML and GeoJSON drawings."""
