"""What the ground station (gcs) and the PX4-like stub (sitl_stub) share, so that neither
imports the other: PX4's mode layout and parameter values (px4), MAVLink datagram parsing
(frames), MAVLink 2 signing (signing) and the vehicle model both fly (physics: the stub
steps it in real time, gcs.sim in process)."""
