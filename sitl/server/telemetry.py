"""Telemetry messages from the simulated state, and the per-message stream rates.

:data:`STREAMS` is the table of every message built here: name → default rate → encoder, one
encoder per stream as PX4's mavlink module has one class per stream. An encoder is handed the
server's read-only :class:`TelemetryView`, never the server.

Values are what PX4's estimator would publish: ATTITUDE*, LOCAL_POSITION_NED and
GLOBAL_POSITION_INT report what the autopilot believes (``TelemetryView.believed`` and
``.estimate``:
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
HOME_ALT); HOME_POSITION is where the vehicle last armed on the ground
(``TelemetryView.home``), as PX4 sets it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.rotations import euler_from_quat, quat_rotate_inv
from sitl.state import StateView

# Home: McGill University's Macdonald Engineering Building, where Navi flew (lat, lon deg; m AMSL)
HOME_LAT, HOME_LON, HOME_ALT = 45.50564, -73.57742, 60.0
EARTH_RADIUS = 6_371_000.0  # m
EARTH_FIELD_NED = np.array([0.171, -0.046, 0.522])  # gauss, Montreal (WMM, rounded)
SAMPLE_RATE = 200.0  # Hz: the simulated clock's tick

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


class TelemetryView:
    """What the encoders read of the server: read-only, one property per fact they report.

    The server builds one (``SitlServer.view``); an encoder gets it and nothing else, so what
    telemetry can see of the server is this list. Arrays of the vehicle's state are the
    simulator's read-only :class:`~sitl.state.StateView`; the rest are values or copies.
    """

    __slots__ = ("_s",)

    def __init__(self, server):
        self._s = server

    # the true vehicle (what a GPS, a barometer and a magnetometer sense)
    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self._s.sim.t

    @property
    def state(self) -> StateView:
        return self._s.sim.state

    @property
    def velocity(self) -> np.ndarray:
        """True CM velocity, NED (m/s)."""
        return self._s.sim.velocity

    @property
    def omega_max(self) -> float:
        """The rotors' full speed (rad/s): PWM 2000 µs."""
        return self._s.sim.vehicle.omega_max

    # what the autopilot senses and believes
    @property
    def imu(self):
        """This sample's IMU reading (``sitl.sensors.imu.ImuSample``)."""
        return self._s.imu_sample

    @property
    def believed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(position m NED, velocity m/s NED, q body→NED, rates rad/s FRD) the autopilot flies
        on (``Commander.state``)."""
        return self._s.cmd.state()

    @property
    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """The attitude estimate ATTITUDE* report: (q body→NED, rates FRD rad/s)."""
        return self._s.estimate

    @property
    def estimator_status(self) -> tuple[float, float, float, float] | None:
        """(horizontal position, vertical position, yaw test ratios, position 1σ m) of the
        server's estimator; None with perfect estimation."""
        est = self._s.estimator
        if est is None:
            return None
        acc = est.position_accuracy
        return est.pos_horiz_ratio, est.pos_vert_ratio, est.yaw_ratio, acc

    @property
    def rotor_cmd(self) -> tuple:
        """The rotor speed commands (rad/s) of this sample."""
        return tuple(self._s.rotor_cmd)

    # the commander
    @property
    def heartbeat(self) -> tuple[int, int]:
        """(base_mode, custom_mode) as the personality's HEARTBEAT gives them."""
        s = self._s
        return s.personality.heartbeat(s.cmd.mode, s.cmd.armed)

    @property
    def autopilot(self) -> int:
        """MAV_AUTOPILOT of the personality."""
        return self._s.personality.autopilot

    @property
    def personality(self) -> str:
        """ "px4" or "ardupilot"."""
        return self._s.personality.name

    @property
    def armed(self) -> bool:
        return self._s.cmd.armed

    @property
    def landed(self) -> bool:
        return self._s.cmd.landed

    @property
    def mode(self):
        """The flight mode (``sitl.server.px4.Mode``)."""
        return self._s.cmd.mode

    @property
    def descending(self) -> bool:
        """Landing (the navigator flies a descent)."""
        return self._s.cmd.nav.descent is not None

    @property
    def home(self) -> np.ndarray:
        """Where the vehicle last armed on the ground (m NED; a copy)."""
        return self._s.cmd.home.copy()

    @property
    def throttle(self) -> float:
        """The last thrust command over full thrust (not clipped)."""
        return self._s.cmd.last_thrust / self._s.cmd.thrust_max

    # the mission
    @property
    def mission(self) -> tuple[int, int, bool]:
        """(items, current item, the navigator has finished it)."""
        s = self._s
        return len(s.mission.items), s.mission.current, s.cmd.nav.finished

    # the server
    @property
    def dialect(self):
        """The MAVLink dialect module (its enums)."""
        return self._s.dialect

    @property
    def ground(self) -> bool:
        """The ground is simulated (ALTITUDE reports a clearance)."""
        return self._s.opt.ground

    @property
    def dropped(self) -> int:
        """Input dropped so far (all reasons)."""
        return sum(self._s.dropped.values())

    @property
    def epoch_us(self) -> int:
        """SYSTEM_TIME's Unix time (µs) at simulated time 0."""
        return self._s.epoch_us


