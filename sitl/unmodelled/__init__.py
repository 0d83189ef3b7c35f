"""Effects the thesis's model leaves out (§4.1.4, §4.1.5, §6.2), as ``sitl.effects`` plug-ins.

Grouped by subsystem: ``propulsion`` (contact thrust loss, wall effect, actuator latency),
``aerodynamics`` (rotor drag and blade flapping, airframe drag), ``contact`` (transverse bumper
compliance) and ``sensing`` (IMU misalignment and latency, attitude-estimate lag and heading
error). Spiri's rotor shut-off is ``sitl.effects.RotorShutoffOnContact``; parameter mismatches
(contact k, n, e, μ_C, motor time constant, IMU position) are changes of the vehicle, not
effects. ``sitl.gap.candidates`` gives each a bounded parameter range for ``crp gap``.
"""
