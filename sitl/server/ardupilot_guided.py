"""ArduCopter's GUIDED inputs, read as ArduCopter reads them (its GCS_MAVLINK_Copter handlers).

* SET_POSITION_TARGET_LOCAL_NED and SET_POSITION_TARGET_GLOBAL_INT, acted on in GUIDED only
  (elsewhere ignored without a reply, as ArduCopter). The type mask names what is *ignored*, in
  groups of three: a group with any of its bits set is ignored as a whole (position x/y/z,
  velocity, acceleration), then yaw and yaw rate; bit 9 (force) with an acceleration is refused.
  Accepted: position; velocity (+ acceleration); acceleration; position + velocity (+
  acceleration). Anything else, a frame it does not know, a velocity that is not finite or over
  1000 m/s, or a latitude/longitude out of range, is ArduCopter's "input not valid, stop": the
  vehicle brakes and holds where it is.
* LOCAL_NED frames: LOCAL_NED (position from the EKF origin, here the local origin),
  LOCAL_OFFSET_NED (from the vehicle), BODY_NED and BODY_OFFSET_NED (from the vehicle, x
  forward and y right of its heading; velocity and acceleration turned by the heading; yaw
  relative to the heading: what ArduCopter's code does, where its wiki gives BODY_NED positions
  from the origin).
  GLOBAL_INT frames: GLOBAL(_INT) (altitude AMSL), GLOBAL_RELATIVE_ALT(_INT) (above home) and
  GLOBAL_TERRAIN_ALT(_INT) (above the ground; flat here, at home's altitude), velocity NED.
* MAV_CMD_NAV_TAKEOFF (param 7 m above home) in GUIDED, LOITER or POSHOLD (ALT_HOLD when param
  3 allows horizontal drift), armed and on the ground, to a height above the present one;
  refused with MAV_RESULT_FAILED otherwise, as ArduCopter's ``do_user_takeoff``.
* MAV_CMD_DO_REPOSITION (COMMAND_INT x/y degE7, or COMMAND_LONG degrees): in GUIDED, or from
  another mode with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE in param 2 (then to GUIDED); a 0/0
  location is refused (DENIED), as ArduCopter's location sanity check.
* "Fly to here": MISSION_ITEM(_INT) with current = 2 is a GUIDED destination, current = 3 a new
  altitude only; answered with MISSION_ACK (ACCEPTED, or ERROR outside GUIDED); the mission is
  untouched.

Positions fly as a leg of the navigator at the waypoint speed (WPNAV_SPEED, WPNAV_SPEED_UP/DN,
WPNAV_ACCEL); the other targets as ``sitl.server.guided`` describes.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.rotations import yaw_from_quat
from sitl.server import telemetry
from sitl.server.commander import ACCEPTED, DENIED, FAILED
from sitl.server.guided import GuidedTarget
from sitl.server.px4 import Mode

_POS = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
        | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)  # fmt: skip
_VEL = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
        | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)  # fmt: skip
_ACC = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
        | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)  # fmt: skip
_FORCE = mavlink.POSITION_TARGET_TYPEMASK_FORCE_SET
_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
_YAW_RATE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
LOCAL_OFFSET_NED = mavlink.MAV_FRAME_LOCAL_OFFSET_NED
BODY_NED = mavlink.MAV_FRAME_BODY_NED
BODY_OFFSET_NED = mavlink.MAV_FRAME_BODY_OFFSET_NED
_LOCAL_FRAMES = (LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED)
_BODY_FRAMES = (BODY_NED, BODY_OFFSET_NED)
_AMSL = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
_RELATIVE = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_TERRAIN = (mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
REPOSITION_CHANGE_MODE = mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
MAX_VEL_ACC = 1000.0  # m/s, m/s²: ArduCopter's sanity limit of a velocity or acceleration target


def _turn(xy: np.ndarray, yaw: float) -> np.ndarray:
    """Forward/right (m or m/s) turned by the heading ``yaw`` (rad) to north/east."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * xy[0] - s * xy[1], s * xy[0] + c * xy[1]])


def _sane(v: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(v)) and np.all(np.abs(v) <= MAX_VEL_ACC))