# ----- one encoder per stream (v: the server's TelemetryView) ----------------------------------
def _heartbeat(mav, v: TelemetryView):
    base_mode, custom_mode = v.heartbeat
    return mav.heartbeat_encode(
        type=mavlink.MAV_TYPE_QUADROTOR,
        autopilot=v.autopilot,  # MAV_AUTOPILOT_PX4 or _ARDUPILOTMEGA
        base_mode=base_mode,
        custom_mode=custom_mode,
        system_status=mavlink.MAV_STATE_ACTIVE if v.armed else mavlink.MAV_STATE_STANDBY,
    )


def _highres_imu(mav, v: TelemetryView):
    imu = v.imu
    mag = quat_rotate_inv(v.state.quaternion, EARTH_FIELD_NED)
    alt = -v.state.position[2]
    pressure = _pressure(HOME_ALT + alt)
    return mav.highres_imu_encode(
        _usec(v), *imu.accel, *imu.gyro, *mag, pressure, 0.0, HOME_ALT + alt, 25.0, 0x1FFF, 0
    )


def _scaled_pressure(mav, v: TelemetryView):  # the barometer of HIGHRES_IMU, at 25 °C
    return mav.scaled_pressure_encode(
        _msec(v), _pressure(HOME_ALT - v.state.position[2]), 0.0, 2500, 0
    )


def _odometry(mav, v: TelemetryView):
    # PX4's: pose in LOCAL_NED, velocity and rates in the body frame (FRD), covariances
    # unknown (NaN first entry), from what the autopilot believes
    p, vel, q_est, w = v.believed
    v_body = quat_rotate_inv(q_est, vel)
    unknown = [math.nan] + [0.0] * 20
    return mav.odometry_encode(_usec(v), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                               *p, list(q_est), *v_body, *w, unknown, unknown, 0,
                               mavlink.MAV_ESTIMATOR_TYPE_VIO, 100)  # fmt: skip


def _wind_cov(mav, v: TelemetryView):  # the simulation has no wind: none, with no variance
    alt = HOME_ALT - v.state.position[2]
    return mav.wind_cov_encode(_usec(v), 0.0, 0.0, 0.0, 0.0, 0.0, alt, 0.0, 0.0)


def _actuator_output_status(mav, v: TelemetryView):  # the four motors' outputs, PWM µs
    omega_max = v.omega_max
    pwm = [1000.0 + 1000.0 * min(max(o / omega_max, 0.0), 1.0) for o in v.rotor_cmd]
    return mav.actuator_output_status_encode(_usec(v), 0b1111, pwm + [0.0] * 28)


def _attitude(mav, v: TelemetryView):
    q_est, w_est = v.estimate
    roll, pitch, yaw = euler_from_quat(q_est)
    return mav.attitude_encode(_msec(v), roll, pitch, yaw, *w_est)


def _attitude_quaternion(mav, v: TelemetryView):
    q_est, w_est = v.estimate
    return mav.attitude_quaternion_encode(_msec(v), *q_est, *w_est, [0.0, 0.0, 0.0, 0.0])


def _local_position_ned(mav, v: TelemetryView):
    p, vel, _, _ = v.believed  # what the autopilot believes
    return mav.local_position_ned_encode(_msec(v), *p, *vel)


def _global_position_int(mav, v: TelemetryView):
    p, vel, q_est, _ = v.believed
    lat, lon, alt = ned_to_geodetic(p)
    hdg = round(math.degrees(euler_from_quat(q_est)[2]) % 360.0 * 100) % 36000
    rel = round((v.home[2] - p[2]) * 1000)  # mm above home
    return mav.global_position_int_encode(
        _msec(v), lat, lon, alt, rel, *(round(x * 100) for x in vel), hdg
    )


