"""The attitude at the IMU's rate (crp_onboard.gyro_attitude): the kinematics against exact
rotations, the re-anchoring and horizon, and the reconstruction's error against the logged
attitude of the real ≥ 188 Hz PX4 logs, measured at logged stamps it was not given."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crp_onboard.frames import multiply
from crp_onboard.gyro_attitude import (
    HORIZON_S,
    GyroAttitude,
    angle_between,
    propagate,
    reconstruct,
    tilt_between,
)

PX4_FAST = [
    "px4_fmuv6c_quadx_stabilized_lowhover_takeoff_land.ulg",
    "px4_cubeorange_quadx_auto_takeoff_hold_land_highvibe.ulg",
    "px4_fmuv6xrt_x500v2_mission_manual_blindland_hard_touchdown_highvibe.ulg",
]


def axis_angle(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * a)])


def test_a_constant_body_rate_turns_the_attitude_by_rate_times_time():
    q0 = axis_angle([1, 2, 3], 0.7)
    omega = np.array([0.3, -1.1, 2.0])  # rad/s, FRD
    q = tuple(q0)
    for _ in range(200):  # 1 s at 200 Hz
        q = propagate(q, omega, 0.005)
    expected = multiply(q0, axis_angle(omega, np.linalg.norm(omega) * 1.0))  # q0 ⊗ exp(½ ω t)
    assert angle_between(np.array([q]), np.array([expected]))[0] < 1e-9
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    assert propagate(q, (0.0, 0.0, 0.0), 0.005) == pytest.approx(q, abs=1e-15)


def test_each_estimate_re_anchors_and_the_horizon_is_refused():
    g = GyroAttitude()
    assert g.imu(1000, (0.0, 0.0, 1.0)) is None  # no estimate yet
    level = (1.0, 0.0, 0.0, 0.0)
    g.anchor(0, level)
    q = g.imu(50_000, (0.0, 0.0, 2.0))  # 50 ms at 2 rad/s of yaw: 0.1 rad
    assert angle_between(np.array([q]), np.array([axis_angle([0, 0, 1], 0.1)]))[0] < 1e-12
    g.anchor(60_000, axis_angle([1, 0, 0], 0.2))  # the next logged estimate wins
    q = g.imu(65_000, (0.0, 0.0, 0.0))
    assert angle_between(np.array([q]), np.array([axis_angle([1, 0, 0], 0.2)]))[0] < 1e-12
    # an estimate stamped before the last IMU sample used is carried to it with that gyro
    g.imu(70_000, (1.0, 0.0, 0.0))
    g.anchor(68_000, level)
    assert g.t_us == 70_000
    assert angle_between(np.array([g.q]), np.array([axis_angle([1, 0, 0], 0.002)]))[0] < 1e-12
    # more than the horizon after the last estimate: refused, and again after a new one
    t_far = 68_000 + round(HORIZON_S * 1e6) + 5000
    assert g.imu(t_far, (0.0, 0.0, 0.0)) is None
    g.anchor(t_far + 1000, level)
    assert g.imu(t_far + 5000, (0.0, 0.0, 0.0)) is not None


def test_reconstruction_at_withheld_stamps_of_a_manoeuvre_is_far_better_than_holding():
    """A rolling, pitching, yawing manoeuvre integrated at 10 kHz as the truth; the IMU at 200 Hz
    gives the mean rate over each interval (as PX4's sensor_combined); estimates at 20 Hz of
    which every other one is withheld and the reconstruction compared there."""
    dt_fine, n = 1e-4, 40_000  # 4 s
    t = np.arange(n + 1) * dt_fine
    omega = np.column_stack([1.5 * np.sin(2 * np.pi * 0.7 * t), 1.0 * np.cos(2 * np.pi * 1.1 * t),
                             0.6 + 0.4 * np.sin(2 * np.pi * 0.3 * t)])  # rad/s  # fmt: skip
    q = [np.array([1.0, 0.0, 0.0, 0.0])]
    for k in range(n):
        q.append(np.array(propagate(q[-1], omega[k], dt_fine)))
    truth = np.array(q)
    t_us = np.round(t * 1e6).astype(np.int64)
    imu_idx = np.arange(50, n + 1, 50)  # 200 Hz
    gyro = np.array([omega[i - 50 : i].mean(axis=0) for i in imu_idx])
    att_idx = np.arange(0, n + 1, 500)  # 20 Hz
    keep = np.arange(len(att_idx)) % 2 == 0
    rec = reconstruct(t_us[att_idx[keep]], truth[att_idx[keep]], t_us[imu_idx], gyro,
                      query_t_us=t_us[att_idx[~keep]])  # fmt: skip
    err = np.degrees(angle_between(rec, truth[att_idx[~keep]]))
    held = np.degrees(angle_between(truth[att_idx[keep]][: (~keep).sum()],
                                    truth[att_idx[~keep]]))  # fmt: skip
    assert np.all(np.isfinite(err))
    assert err.max() < 0.05  # degrees, after 100 ms of propagation at up to 1.8 rad/s
    assert np.median(held) > 50 * np.median(err)
    # at every IMU stamp (the default query) it is as good
    rec_imu = reconstruct(t_us[att_idx[keep]], truth[att_idx[keep]], t_us[imu_idx], gyro)
    assert np.degrees(angle_between(rec_imu, truth[imu_idx])).max() < 0.05


def _logged(path):
    from bridge.flightlog import open_flight_log

    imu_t, gyro, att_t, att_q = [], [], [], []
    for _, m in open_flight_log(path):
        kind = m.get_type()
        if kind == "HIGHRES_IMU":
            imu_t.append(m.time_usec)
            gyro.append((m.xgyro, m.ygyro, m.zgyro))
        elif kind == "ATTITUDE_QUATERNION":
            att_t.append(m.time_boot_ms * 1000)
            att_q.append((m.q1, m.q2, m.q3, m.q4))
    return np.array(imu_t), np.array(gyro), np.array(att_t), np.array(att_q)


@pytest.mark.parametrize("name", PX4_FAST)
def test_on_real_200hz_logs_reconstruction_matches_the_withheld_logged_attitude(name, reallogs):
    """Every other logged estimate withheld (100 ms of propagation at ~20 Hz logging): the tilt
    (the part of an error that rotates gravity in (5.1)) within hundredths of a degree at the
    withheld stamps (docs/logs.md has the figures; holding the last estimate is 10-30× worse)."""
    pytest.importorskip("pyulog", reason="PX4 ULog needs pyulog (pip install 'crp[logs]')")
    imu_t, gyro, att_t, att_q = _logged(reallogs / name)
    keep = np.arange(len(att_t)) % 2 == 0
    rec = reconstruct(att_t[keep], att_q[keep], imu_t, gyro, query_t_us=att_t[~keep])
    ok = np.isfinite(rec[:, 0])
    assert ok.mean() > 0.99
    tilt = np.degrees(tilt_between(rec[ok], att_q[~keep][ok]))
    prev = att_q[keep][np.searchsorted(att_t[keep], att_t[~keep][ok], side="right") - 1]
    tilt_held = np.degrees(tilt_between(prev, att_q[~keep][ok]))
    assert np.median(tilt) < 0.02 and np.percentile(tilt, 99) < 0.1
    assert np.median(tilt_held) > 5 * np.median(tilt)
