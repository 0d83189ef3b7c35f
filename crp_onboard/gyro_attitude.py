"""The attitude at the IMU's rate: the autopilot's estimate carried forward with the gyro.

PX4 logs its attitude estimate (``vehicle_attitude``) at about 20 Hz and ArduPilot its ``ATT``
at 10 Hz, while the IMU is logged at up to 200 Hz; (5.1) needs q̂ at every IMU sample. Between
two logged estimates the attitude follows the body rates exactly (the kinematics of a rigid
body, Hamilton quaternions, body FRD → NED):

    q̇ = ½ q ⊗ [0, ω]              ω the body rates (FRD, rad/s)
    q_k = q_{k−1} ⊗ exp(½ ω_k Δt_k)   exp([0, v]) = [cos‖v‖, v̂ sin‖v‖]

with ω_k the gyro sample at t_k taken over the interval (t_{k−1}, t_k] that ends at its stamp
(PX4's ``sensor_combined`` gyro is the average over that interval; a single held sample is the
same to first order). At each logged estimate the propagation restarts from it (re-anchored):
the logged q̂ fuses the accelerometer and magnetometer and so is the better value at its own
stamp, and the step this leaves is the propagation's own error over one logged interval
(docs/logs.md measures it on the real 188–222 Hz PX4 logs: a few hundredths of a degree of
tilt), whose effect on (5.1) is g·sin(step), under 0.01 m/s², a thousandth of the detector's
0.9 g floor. A complementary blend that hides the step would only trade it for a lag behind the
better estimate.

A propagation longer than ``horizon_s`` past the last estimate is refused (None): the gyro's
bias, which the autopilot's estimator removes and the raw gyro still has, grows into the
attitude linearly with time.

Pure and numpy-only: :class:`GyroAttitude` takes one stream in time order (a replay feeds it
message by message); :func:`reconstruct` does a whole log's arrays at once (for measuring it).
"""

from __future__ import annotations

import math

import numpy as np

HORIZON_S = 0.25  # s: the longest propagation past a logged estimate (5 logged intervals at 20 Hz)


def propagate(q, omega, dt: float) -> tuple[float, float, float, float]:
    """q ⊗ exp(½ ω dt): the attitude (w, x, y, z) after turning at body rates ω (rad/s, FRD)
    for ``dt`` seconds, renormalized."""
    w, x, y, z = q
    vx, vy, vz = 0.5 * dt * omega[0], 0.5 * dt * omega[1], 0.5 * dt * omega[2]
    n = math.sqrt(vx * vx + vy * vy + vz * vz)
    c = math.cos(n)
    s = math.sin(n) / n if n > 1e-12 else 1.0  # sin(n)/n → 1
    dw, dx, dy, dz = c, s * vx, s * vy, s * vz
    rw = w * dw - x * dx - y * dy - z * dz
    rx = w * dx + x * dw + y * dz - z * dy
    ry = w * dy - x * dz + y * dw + z * dx
    rz = w * dz + x * dy - y * dx + z * dw
    m = math.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    return (rw / m, rx / m, ry / m, rz / m)


class GyroAttitude:
    """One IMU stream and one attitude stream in time order: :meth:`anchor` at each logged
    estimate, :meth:`imu` at each IMU sample (returns q̂ at its stamp, or None)."""

    def __init__(self, horizon_s: float = HORIZON_S):
        self.horizon_us = round(horizon_s * 1e6)
        self.q: tuple[float, float, float, float] | None = None
        self.t_us: int | None = None  # the stamp q is for
        self.anchor_us: int | None = None  # the stamp of the last logged estimate
        self._omega = (0.0, 0.0, 0.0)  # the last gyro sample (rad/s, FRD)

    def anchor(self, t_us: int, q) -> None:
        """A logged estimate q (w, x, y, z; normalized here) at ``t_us``. One stamped before the
        last IMU sample already used (the streams interleave) is carried to that sample with the
        gyro then in use, so the state never goes back in time."""
        w, x, y, z = (float(v) for v in q)
        n = math.sqrt(w * w + x * x + y * y + z * z)
        if not (math.isfinite(n) and n > 0.5):
            return  # not an attitude
        q = (w / n, x / n, y / n, z / n)
        t_us = int(t_us)
        self.anchor_us = t_us
        if self.t_us is not None and t_us < self.t_us:
            self.q = propagate(q, self._omega, (self.t_us - t_us) * 1e-6)
        else:
            self.q, self.t_us = q, t_us

    def imu(self, t_us: int, gyro) -> tuple[float, float, float, float] | None:
        """q̂ at this IMU sample's stamp (the gyro ``gyro``, rad/s FRD, over the interval that
        ends there), or None before the first estimate or beyond the horizon."""
        t_us = int(t_us)
        omega = (float(gyro[0]), float(gyro[1]), float(gyro[2]))
        if self.q is None:
            return None
        if t_us > self.t_us:
            self.q = propagate(self.q, omega, (t_us - self.t_us) * 1e-6)
            self.t_us = t_us
        self._omega = omega
        if t_us - self.anchor_us > self.horizon_us:
            return None
        return self.q