def _gps_raw_int(mav, v: TelemetryView):
    lat, lon, alt = ned_to_geodetic(v.state.position)
    vel = v.velocity
    ground = math.hypot(vel[0], vel[1])
    cog = (
        round(math.degrees(math.atan2(vel[1], vel[0])) % 360.0 * 100) % 36000
        if ground > 0.1
        else 65535
    )
    fix = v.dialect.GPS_FIX_TYPE_3D_FIX
    return mav.gps_raw_int_encode(
        _usec(v), fix, lat, lon, alt, round(GPS_EPH * 100), round(GPS_EPV * 100),
        round(ground * 100), cog, GPS_SATELLITES, alt, 500, 800, 200, 0, 0,
    )  # fmt: skip


def _altitude(mav, v: TelemetryView):
    down = v.state.position[2]
    amsl = HOME_ALT - down
    rel = v.home[2] - down
    clearance = -down if v.ground else math.nan
    return mav.altitude_encode(_usec(v), amsl, amsl, -down, rel, math.nan, clearance)


def _vfr_hud(mav, v: TelemetryView):
    vel = v.velocity
    ground = math.hypot(vel[0], vel[1])
    hdg = round(math.degrees(euler_from_quat(v.state.quaternion)[2]) % 360.0) % 360
    throttle = round(100.0 * min(max(v.throttle, 0.0), 1.0))
    return mav.vfr_hud_encode(ground, ground, hdg, throttle, HOME_ALT - v.state.position[2],
                              -vel[2])  # fmt: skip


def _battery_status(mav, v: TelemetryView):
    cells = [round(CELL_FULL * 1000)] * CELLS + [65535] * (10 - CELLS)
    # id 0, temperature unknown (INT16_MAX), current and consumption unknown (-1), full
    d = v.dialect
    return mav.battery_status_encode(0, d.MAV_BATTERY_FUNCTION_ALL, d.MAV_BATTERY_TYPE_LIPO,
                                     32767, cells, -1, -1, -1, 100)  # fmt: skip


_ESTIMATOR_FLAGS = ("ATTITUDE", "VELOCITY_HORIZ", "VELOCITY_VERT", "POS_HORIZ_REL",
                    "POS_HORIZ_ABS", "POS_VERT_ABS", "PRED_POS_HORIZ_REL",
                    "PRED_POS_HORIZ_ABS")  # fmt: skip


