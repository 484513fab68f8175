"""The flight runtime: the sequence over MAVLink, the control tick, the links, the clock,
the re-plan worker, the recorder, the supervisor and the bundled stub's process."""
