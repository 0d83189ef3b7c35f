"""A trial's log as arrays: what a real vehicle records, from a flight log or messages in memory.

A log is a MAVLink tlog, a PX4 ULog or an ArduPilot DataFlash log (``bridge.flightlog``, which
maps the latter two onto the messages the autopilot sends; docs/logs.md). Times are the
autopilot's own (HIGHRES_IMU ``time_usec``, ATTITUDE* and LOCAL_POSITION_NED ``time_boot_ms``),
in s since boot; a tlog's wall-clock stamps are not used, so a log recorded by any ground station
or companion gives the same arrays. Frames NED/FRD, SI units.

Signals (:data:`SIGNALS`) are sampled on the IMU's clock: HIGHRES_IMU as recorded, the attitude
and the motion-capture position and velocity linearly interpolated to it (yaw unwrapped first).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.dialect import load as load_dialect
from bridge.flightlog import open_flight_log
from sitl.rotations import euler_from_quat_many

# name → unit: the residual signals of crp gap, in column order
SIGNALS: dict[str, str] = {
    "accel x": "m/s²",
    "accel y": "m/s²",
    "accel z": "m/s²",
    "gyro x": "rad/s",
    "gyro y": "rad/s",
    "gyro z": "rad/s",
    "roll": "rad",
    "pitch": "rad",
    "yaw": "rad",
    "position x": "m",
    "position y": "m",
    "position z": "m",
    "velocity x": "m/s",
    "velocity y": "m/s",
    "velocity z": "m/s",
}
SIGNAL_NAMES = tuple(SIGNALS)


class LogError(ValueError):
    """A trial log that lacks what the diagnosis needs; says which log and what."""


@dataclass
class TrialLog:
    """One trial's messages as arrays (s, NED/FRD, SI)."""

    name: str
    imu_t: np.ndarray  # (N,) s
    accel: np.ndarray  # (N, 3) specific force, m/s², FRD
    gyro: np.ndarray  # (N, 3) rad/s, FRD
    att_t: np.ndarray  # (M,) s
    quaternion: np.ndarray  # (M, 4) estimate, body FRD → NED
    rates: np.ndarray  # (M, 3) rad/s, FRD, the estimator's
    pos_t: np.ndarray  # (K,) s
    position: np.ndarray  # (K, 3) m NED
    velocity: np.ndarray  # (K, 3) m/s NED
    status: dict = field(default_factory=dict)  # CRP_STATUS: t, phase, collision, cri, normal
    servo_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    servo: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # PWM µs, first four

    @property
    def has_status(self) -> bool:
        return len(self.status.get("t", ())) > 0

    def signals(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 15) array of :data:`SIGNALS` at times ``t`` (s); NaN outside the record."""
        out = np.full((len(t), len(SIGNALS)), np.nan)
        for i in range(3):
            out[:, i] = _interp(t, self.imu_t, self.accel[:, i])
            out[:, 3 + i] = _interp(t, self.imu_t, self.gyro[:, i])
        euler = euler_from_quat_many(self.quaternion)
        euler[:, 2] = np.unwrap(euler[:, 2])
        for i in range(3):
            out[:, 6 + i] = _interp(t, self.att_t, euler[:, i])
            out[:, 9 + i] = _interp(t, self.pos_t, self.position[:, i])
            out[:, 12 + i] = _interp(t, self.pos_t, self.velocity[:, i])
        return out


def _interp(t: np.ndarray, tp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    if len(tp) == 0:
        return np.full(len(t), np.nan)
    y = np.interp(t, tp, fp)
    y[(t < tp[0] - 1e-9) | (t > tp[-1] + 1e-9)] = np.nan
    return y


def from_messages(name: str, messages: Iterable, system: int = 1) -> TrialLog:
    """A TrialLog from parsed MAVLink messages (pymavlink objects) of autopilot ``system``.

    A message repeated with the same time stamp (lockstep re-sends) is kept once.
    """
    imu: dict[int, tuple] = {}
    att: dict[int, tuple] = {}
    quat: dict[int, tuple] = {}
    pos: dict[int, tuple] = {}
    servo: dict[int, tuple] = {}
    status: dict[int, tuple] = {}
    for m in messages:
        kind = m.get_type()
        if kind == "CRP_STATUS":
            status.setdefault(int(m.time_usec), (m.phase, m.collision, m.cri, tuple(m.wall_normal)))
            continue
        if m.get_srcSystem() != system:
            continue
        if kind == "HIGHRES_IMU":
            imu.setdefault(int(m.time_usec), (m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro))
        elif kind == "ATTITUDE_QUATERNION":
            quat.setdefault(
                int(m.time_boot_ms), (m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed)
            )
        elif kind == "ATTITUDE":
            att.setdefault(
                int(m.time_boot_ms), (m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed)
            )
        elif kind == "LOCAL_POSITION_NED":
            pos.setdefault(int(m.time_boot_ms), (m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif kind == "SERVO_OUTPUT_RAW":
            servo.setdefault(
                int(m.time_usec), (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw)
            )
    missing = [what for what, d in (("HIGHRES_IMU", imu), ("LOCAL_POSITION_NED", pos)) if not d]
    if not (att or quat):
        missing.append("ATTITUDE or ATTITUDE_QUATERNION")
    if missing:
        raise LogError(
            f"{name}: no {', no '.join(missing)} from system {system}; crp gap needs "
            "HIGHRES_IMU, an attitude and LOCAL_POSITION_NED (motion capture)"
        )
    imu_t, imu_v = _columns(imu, 1e-6)
    if quat:  # the quaternion is preferred: no Euler singularity, as the onboard pairing does
        att_t, a = _columns(quat, 1e-3)
        q, rates = a[:, 0:4], a[:, 4:7]
    else:
        from sitl.rotations import quat_from_euler

        att_t, a = _columns(att, 1e-3)
        q = np.array([quat_from_euler(*row[0:3]) for row in a])
        rates = a[:, 3:6]
    pos_t, p = _columns(pos, 1e-3)
    log = TrialLog(
        name=name,
        imu_t=imu_t,
        accel=imu_v[:, 0:3],
        gyro=imu_v[:, 3:6],
        att_t=att_t,
        quaternion=q,
        rates=rates,
        pos_t=pos_t,
        position=p[:, 0:3],
        velocity=p[:, 3:6],
    )
    if servo:
        log.servo_t, log.servo = _columns(servo, 1e-6)
    if status:
        st, sv = _columns({k: (v[0], v[1], v[2], *v[3]) for k, v in status.items()}, 1e-6)
        log.status = {
            "t": st,
            "phase": sv[:, 0].astype(int),
            "collision": sv[:, 1] > 0.5,
            "cri": sv[:, 2],
            "normal": sv[:, 3:6],
        }
    return log


def _columns(d: dict[int, tuple], scale: float) -> tuple[np.ndarray, np.ndarray]:
    keys = sorted(d)
    return np.array(keys, dtype=float) * scale, np.array([d[k] for k in keys], dtype=float)


def read_log(path: str | Path, name: str | None = None, system: int = 1) -> TrialLog:
    """A TrialLog from a tlog, ULog or DataFlash file (damage is an error, with its offset)."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such log")
    dialect = load_dialect()
    return from_messages(name or path.stem, (m for _, m in open_flight_log(path, dialect)), system)
