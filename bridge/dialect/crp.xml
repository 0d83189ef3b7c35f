<?xml version="1.0"?>
<!-- crp's MAVLink dialect: common.xml plus the messages of the Collision Recovery Pipeline.
     Message ids 52500-52599 are used: outside the ranges of the dialects in mavlink/mavlink's
     all.xml (common 300-10000, uAvionix 10001-10999, ardupilotmega 11000-11999,
     icarous 42000-42999, storm32 60000-60049). -->
<mavlink>
  <include>common.xml</include>
  <enums>
    <enum name="CRP_PHASE">
      <description>Phase of the Collision Recovery Pipeline (thesis Chapter 5).</description>
      <entry value="0" name="CRP_PHASE_IDLE"><description>No collision flagged.</description></entry>
      <entry value="1" name="CRP_PHASE_IDENTIFIED"><description>Collision detected, wall normal estimated (5.2).</description></entry>
      <entry value="2" name="CRP_PHASE_CHARACTERIZED"><description>CRI computed (5.3).</description></entry>
      <entry value="3" name="CRP_PHASE_REORIENT_THRUST"><description>Re-orientation stage 1: thrust along a_ref - g (5.4).</description></entry>
      <entry value="4" name="CRP_PHASE_REORIENT_UPRIGHT"><description>Re-orientation stage 2: upright (5.4).</description></entry>
      <entry value="5" name="CRP_PHASE_RECOVERED"><description>Recovery complete (upright, the thesis's completion instant); the hand-back follows.</description></entry>
      <entry value="6" name="CRP_PHASE_ABORTED"><description>Recovery stopped (stale input or timeout).</description></entry>
      <entry value="7" name="CRP_PHASE_HANDBACK"><description>Hand-back: flying to the hold point off the wall (position setpoint), or off it by the IMU alone.</description></entry>
      <entry value="8" name="CRP_PHASE_HELD"><description>Handed back: the autopilot flies the post-collision policy's mode (hold, land, RTL or resume).</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="52500" name="CRP_STATUS">
      <description>Per-sample status of the companion computer's Collision Recovery Pipeline, sent once for every HIGHRES_IMU sample it has processed. In lockstep the SITL advances only when the status of the current sample has arrived.</description>
      <field type="uint64_t" name="time_usec" units="us">time_usec of the HIGHRES_IMU sample this status answers (autopilot time since boot).</field>
      <field type="float" name="cri">Collision Response Intensity in [-1, 1]; NaN until characterized.</field>
      <field type="float[3]" name="wall_normal">Wall normal estimate e_N, NED (unit vector); NaN until detected.</field>
      <field type="uint8_t" name="collision">1 while the collision detection flag (5.2) is set, else 0.</field>
      <field type="uint8_t" name="phase" enum="CRP_PHASE">Pipeline phase.</field>
    </message>
    <message id="52501" name="CRP_COLLISION">
      <description>A collision, reported once when its recovery ends: when and where it happened, the wall, how hard, and where the vehicle is handed back. Forwarded to the ground station by the autopilot (it is a broadcast).</description>
      <field type="uint64_t" name="time_usec" units="us">Detection time t_D (autopilot time since boot).</field>
      <field type="float[3]" name="position" units="m">Position estimate at t_D, NED from the autopilot's local origin (LOCAL_POSITION_NED); NaN when it had none valid.</field>
      <field type="float[3]" name="wall_normal">Wall normal e_N, NED unit vector pointing away from the wall.</field>
      <field type="float" name="cri">Collision Response Intensity in [-1, 1]; NaN if not characterized.</field>
      <field type="float[3]" name="hold" units="m">The hand-back's hold point, NED; NaN when handed back without one (IMU-only, or aborted).</field>
      <field type="uint8_t" name="outcome" enum="CRP_PHASE">How the recovery ended: CRP_PHASE_RECOVERED or CRP_PHASE_ABORTED.</field>
    </message>
  </messages>
</mavlink>