def _estimator_status(mav, v: TelemetryView):
    flags = 0
    for f in _ESTIMATOR_FLAGS:
        flags |= getattr(v.dialect, f"ESTIMATOR_{f}")
    status = v.estimator_status
    if status is None:  # perfect estimation: nothing to reject, no error
        return mav.estimator_status_encode(_usec(v), flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # the estimator's innovation test ratios (< 1 passes) and 1σ accuracies (m)
    horiz, vert, yaw, acc = status
    return mav.estimator_status_encode(_usec(v), flags, 0.0, horiz, vert, yaw, 0.0, 0.0,
                                       acc * math.sqrt(2.0), acc)  # fmt: skip


def _mission_current(mav, v: TelemetryView):
    total, current, finished = v.mission
    if total == 0:
        state = 1  # MISSION_STATE_NO_MISSION
    elif v.mode.name != "MISSION":
        state = 2 if current == 0 else 4  # NOT_STARTED / PAUSED
    else:
        state = 5 if finished else 3  # COMPLETE / ACTIVE
    seq = min(max(current, 0), max(total - 1, 0))
    return mav.mission_current_encode(seq, total, state, 0)


def _servo_output_raw(mav, v: TelemetryView):
    omega_max = v.omega_max
    pwm = [round(1000 + 1000 * min(max(o / omega_max, 0.0), 1.0)) for o in v.rotor_cmd]
    return mav.servo_output_raw_encode(_usec(v) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)


def _sys_status(mav, v: TelemetryView):
    mod = v.dialect
    bits = 0
    for sensor in _SENSORS:
        bits |= getattr(mod, f"MAV_SYS_STATUS_{sensor}")
    # load 25%, a full 4S battery, and the count of dropped input as communication errors
    dropped = min(v.dropped, 0xFFFF)
    return mav.sys_status_encode(bits, bits, bits, 250, 16_800, -1, 100, 0, dropped, 0, 0, 0, 0)


def _extended_sys_state(mav, v: TelemetryView):
    from sitl.server.px4 import Mode

    if v.landed:
        landed = 1  # MAV_LANDED_STATE_ON_GROUND
    elif v.mode == Mode.TAKEOFF:
        landed = 3
    elif v.mode == Mode.LAND or v.descending:
        landed = 4
    else:
        landed = 2  # IN_AIR
    return mav.extended_sys_state_encode(0, landed)


def _system_time(mav, v: TelemetryView):
    t_us = _usec(v)
    return mav.system_time_encode(v.epoch_us + t_us, t_us // 1000)


def _home_position(mav, v: TelemetryView):
    home = v.home
    lat, lon, alt = ned_to_geodetic(home)
    return mav.home_position_encode(
        lat, lon, alt, *home, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, _usec(v)
    )


def _autopilot_version(mav, v: TelemetryView):
    caps = 0
    # (no MAV_PROTOCOL_CAPABILITY_FTP: MAVProxy and QGroundControl then read parameters
    # with the parameter protocol at once)
    names = ["COMMAND_INT", "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
             "MAVLINK2", "MISSION_INT"]  # fmt: skip
    if v.personality == "ardupilot":  # C-cast integers, global targets, float items
        names += ["PARAM_ENCODE_C_CAST", "SET_POSITION_TARGET_GLOBAL_INT", "MISSION_FLOAT"]
    else:
        names += ["PARAM_ENCODE_BYTEWISE"]
    for cap in names:
        caps |= getattr(v.dialect, f"MAV_PROTOCOL_CAPABILITY_{cap}")
    return mav.autopilot_version_encode(
        caps, 1 << 24 | 15 << 16, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18
    )


def _usec(v: TelemetryView) -> int:
    return round(v.t * 1e6)


def _msec(v: TelemetryView) -> int:
    return round(v.t * 1e6) // 1000


@dataclass(frozen=True)
class Stream:
    """One message the server streams: its default rate and its encoder."""

    rate: float | None  # Hz by default; 0: off until asked for; None: only ever on request
    encode: Callable[[object, TelemetryView], object]


# Every message telemetry builds, in the order a sample sends those due. Default rates (Hz) as
# PX4's onboard/offboard link streams them, with the IMU and attitude at the 200 Hz the
# pipeline needs.
STREAMS: dict[str, Stream] = {
    "HEARTBEAT": Stream(1.0, _heartbeat),
    "HIGHRES_IMU": Stream(200.0, _highres_imu),
    "ATTITUDE": Stream(200.0, _attitude),
    "ATTITUDE_QUATERNION": Stream(200.0, _attitude_quaternion),
    "LOCAL_POSITION_NED": Stream(50.0, _local_position_ned),
    "GLOBAL_POSITION_INT": Stream(10.0, _global_position_int),
    "SERVO_OUTPUT_RAW": Stream(50.0, _servo_output_raw),
    "SYS_STATUS": Stream(1.0, _sys_status),
    "EXTENDED_SYS_STATE": Stream(5.0, _extended_sys_state),
    "SYSTEM_TIME": Stream(1.0, _system_time),
    "HOME_POSITION": Stream(0.5, _home_position),
    "GPS_RAW_INT": Stream(5.0, _gps_raw_int),
    "ALTITUDE": Stream(10.0, _altitude),
    "VFR_HUD": Stream(4.0, _vfr_hud),
    "BATTERY_STATUS": Stream(1.0, _battery_status),
    "ESTIMATOR_STATUS": Stream(1.0, _estimator_status),
    "MISSION_CURRENT": Stream(1.0, _mission_current),
    # PX4's onboard-link defaults (mavlink_main.cpp, MAVLINK_MODE_ONBOARD)
    "ODOMETRY": Stream(30.0, _odometry),
    "SCALED_PRESSURE": Stream(1.0, _scaled_pressure),
    "WIND_COV": Stream(10.0, _wind_cov),
    # not streamed by PX4 unless asked for (MAVSDK's actuator_output_status asks)
    "ACTUATOR_OUTPUT_STATUS": Stream(0.0, _actuator_output_status),
    # MAV_CMD_REQUEST_MESSAGE / REQUEST_AUTOPILOT_CAPABILITIES only
    "AUTOPILOT_VERSION": Stream(None, _autopilot_version),
}
# the streams (every message above but the on-request ones) and their default rates (Hz)
DEFAULT_RATES = {name: s.rate for name, s in STREAMS.items() if s.rate is not None}


def build(mav, name: str, view: TelemetryView) -> object | None:
    """Encode telemetry message ``name`` (None: not one of :data:`STREAMS`)."""
    stream = STREAMS.get(name)
    return None if stream is None else stream.encode(mav, view)
