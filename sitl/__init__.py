"""crp's simulator: the Chapter 2 contact-dynamics model of a bumper-protected quadrotor,
its autopilot, scenarios, sweeps and (later) the MAVLink SITL server."""
