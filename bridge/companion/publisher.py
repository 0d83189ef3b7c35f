"""What the companion publishes each sample: its HEARTBEAT, CRP_STATUS, the NAMED_VALUE_FLOAT
mirrors and SET_ATTITUDE_TARGET, as MAVLink messages addressed to the autopilot.

* HEARTBEAT as MAV_TYPE_ONBOARD_CONTROLLER once a second of the autopilot's IMU time;
* CRP_STATUS (crp dialect) every sample: what the SITL's lockstep waits for;
* NAMED_VALUE_FLOAT ``crp_flag``, ``crp_phase``, ``crp_cri`` for ground stations without the
  dialect, each at 10 Hz, and a round at once when the flag or the phase changes (at 200 Hz the
  three would take 16 kB/s of the link, more than CRP_STATUS and the setpoints). A round sends
  one mirror a sample, in that order, each with the value of the sample it goes with: the three
  together would make one sample in twenty three messages heavier, and the change of flag or
  phase comes with a detection or a phase change, the heaviest samples already;
* SET_ATTITUDE_TARGET: the attitude quaternion (FRD → NED, as MAVLink's ``q``) and normalized
  thrust, or body rates (rad/s, FRD) when the setpoint has no attitude;
* SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED): the hand-back's reference to the hold
  point (position, velocity and yaw: PX4's Offboard), or the hold point and yaw alone
  (ArduCopter's GUIDED, whose waypoint controller approaches it);
* a collision's report: CRP_COLLISION (crp dialect) and a STATUSTEXT saying the same.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from crp_onboard.messages import AttitudeSetpoint, CollisionReport, PositionSetpoint, Status

HEARTBEAT_INTERVAL_US = 1_000_000
MIRROR_INTERVAL_US = 100_000
# SET_ATTITUDE_TARGET type_mask: ignore body roll, pitch, yaw rates (the attitude is used)
IGNORE_RATES = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)  # fmt: skip
IGNORE_ATTITUDE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
# SET_POSITION_TARGET_LOCAL_NED type_mask: position and yaw only
POSITION_AND_YAW = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
                    | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
                    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
                    | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)  # fmt: skip
# and position, velocity (feed-forward) and yaw
POSITION_VELOCITY_YAW = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                         | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                         | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                         | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)  # fmt: skip
_LEVEL = (1.0, 0.0, 0.0, 0.0)
_NO_RATES = (0.0, 0.0, 0.0)


class Publisher:
    """Encodes the per-sample outputs; ``named_value_float`` switches the mirrors."""

    def __init__(self, mav, named_value_float: bool = True):
        self.mav = mav
        self.named_value_float = named_value_float
        self._next_heartbeat_usec = 0
        self._mirrored: tuple | None = None  # (time µs, flag, phase) of the last round started
        self._round: list[bytes] = []  # the mirrors of the round under way still to send
        self.last_status = None  # the CRP_STATUS of the newest sample, to answer repeats

    def heartbeat(self, t_usec: int) -> list:
        """The companion's HEARTBEAT when a second of IMU time has passed since the last."""
        if t_usec < self._next_heartbeat_usec:
            return []
        self._next_heartbeat_usec = t_usec - t_usec % HEARTBEAT_INTERVAL_US + HEARTBEAT_INTERVAL_US
        return [self.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                          mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                          mavlink.MAV_STATE_ACTIVE)]  # fmt: skip

    def status(self, st: Status) -> list:
        """CRP_STATUS, and the mirrors when due."""
        t = st.time_usec
        self.last_status = self.mav.crp_status_encode(
            t, float(st.cri), st.wall_normal.tolist(), int(st.collision), int(st.phase)
        )
        out = [self.last_status]
        if self.named_value_float:
            last = self._mirrored
            if (last is None or t - last[0] >= MIRROR_INTERVAL_US
                    or (st.collision, st.phase) != last[1:]):  # fmt: skip
                self._mirrored = (t, st.collision, st.phase)
                self._round = [b"crp_cri", b"crp_phase", b"crp_flag"]  # popped from the end
            if self._round:
                name = self._round.pop()
                value = st.collision if name == b"crp_flag" else (
                    st.phase if name == b"crp_phase" else st.cri)  # fmt: skip
                out.append(self.mav.named_value_float_encode((t // 1000) & 0xFFFFFFFF, name,
                                                              float(value)))  # fmt: skip
        return out

    def setpoint(self, sp: AttitudeSetpoint, t_usec: int, target: tuple[int, int]):
        """SET_ATTITUDE_TARGET for the autopilot ``target`` (system, component)."""
        q = sp.q if sp.q is not None else _LEVEL
        rates = sp.body_rates if sp.body_rates is not None else _NO_RATES
        mask = IGNORE_RATES if sp.q is not None else IGNORE_ATTITUDE
        return self.mav.set_attitude_target_encode(
            (t_usec // 1000) & 0xFFFFFFFF, target[0], target[1], mask,
            q.tolist() if isinstance(q, np.ndarray) else [float(c) for c in q],
            *(rates.tolist() if isinstance(rates, np.ndarray) else map(float, rates)),
            float(sp.thrust))  # fmt: skip

    def position_target(self, sp: PositionSetpoint, t_usec: int, target: tuple[int, int],
                        reference: bool = True):  # fmt: skip
        """SET_POSITION_TARGET_LOCAL_NED for ``target``: the reference (position m NED, velocity
        m/s NED and yaw rad), or with ``reference`` False the hold point and yaw alone."""
        t_ms = (t_usec // 1000) & 0xFFFFFFFF
        if reference:
            mask, pos, vel = POSITION_VELOCITY_YAW, sp.position, sp.velocity
        else:
            mask, pos, vel = POSITION_AND_YAW, sp.hold, (0.0, 0.0, 0.0)
        return self.mav.set_position_target_local_ned_encode(
            t_ms, target[0], target[1], mavlink.MAV_FRAME_LOCAL_NED, mask,
            *(float(c) for c in pos), *(float(c) for c in vel), 0.0, 0.0, 0.0, float(sp.yaw),
            0.0)  # fmt: skip

    def collision(self, r: CollisionReport):
        """CRP_COLLISION: the collision's report."""
        return self.mav.crp_collision_encode(
            r.detect_usec,
            [float(c) for c in r.position],
            [float(c) for c in r.wall_normal],
            float(r.cri),
            [float(c) for c in r.hold],
            int(r.outcome),
        )


def report_text(r: CollisionReport) -> str:
    """The report as a STATUSTEXT (chunked if long): time, position, wall normal, CRI, hold."""
    p, e, h = r.position, r.wall_normal, r.hold
    where = (f"N {p[0]:+.2f} E {p[1]:+.2f} D {p[2]:+.2f} m" if np.all(np.isfinite(p))
             else "no position estimate")  # fmt: skip
    held = (f"hold N {h[0]:+.2f} E {h[1]:+.2f} D {h[2]:+.2f}" if np.all(np.isfinite(h))
            else "no hold point")  # fmt: skip
    how = "recovered" if r.outcome == 5 else "aborted"
    return (
        f"CRP: collision at {r.detect_usec * 1e-6:.3f} s, {where}, wall e_N "
        f"{e[0]:+.2f} {e[1]:+.2f}, CRI {r.cri:+.2f}, {how}, {held}, then {r.policy}"
    )
