"""The MAVLink SITL: a PX4-like autopilot around the simulator, served over MAVLink."""
