"""Offboard setpoints in: SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED, checked and
handed to the commander as ``OffboardSetpoint`` (attitude q FRD → NED, body rates rad/s FRD,
normalized thrust; position m and velocity m/s NED, yaw rad). A setpoint that is not finite,
out of range or in a frame the SITL does not fly is dropped and counted by reason; it never
reaches the controllers.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.rotations import yaw_from_quat
from sitl.server.commander import Commander, OffboardSetpoint

_ATT_IGNORE_RATES = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
                     mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                     mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)  # fmt: skip
_ATT_IGNORE_Q = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
_ATT_IGNORE_THRUST = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_POS_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE,
               mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)  # fmt: skip
_VEL_IGNORE = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE,
               mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE,
               mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)  # fmt: skip
_YAW_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
_YAW_RATE_IGNORE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


class SetpointInput:
    def __init__(self, cmd: Commander, now: Callable[[], float], dropped: Counter):
        self.cmd = cmd
        self.now = now  # simulated time, s
        self.dropped = dropped

    def attitude_target(self, msg) -> None:
        m = msg.type_mask
        q = np.array(msg.q, dtype=float)
        rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate])
        use_q, use_thrust = not m & _ATT_IGNORE_Q, not m & _ATT_IGNORE_THRUST
        use_rates = [not m & bit for bit in _ATT_IGNORE_RATES]
        if use_q and not (np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-2):
            self.dropped["invalid setpoint (quaternion)"] += 1
            return
        if any(u and not math.isfinite(r) for u, r in zip(use_rates, rates, strict=True)):
            self.dropped["invalid setpoint (rates)"] += 1
            return
        if use_thrust and not (math.isfinite(msg.thrust) and 0.0 <= msg.thrust <= 1.0):
            self.dropped["invalid setpoint (thrust)"] += 1
            return
        self.cmd.setpoint(
            OffboardSetpoint(
                kind="attitude",
                t=self.now(),
                q=q / np.linalg.norm(q) if use_q else None,
                rates=np.where(use_rates, rates, 0.0) if any(use_rates) else None,
                thrust=float(msg.thrust) if use_thrust else None,
            )
        )

    def position_target(self, msg) -> None:
        frame, m = msg.coordinate_frame, msg.type_mask
        pos = np.array([msg.x, msg.y, msg.z], dtype=float)
        vel = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        pos[[bool(m & b) for b in _POS_IGNORE]] = np.nan
        vel[[bool(m & b) for b in _VEL_IGNORE]] = np.nan
        if frame == mavlink.MAV_FRAME_BODY_NED and np.all(np.isnan(pos)):
            # MAVSDK's set_velocity_body: forward-right-down turned by the heading only, as PX4
            # reads it
            yaw = yaw_from_quat(self.cmd.state()[2])
            c, s_ = math.cos(yaw), math.sin(yaw)
            vel = np.array([c * vel[0] - s_ * vel[1], s_ * vel[0] + c * vel[1], vel[2]])
        elif frame != mavlink.MAV_FRAME_LOCAL_NED:
            self.dropped["setpoint frame not LOCAL_NED (or BODY_NED velocity)"] += 1
            return
        used = np.concatenate([pos[~np.isnan(pos)], vel[~np.isnan(vel)]])
        if not np.all(np.isfinite(used)) or np.abs(used).max(initial=0.0) > 1e4:
            self.dropped["invalid setpoint (position/velocity)"] += 1
            return
        yaw = None if m & _YAW_IGNORE or not math.isfinite(msg.yaw) else float(msg.yaw)
        yaw_rate = (None if m & _YAW_RATE_IGNORE or not math.isfinite(msg.yaw_rate)
                    else float(msg.yaw_rate))  # fmt: skip
        self.cmd.setpoint(OffboardSetpoint(kind="position", t=self.now(), position=pos,
                                           velocity=vel, yaw=yaw, yaw_rate=yaw_rate))  # fmt: skip