def _alt_down(frame: int, alt: float, home_down: float) -> float | None:
    """m NED Down of a global frame's altitude (m), or None for a frame ArduPilot refuses."""
    if frame in _AMSL:
        return telemetry.HOME_ALT - alt
    if frame in _RELATIVE:
        return home_down - alt
    if frame in _TERRAIN:  # the ground is flat, at the local origin's height
        return -alt
    return None


def position_target(s, msg, in_guided: bool) -> None:
    """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT of server ``s`` (see the module docstring)."""
    if not in_guided:
        return  # ArduCopter ignores them outside GUIDED
    cmd = s.cmd
    m = int(msg.type_mask)
    pos_ign, vel_ign, acc_ign = bool(m & _POS), bool(m & _VEL), bool(m & _ACC)
    yaw_ign, rate_ign = bool(m & _YAW), bool(m & _YAW_RATE)
    here, _vel_now, q, _ = cmd.state()
    heading = yaw_from_quat(q)
    frame = int(msg.coordinate_frame)
    local = msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"

    def stop(why: str) -> None:
        s.dropped[f"GUIDED target refused ({why})"] += 1
        if not cmd.landed:
            cmd.guided_target(None)

    if m & _FORCE and not acc_ign:
        return stop("force set")
    pos = vel = acc = None
    if local:
        if frame not in _LOCAL_FRAMES:
            return stop(f"frame {frame}")
        if not pos_ign:
            pos = np.array([msg.x, msg.y, msg.z], dtype=float)
            if not np.all(np.isfinite(pos)):
                return stop("position not finite")
            if frame in _BODY_FRAMES:
                pos[:2] = _turn(pos[:2], heading)
            if frame != LOCAL_NED:
                pos = pos + here
    elif not pos_ign:
        lat, lon = int(msg.lat_int), int(msg.lon_int)
        if not (abs(lat) <= 90 * 10**7 and abs(lon) <= 180 * 10**7):
            return stop("latitude/longitude")
        down = _alt_down(frame, float(msg.alt), cmd.home[2])
        if down is None or not math.isfinite(down):
            return stop(f"frame {frame}")
        if frame in _TERRAIN and not vel_ign:
            return stop("terrain altitude with a velocity")
        pos = np.array([*telemetry.geodetic_to_ne(lat * 1e-7, lon * 1e-7), down])
    if not vel_ign:
        vel = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        if not _sane(vel):
            return stop("velocity")
        if local and frame in _BODY_FRAMES:
            vel[:2] = _turn(vel[:2], heading)
    if not acc_ign:
        acc = np.array([msg.afx, msg.afy, msg.afz], dtype=float)
        if not _sane(acc):
            return stop("acceleration")
        if local and frame in _BODY_FRAMES:
            acc[:2] = _turn(acc[:2], heading)
    if pos is not None and np.any(np.abs(pos[:2]) > 1e5):
        return stop("over 100 km away")
    yaw = None
    if not yaw_ign and math.isfinite(msg.yaw):
        yaw = float(msg.yaw) + (heading if local and frame in _BODY_FRAMES else 0.0)
    rate = float(msg.yaw_rate) if not rate_ign and math.isfinite(msg.yaw_rate) else None
    if pos is None and vel is None and acc is None:
        return stop("no position, velocity or acceleration")
    if pos is not None and vel is None and acc is not None:
        return stop("position with acceleration but no velocity")
    if cmd.landed:  # ArduCopter keeps a landed vehicle on the ground in GUIDED
        s.dropped["GUIDED target while landed"] += 1
        return
    if pos is not None and vel is None:  # a destination: the waypoint controller's leg
        cmd.reposition(pos, math.nan, math.nan)
        if yaw is not None:
            cmd.hold_yaw = yaw
        cmd.guided_yaw_rate = None if rate is None else (rate, s.sim.t)
        return
    cmd.guided_target(GuidedTarget(s.sim.t, pos, vel, acc), yaw, rate)