def reconstruct(att_t_us, att_q, imu_t_us, gyro, query_t_us=None,
                horizon_s: float = HORIZON_S) -> np.ndarray:  # fmt: skip
    """(N, 4) q̂ at each ``query_t_us`` (default: the IMU stamps) from the estimates
    (``att_t_us``, ``att_q``) at or before it, carried with the gyro; NaN rows where none is
    within the horizon. A query between two IMU stamps is carried from the earlier with the
    later sample's gyro (the one whose interval holds it)."""
    att_t = np.asarray(att_t_us, dtype=np.int64)
    imu_t = np.asarray(imu_t_us, dtype=np.int64)
    gyro = np.asarray(gyro, dtype=float)
    att_q = np.asarray(att_q, dtype=float)
    query = imu_t if query_t_us is None else np.asarray(query_t_us, dtype=np.int64)
    out = np.full((len(query), 4), np.nan)
    # every event in time order: estimates before IMU samples of the same stamp
    events = sorted([(int(t), 0, i) for i, t in enumerate(att_t)]
                    + [(int(t), 1, i) for i, t in enumerate(imu_t)])  # fmt: skip
    order = np.argsort(query, kind="stable")
    qi = 0
    g = GyroAttitude(horizon_s)
    horizon_us = round(horizon_s * 1e6)

    def answer(until: int, omega) -> None:
        """Queries up to ``until`` (exclusive) from the state, carried with ``omega``."""
        nonlocal qi
        while qi < len(order) and query[order[qi]] < until:
            k = order[qi]
            t = int(query[k])
            if g.q is not None and t >= g.t_us and t - g.anchor_us <= horizon_us:
                out[k] = propagate(g.q, omega, (t - g.t_us) * 1e-6)
            qi += 1

    for t, kind, i in events:
        if kind == 0:
            answer(t, g._omega)
            g.anchor(t, att_q[i])
        else:
            answer(t, gyro[i])
            g.imu(t, gyro[i])
    answer(np.iinfo(np.int64).max, g._omega)
    return out


def angle_between(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between rows of two (N, 4) quaternion arrays (sign-insensitive)."""
    a, b = np.asarray(q1, dtype=float), np.asarray(q2, dtype=float)
    # q1⁻¹ ⊗ q2: its scalar part and the norm of its vector part (atan2 keeps the precision
    # that arccos of a dot product near 1 loses)
    w = np.sum(a * b, axis=1)
    v = np.column_stack([
        a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] - a[:, 2] * b[:, 3] + a[:, 3] * b[:, 2],
        a[:, 0] * b[:, 2] + a[:, 1] * b[:, 3] - a[:, 2] * b[:, 0] - a[:, 3] * b[:, 1],
        a[:, 0] * b[:, 3] - a[:, 1] * b[:, 2] + a[:, 2] * b[:, 1] - a[:, 3] * b[:, 0],
    ])  # fmt: skip
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))


def tilt_between(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle (rad) between the body z axes in NED of two (N, 4) attitude arrays: the part of
    an attitude error that rotates gravity in (5.1) (a yaw error does not)."""

    def body_z(q):
        w, x, y, z = np.asarray(q).T
        return np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])

    a, b = body_z(q1), body_z(q2)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1))
