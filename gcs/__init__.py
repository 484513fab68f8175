"""Leader-follower formation ground station (Hu et al. 2021) for PX4 over MAVLink."""

__version__ = "0.1.0"
