"""The 200 Hz inputs: HIGHRES_IMU and the attitude estimate, paired into pipeline samples.

Frames are the autopilot's (the core drops every other source before this), in MAVLink's units:
HIGHRES_IMU in m/s² and rad/s, FRD body axes, ``time_usec`` in µs; ATTITUDE_QUATERNION and
ATTITUDE (FRD body to NED) with ``time_boot_ms`` in ms. ``crp_onboard.pairing`` pairs them by
time stamp. What cannot be used is counted by reason in ``StreamHealth.dropped``.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from crp_onboard.messages import Sample
from crp_onboard.pairing import Pairer
from crp_onboard.stream_health import (
    BEFORE_ATTITUDE,
    NON_FINITE,
    REPEATED,
    STALE_ATTITUDE,
    StreamHealth,
)

_isfinite = math.isfinite


class SampleIntake:
    """HIGHRES_IMU and attitude messages in, complete samples out (with their drops counted)."""

    def __init__(self, stream: StreamHealth, max_attitude_age_s: float, wanted_ids: set[int]):
        self.stream = stream
        self.max_age_us = round(max_attitude_age_s * 1e6)
        self.wanted_ids = wanted_ids  # the link's decode set: ATTITUDE leaves it once unused
        self.last_imu_usec = -1
        self.reset()

    def reset(self) -> None:
        """Start pairing afresh (another autopilot turned out to be the one served)."""
        self.pairer = Pairer(max_age_us=self.max_age_us)
        self._counts = (0, 0)  # pairer.unpaired, pairer.stale already counted

    def imu(self, msg) -> list[Sample] | None:
        """A HIGHRES_IMU → the samples now complete; None for a repeat of an older one (the
        SITL's lockstep re-sends an unanswered sample: answer it, never process it again)."""
        accel = (msg.xacc, msg.yacc, msg.zacc)
        gyro = (msg.xgyro, msg.ygyro, msg.zgyro)
        if not all(map(_isfinite, accel + gyro)):
            self.stream.dropped[NON_FINITE] += 1
            return []
        t = int(msg.time_usec)
        if t <= self.last_imu_usec:  # a repeat, or a time stamp that went backwards
            self.stream.dropped[REPEATED] += 1
            return None
        self.last_imu_usec = t
        self.stream.imu(t)
        return self._counted(self.pairer.imu(t, accel, gyro))

    def attitude_quaternion(self, msg) -> list[Sample]:
        self.wanted_ids.discard(mavlink.MAVLINK_MSG_ID_ATTITUDE)  # preferred from now on
        t_ms = int(msg.time_boot_ms)
        self.stream.attitude(t_ms * 1000)
        return self._counted(self.pairer.attitude_quaternion(t_ms, (msg.q1, msg.q2, msg.q3,
                                                                    msg.q4)))  # fmt: skip

    def attitude(self, msg) -> list[Sample]:
        """ATTITUDE, used only until an ATTITUDE_QUATERNION has been seen."""
        if self.pairer.quaternion_seen:
            return []
        t_ms = int(msg.time_boot_ms)
        self.stream.attitude(t_ms * 1000)
        return self._counted(self.pairer.attitude_euler(t_ms, msg.roll, msg.pitch, msg.yaw))

    def _counted(self, samples: list[Sample]) -> list[Sample]:
        unpaired, stale = self.pairer.unpaired, self.pairer.stale
        before, old = self._counts
        if unpaired != before:
            self.stream.dropped[BEFORE_ATTITUDE] += unpaired - before
        if stale != old:
            self.stream.dropped[STALE_ATTITUDE] += stale - old
        self._counts = (unpaired, stale)
        return samples
