"""Telemetry messages from the simulated state, and the per-message stream rates.

Values are what PX4's estimator would publish: ATTITUDE*, LOCAL_POSITION_NED and
GLOBAL_POSITION_INT report what the autopilot believes (``s.cmd.state()`` and ``s.estimate``:
the estimator's output when the server runs one, else the true state, the thesis's perfect
estimation, through the effects' ``estimate`` hooks), HIGHRES_IMU the IMU with its noise.
Position is also given as PX4 SITL gives it outdoors: a GPS with a 3D fix (GPS_RAW_INT),
GLOBAL_POSITION_INT, ALTITUDE, VFR_HUD, and the SYS_STATUS health bits (GPS, gyro,
accelerometer, magnetometer, pre-arm check) and ESTIMATOR_STATUS flags that MAVSDK's ``health``
and QGroundControl read; ODOMETRY, SCALED_PRESSURE and WIND_COV at PX4's onboard-link rates (the
simulation has no wind, so WIND_COV reports none), ACTUATOR_OUTPUT_STATUS on request. The
battery is not modelled: BATTERY_STATUS reports a full 4S pack and an unknown current (−1), as a
PX4 without a current sensor does. Time stamps follow the simulated clock:
``time_usec``/``time_boot_ms`` since boot, SYSTEM_TIME's Unix time from a fixed epoch plus
simulated time. NED↔geodetic uses a flat earth around the local origin (HOME_LAT, HOME_LON,
HOME_ALT); HOME_POSITION is where the vehicle last armed on the ground (``s.cmd.home``), as PX4
sets it.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.rotations import euler_from_quat, quat_rotate_inv

# Home: McGill University's Macdonald Engineering Building, where Navi flew (lat, lon deg; m AMSL)
HOME_LAT, HOME_LON, HOME_ALT = 45.50564, -73.57742, 60.0
EARTH_RADIUS = 6_371_000.0  # m
EARTH_FIELD_NED = np.array([0.171, -0.046, 0.522])  # gauss, Montreal (WMM, rounded)
SAMPLE_RATE = 200.0  # Hz: the simulated clock's tick

# Default stream rates (Hz), as PX4's onboard/offboard link streams them, with the IMU and
# attitude at the 200 Hz the pipeline needs.
DEFAULT_RATES = {
    "HEARTBEAT": 1.0,
    "HIGHRES_IMU": 200.0,
    "ATTITUDE": 200.0,
    "ATTITUDE_QUATERNION": 200.0,
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 10.0,
    "SERVO_OUTPUT_RAW": 50.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 5.0,
    "SYSTEM_TIME": 1.0,
    "HOME_POSITION": 0.5,
    "GPS_RAW_INT": 5.0,
    "ALTITUDE": 10.0,
    "VFR_HUD": 4.0,
    "BATTERY_STATUS": 1.0,
    "ESTIMATOR_STATUS": 1.0,
    "MISSION_CURRENT": 1.0,
    # PX4's onboard-link defaults (mavlink_main.cpp, MAVLINK_MODE_ONBOARD)
    "ODOMETRY": 30.0,
    "SCALED_PRESSURE": 1.0,
    "WIND_COV": 10.0,
    # not streamed by PX4 unless asked for (MAVSDK's actuator_output_status asks)
    "ACTUATOR_OUTPUT_STATUS": 0.0,
}
MAX_RATE = SAMPLE_RATE  # Hz: no stream can be faster than the simulated clock
GPS_SATELLITES = 10  # MAVSDK's fallback check wants ≥ 8 and a 3D fix
GPS_EPH, GPS_EPV = 0.7, 1.1  # HDOP, VDOP of PX4 SITL's simulated GPS
CELLS, CELL_FULL = 4, 4.2  # the battery: 4S, V per cell full

# MAV_SYS_STATUS_SENSOR bits: the sensors and controllers of a PX4 quadrotor with GPS (what
# MAVSDK's health.is_global_position_ok reads) and motion capture (the thesis's lab), and the
# pre-arm check (health.is_armable).
_SENSORS = ("SENSOR_3D_GYRO", "SENSOR_3D_ACCEL", "SENSOR_3D_MAG", "SENSOR_ABSOLUTE_PRESSURE",
            "SENSOR_GPS", "SENSOR_VISION_POSITION", "SENSOR_ANGULAR_RATE_CONTROL",
            "SENSOR_ATTITUDE_STABILIZATION", "SENSOR_Z_ALTITUDE_CONTROL",
            "SENSOR_XY_POSITION_CONTROL", "SENSOR_MOTOR_OUTPUTS", "PREARM_CHECK")  # fmt: skip


class StreamRates:
    """Per-message interval in samples of the 200 Hz clock; 0 means off."""

    def __init__(self, mav_module):
        self._ids = {name: getattr(mav_module, f"MAVLINK_MSG_ID_{name}") for name in DEFAULT_RATES}
        self._names = {v: k for k, v in self._ids.items()}
        self.every: dict[str, int] = {}
        for name in DEFAULT_RATES:
            self.set_default(name)

    def set_default(self, name: str) -> None:
        rate = DEFAULT_RATES[name]
        self.every[name] = max(1, round(SAMPLE_RATE / rate)) if rate > 0 else 0  # 0: off

    def name_of(self, msg_id: int) -> str | None:
        return self._names.get(msg_id)

    def set_interval(self, msg_id: int, interval_us: float) -> str | None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: −1 stops, 0 restores the default, else µs. Returns
        why it cannot be done (nothing changes then), or None."""
        name = self._names.get(int(msg_id))
        if name is None:
            return f"message {int(msg_id)} is not streamed here"
        if not math.isfinite(interval_us):
            return f"{name}: interval {interval_us} µs not finite"
        if 0 < interval_us < 1e6 / MAX_RATE - 0.5:
            return (f"{name} at {1e6 / interval_us:.0f} Hz refused: at most {MAX_RATE:.0f} Hz, "
                    "the simulated clock's rate")  # fmt: skip
        if interval_us < 0:
            self.every[name] = 0
        elif interval_us == 0:
            self.set_default(name)
        else:
            self.every[name] = max(1, round(interval_us * 1e-6 * SAMPLE_RATE))
        return None

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's interval: µs in force, −1 stopped, 0 not a stream of ours."""
        name = self._names.get(int(msg_id))
        if name is None:
            return 0
        k = self.every[name]
        return round(k * 1e6 / SAMPLE_RATE) if k else -1

    def due(self, sample: int) -> list[str]:
        return [n for n, k in self.every.items() if k and sample % k == 0]


