"""The companion's MAVLink protocol handling, without I/O: :class:`OnboardCore` takes parsed
messages and returns the messages to send (``bridge.onboard`` runs it on a live link,
``bridge.replay`` on a log).

Whom it serves (``crp_onboard.vehicle_state``): the autopilot of ``--target-system`` (default:
the companion's own ``--system-id``) and ``--target-component`` (default: 1,
MAV_COMP_ID_AUTOPILOT1), never whoever speaks first. Everything from any other system or
component is counted and dropped;
commands and setpoints go to that autopilot only (and ``bridge.onboard.run_live`` answers only
its address).
The autopilot's HEARTBEAT says how to take and hand back control:

* PX4: MAV_CMD_DO_SET_MODE to Offboard at detection, to Hold (or Position) at the end;
* ArduPilot (ArduCopter): to GUIDED_NOGPS, which flies SET_ATTITUDE_TARGET, and back to the mode
  it was flying in (or LOITER / ALT_HOLD, ``[vehicle]`` of params/pipeline.toml); only once
  GUID_OPTIONS has bit 3 set (thrust read as thrust, not as a climb rate);
* any other autopilot: monitor only (detection, CRI, status; no command, no setpoint), said at
  start-up on the console and in STATUSTEXT.

Detection is armed only while the vehicle is armed and in the air (HEARTBEAT, EXTENDED_SYS_STATE,
SYS_STATUS), in a flight mode it takes over (announced at start-up), and the IMU and attitude
streams are fast enough and have run long enough (``crp_onboard.stream_health``); each change
is said at once (console and STATUSTEXT), the same text at most once per 10 s; a stream that is
missing, from another source or too slow is said and asked for again (``core``). A recovery
under way is aborted if the vehicle reports landed or disarmed.

What it reads: HIGHRES_IMU, ATTITUDE_QUATERNION (preferred) or ATTITUDE, paired by time stamp
(``crp_onboard.pairing``); HEARTBEAT, EXTENDED_SYS_STATE, SYS_STATUS; PARAM_VALUE of the hover
thrust (PX4 MPC_THR_HOVER, ArduCopter MOT_THST_HOVER) and ArduCopter's GUID_OPTIONS. What it
sends, per IMU sample: CRP_STATUS (crp dialect; what the SITL's lockstep waits for) and, unless
switched off, NAMED_VALUE_FLOAT mirrors ``crp_flag``, ``crp_cri``, ``crp_phase`` for ground
stations without the dialect (at 10 Hz, and at once when the flag or the phase changes); at
each event a STATUSTEXT; SET_ATTITUDE_TARGET (on PX4 the benign stream while idle, recovery
setpoints while recovering); COMMAND_LONG MAV_CMD_DO_SET_MODE at detection and at completion;
at start-up MAV_CMD_SET_MESSAGE_INTERVAL for the three input streams at 200 Hz and
EXTENDED_SYS_STATE at 5 Hz, and PARAM_REQUEST_READs; its own HEARTBEAT as
MAV_TYPE_ONBOARD_CONTROLLER.
"""

from bridge.companion.core import OnboardCore, OnboardOptions, Timeline

__all__ = ["OnboardCore", "OnboardOptions", "Timeline"]
