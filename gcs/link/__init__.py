"""The ground station's MAVLink edge: URLs, transports, one link per vehicle, the tlog."""
