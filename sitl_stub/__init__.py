"""A MAVLink vehicle stub that behaves like PX4 on the wire: pure physics plus a MAVLink face."""
