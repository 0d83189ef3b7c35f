"""crp's simulator: the Chapter 2 contact-dynamics model of a bumper-protected quadrotor
(physics/, the vehicle and its walls), its sensors and PX4-like autopilot (sensors/, control/),
the MAVLink SITL server (server/), and the studies that drive it (studies/, gap/)."""
