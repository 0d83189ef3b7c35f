"""Simulated sensors: what the flight controller's IMU measures of the simulated state."""