def _pressure(amsl: float) -> float:
    """hPa at ``amsl`` m, the ISA's."""
    return 1013.25 * (1.0 - 2.25577e-5 * amsl) ** 5.25588


def ned_to_geodetic(p_ned) -> tuple[int, int, int]:
    """(lat degE7, lon degE7, alt mm AMSL) of a NED point relative to home (flat earth)."""
    lat = HOME_LAT + math.degrees(p_ned[0] / EARTH_RADIUS)
    lon = HOME_LON + math.degrees(p_ned[1] / (EARTH_RADIUS * math.cos(math.radians(HOME_LAT))))
    return round(lat * 1e7), round(lon * 1e7), round((HOME_ALT - p_ned[2]) * 1000)


def geodetic_to_ne(lat: float, lon: float) -> tuple[float, float]:
    """(north, east) m from the local origin of a latitude/longitude in degrees (flat earth)."""
    north = math.radians(lat - HOME_LAT) * EARTH_RADIUS
    east = math.radians(lon - HOME_LON) * EARTH_RADIUS * math.cos(math.radians(HOME_LAT))
    return north, east


def build(mav, name: str, s) -> object | None:
    """Encode telemetry message ``name`` from the server state ``s`` (see SitlServer)."""
    sim = s.sim
    t_us = round(sim.t * 1e6)
    t_ms = t_us // 1000
    q = sim.y[6:10]
    if name == "HEARTBEAT":
        base_mode, custom_mode = s.personality.heartbeat(s.cmd.mode, s.cmd.armed)
        return mav.heartbeat_encode(
            type=mavlink.MAV_TYPE_QUADROTOR,
            autopilot=s.personality.autopilot,  # MAV_AUTOPILOT_PX4 or _ARDUPILOTMEGA
            base_mode=base_mode,
            custom_mode=custom_mode,
            system_status=mavlink.MAV_STATE_ACTIVE if s.cmd.armed else mavlink.MAV_STATE_STANDBY,
        )
    if name == "HIGHRES_IMU":
        imu = s.imu_sample
        mag = quat_rotate_inv(q, EARTH_FIELD_NED)
        alt = -sim.y[2]
        pressure = _pressure(HOME_ALT + alt)
        return mav.highres_imu_encode(
            t_us, *imu.accel, *imu.gyro, *mag, pressure, 0.0, HOME_ALT + alt, 25.0, 0x1FFF, 0
        )
    if name == "SCALED_PRESSURE":  # the barometer of HIGHRES_IMU, at 25 °C
        return mav.scaled_pressure_encode(t_ms, _pressure(HOME_ALT - sim.y[2]), 0.0, 2500, 0)
    if name == "ODOMETRY":
        # PX4's: pose in LOCAL_NED, velocity and rates in the body frame (FRD), covariances
        # unknown (NaN first entry), from what the autopilot believes
        p, v, q_est, w = s.cmd.state()
        v_body = quat_rotate_inv(q_est, v)
        unknown = [math.nan] + [0.0] * 20
        return mav.odometry_encode(t_us, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                                   *p, list(q_est), *v_body, *w, unknown, unknown, 0,
                                   mavlink.MAV_ESTIMATOR_TYPE_VIO, 100)  # fmt: skip
    if name == "WIND_COV":  # the simulation has no wind: PX4's estimate of none, no variance
        alt = HOME_ALT - sim.y[2]
        return mav.wind_cov_encode(t_us, 0.0, 0.0, 0.0, 0.0, 0.0, alt, 0.0, 0.0)
    if name == "ACTUATOR_OUTPUT_STATUS":  # the four motors' outputs, PWM µs
        omega_max = sim.vehicle.omega_max
        pwm = [1000.0 + 1000.0 * min(max(o / omega_max, 0.0), 1.0) for o in s.rotor_cmd]
        return mav.actuator_output_status_encode(t_us, 0b1111, pwm + [0.0] * 28)
    if name == "ATTITUDE":
        q_est, w_est = s.estimate
        roll, pitch, yaw = euler_from_quat(q_est)
        return mav.attitude_encode(t_ms, roll, pitch, yaw, *w_est)
    if name == "ATTITUDE_QUATERNION":
        q_est, w_est = s.estimate
        return mav.attitude_quaternion_encode(t_ms, *q_est, *w_est, [0.0, 0.0, 0.0, 0.0])
    if name == "LOCAL_POSITION_NED":
        p, v, _, _ = s.cmd.state()  # what the autopilot believes
        return mav.local_position_ned_encode(t_ms, *p, *v)
    if name == "GLOBAL_POSITION_INT":
        p, v, q_est, _ = s.cmd.state()
        lat, lon, alt = ned_to_geodetic(p)
        hdg = round(math.degrees(euler_from_quat(q_est)[2]) % 360.0 * 100) % 36000
        rel = round((s.cmd.home[2] - p[2]) * 1000)  # mm above home
        return mav.global_position_int_encode(
            t_ms, lat, lon, alt, rel, *(round(x * 100) for x in v), hdg
        )
    if name == "GPS_RAW_INT":
        lat, lon, alt = ned_to_geodetic(sim.y[0:3])
        v = sim.velocity
        ground = math.hypot(v[0], v[1])
        cog = (
            round(math.degrees(math.atan2(v[1], v[0])) % 360.0 * 100) % 36000
            if ground > 0.1
            else 65535
        )
        fix = s.dialect.GPS_FIX_TYPE_3D_FIX
        return mav.gps_raw_int_encode(
            t_us, fix, lat, lon, alt, round(GPS_EPH * 100), round(GPS_EPV * 100),
            round(ground * 100), cog, GPS_SATELLITES, alt, 500, 800, 200, 0, 0,
        )  # fmt: skip
    if name == "ALTITUDE":
        amsl = HOME_ALT - sim.y[2]
        rel = s.cmd.home[2] - sim.y[2]
        clearance = -sim.y[2] if s.opt.ground else math.nan
        return mav.altitude_encode(t_us, amsl, amsl, -sim.y[2], rel, math.nan, clearance)
    if name == "VFR_HUD":
        v = sim.velocity
        ground = math.hypot(v[0], v[1])
        hdg = round(math.degrees(euler_from_quat(q)[2]) % 360.0) % 360
        throttle = round(100.0 * min(max(s.cmd.last_thrust / s.cmd.thrust_max, 0.0), 1.0))
        return mav.vfr_hud_encode(ground, ground, hdg, throttle, HOME_ALT - sim.y[2], -v[2])
    if name == "BATTERY_STATUS":
        cells = [round(CELL_FULL * 1000)] * CELLS + [65535] * (10 - CELLS)
        # id 0, temperature unknown (INT16_MAX), current and consumption unknown (-1), full
        d = s.dialect
        return mav.battery_status_encode(0, d.MAV_BATTERY_FUNCTION_ALL, d.MAV_BATTERY_TYPE_LIPO,
                                         32767, cells, -1, -1, -1, 100)  # fmt: skip
    if name == "ESTIMATOR_STATUS":
        flags = 0
        for f in (
            "ATTITUDE",
            "VELOCITY_HORIZ",
            "VELOCITY_VERT",
            "POS_HORIZ_REL",
            "POS_HORIZ_ABS",
            "POS_VERT_ABS",
            "PRED_POS_HORIZ_REL",
            "PRED_POS_HORIZ_ABS",
        ):
            flags |= getattr(s.dialect, f"ESTIMATOR_{f}")  # fmt: skip
        est = s.estimator
        if est is None:  # perfect estimation: nothing to reject, no error
            return mav.estimator_status_encode(t_us, flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        # the estimator's innovation test ratios (< 1 passes) and 1σ accuracies (m)
        acc = est.position_accuracy
        return mav.estimator_status_encode(t_us, flags, 0.0, est.pos_horiz_ratio,
                                           est.pos_vert_ratio, est.yaw_ratio, 0.0, 0.0,
                                           acc * math.sqrt(2.0), acc)  # fmt: skip
    if name == "MISSION_CURRENT":
        m = s.mission
        total = len(m.items)
        if total == 0:
            state = 1  # MISSION_STATE_NO_MISSION
        elif s.cmd.mode.name != "MISSION":
            state = 2 if m.current == 0 else 4  # NOT_STARTED / PAUSED
        else:
            state = 5 if s.cmd.nav.finished else 3  # COMPLETE / ACTIVE
        seq = min(max(m.current, 0), max(total - 1, 0))
        return mav.mission_current_encode(seq, total, state, 0)
    if name == "SERVO_OUTPUT_RAW":
        omega_max = sim.vehicle.omega_max
        pwm = [round(1000 + 1000 * min(max(o / omega_max, 0.0), 1.0)) for o in s.rotor_cmd]
        return mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)
    if name == "SYS_STATUS":
        mod = s.dialect
        bits = 0
        for sensor in _SENSORS:
            bits |= getattr(mod, f"MAV_SYS_STATUS_{sensor}")
        # load 25%, a full 4S battery, and the count of dropped input as communication errors
        dropped = min(sum(s.dropped.values()), 0xFFFF)
        return mav.sys_status_encode(bits, bits, bits, 250, 16_800, -1, 100, 0, dropped, 0, 0, 0, 0)
    if name == "EXTENDED_SYS_STATE":
        from sitl.server.px4 import Mode

        if s.cmd.landed:
            landed = 1  # MAV_LANDED_STATE_ON_GROUND
        elif s.cmd.mode == Mode.TAKEOFF:
            landed = 3
        elif s.cmd.mode == Mode.LAND or s.cmd.nav.descent is not None:
            landed = 4
        else:
            landed = 2  # IN_AIR
        return mav.extended_sys_state_encode(0, landed)
    if name == "SYSTEM_TIME":
        return mav.system_time_encode(s.epoch_us + t_us, t_ms)
    if name == "HOME_POSITION":
        home = s.cmd.home
        lat, lon, alt = ned_to_geodetic(home)
        return mav.home_position_encode(
            lat, lon, alt, *home, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t_us
        )
    if name == "AUTOPILOT_VERSION":
        caps = 0
        # (no MAV_PROTOCOL_CAPABILITY_FTP: MAVProxy and QGroundControl then read parameters
        # with the parameter protocol at once)
        names = ["COMMAND_INT", "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
                 "MAVLINK2", "MISSION_INT"]  # fmt: skip
        if s.personality.name == "ardupilot":  # C-cast integers, global targets, float items
            names += ["PARAM_ENCODE_C_CAST", "SET_POSITION_TARGET_GLOBAL_INT", "MISSION_FLOAT"]
        else:
            names += ["PARAM_ENCODE_BYTEWISE"]
        for cap in names:
            caps |= getattr(s.dialect, f"MAV_PROTOCOL_CAPABILITY_{cap}")
        return mav.autopilot_version_encode(
            caps, 1 << 24 | 15 << 16, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18
        )
    return None