def takeoff(s, msg, p, mode_number: int) -> tuple[int, None]:
    """MAV_CMD_NAV_TAKEOFF as ArduCopter's ``do_user_takeoff`` (param 7 m above home)."""
    cmd = s.cmd
    guided, loiter, poshold, alt_hold = 4, 5, 16, 2
    drift_ok = math.isfinite(p[2]) and p[2] != 0  # param 3: horizontal navigation by pilot
    allowed = mode_number in (guided, loiter, poshold) or (mode_number == alt_hold and drift_ok)
    alt = p[6]
    height = cmd.home[2] - cmd.position_now[2]
    if not allowed or not cmd.armed or not cmd.landed or not math.isfinite(alt) or alt <= height:
        if not allowed:
            why = "not in a take-off mode"
        elif not cmd.armed:
            why = "disarmed"
        else:
            why = "already flying" if not cmd.landed else "altitude not above the vehicle"
        s.statustext(4, f"Takeoff refused: {why}")
        return FAILED, None
    then = Mode.HOLD if mode_number == guided else Mode.POSCTL
    if mode_number == alt_hold:
        then = Mode.ALTCTL
    return cmd.takeoff(float(alt), s.sim.t, then=then, minimum=False), None


def reposition(s, msg, p, in_guided: bool, to_guided) -> tuple[int, None]:
    """MAV_CMD_DO_REPOSITION as ArduCopter: GUIDED (or the change-mode flag), a sane location.
    ``to_guided()`` switches the personality to GUIDED (a MAV_RESULT)."""
    flags = int(p[1]) if math.isfinite(p[1]) else 0
    if not in_guided and not flags & REPOSITION_CHANGE_MODE:
        s.statustext(4, "Reposition refused: not in GUIDED (set the change-mode flag)")
        return DENIED, None
    if msg.get_type() == "COMMAND_INT":
        frame, lat, lon = int(msg.frame), int(msg.x), int(msg.y)
    else:
        frame = mavlink.MAV_FRAME_GLOBAL
        lat = round(p[4] * 1e7) if math.isfinite(p[4]) else 0
        lon = round(p[5] * 1e7) if math.isfinite(p[5]) else 0
    if (lat == 0 and lon == 0) or abs(lat) > 90 * 10**7 or abs(lon) > 180 * 10**7:
        s.statustext(4, "Reposition refused: no valid latitude/longitude")
        return DENIED, None
    cmd = s.cmd
    north, east = telemetry.geodetic_to_ne(lat * 1e-7, lon * 1e-7)
    down = _alt_down(frame, p[6], cmd.home[2]) if math.isfinite(p[6]) else cmd.position_now[2]
    if down is None:
        return DENIED, None
    if abs(north) > 1e5 or abs(east) > 1e5:
        s.statustext(4, "Reposition refused: the point is over 100 km away")
        return DENIED, None
    if not in_guided and to_guided() != ACCEPTED:
        return FAILED, None
    if cmd.landed or not cmd.armed:
        return FAILED, None
    return cmd.reposition(np.array([north, east, down]), math.nan, math.nan), None


def mission_item(s, msg, in_guided: bool) -> bool:
    """A MISSION_ITEM(_INT) with current 2 (fly to here) or 3 (new altitude): handled here
    (True), with its MISSION_ACK; any other item is the mission protocol's (False)."""
    if msg.get_type() not in ("MISSION_ITEM", "MISSION_ITEM_INT") or msg.current not in (2, 3):
        return False
    if getattr(msg, "mission_type", 0) != 0:
        return False
    cmd = s.cmd
    ok = in_guided and cmd.armed and not cmd.landed
    if ok:
        frame = int(msg.frame)
        if msg.get_type() == "MISSION_ITEM_INT":
            lat, lon = int(msg.x), int(msg.y)
        else:
            lat, lon = round(msg.x * 1e7), round(msg.y * 1e7)
        down = _alt_down(frame, float(msg.z), cmd.home[2]) if math.isfinite(msg.z) else None
        here = cmd.position_now
        if msg.current == 3 or (lat == 0 and lon == 0):  # altitude only; 0/0 means here
            target = np.array([here[0], here[1], math.nan])
        else:
            target = np.array([*telemetry.geodetic_to_ne(lat * 1e-7, lon * 1e-7), math.nan])
        ok = down is not None and abs(lat) <= 90 * 10**7 and abs(lon) <= 180 * 10**7
        if ok:
            if msg.current == 3 and cmd.nav.leg is not None:  # keep going where it was going
                target[:2] = cmd.nav.leg.end[:2]
            target[2] = down
            ok = cmd.reposition(target, math.nan, math.nan) == ACCEPTED
    if not ok:
        s.statustext(4, "Guided waypoint refused: not in GUIDED and flying")
    result = mavlink.MAV_MISSION_ACCEPTED if ok else mavlink.MAV_MISSION_ERROR
    s.send(s.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result, 0))
    return True
