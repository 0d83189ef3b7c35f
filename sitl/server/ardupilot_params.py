"""ArduCopter's parameter table: the names, units and encoding a companion or ground station reads.

The same vehicle settings as PX4's table (``sitl.server.parameters``), under ArduCopter's names
and in its units (cm, cm/s, cm/s², centidegrees), read and set live:

=================  ==========================  ===================================
ArduCopter         the vehicle's setting       unit (type)
=================  ==========================  ===================================
WPNAV_SPEED        MPC_XY_CRUISE               cm/s: waypoint, GUIDED and RTL speed
WPNAV_SPEED_UP     MPC_Z_V_AUTO_UP, take-off   cm/s
WPNAV_SPEED_DN     MPC_Z_V_AUTO_DN             cm/s
WPNAV_ACCEL        MPC_ACC_HOR                 cm/s²
WPNAV_RADIUS       NAV_ACC_RAD                 cm
RTL_ALT            RTL_RETURN_ALT              cm
PILOT_TKOFF_ALT    MIS_TAKEOFF_ALT             cm
LAND_SPEED         MPC_LAND_SPEED              cm/s
DISARM_DELAY       COM_DISARM_LAND             s (INT16; 0: never, PX4's −1)
ANGLE_MAX          MPC_TILTMAX_AIR             centidegrees (INT16)
MOT_THST_HOVER     the hover thrust            0..1, read-only
GUID_OPTIONS       8: thrust is thrust         (INT32), read-only
GUID_TIMEOUT       COM_OF_LOSS_T               s (3: ArduCopter's default)
SCHED_LOOP_RATE    the control rate            Hz (INT16), read-only
INS_GYRO_RATE      the IMU's sample rate       Hz (INT16), read-only
INS_*_FILTER       0: no low-pass modelled     Hz (INT16), read-only
INS_POS1_X/Y/Z     the IMU's r_S               m, FRD from the CM, read-only
SRn_RAW_SENS …     the stream rates in force   Hz (INT16), read-only (n = 0, 1, 2)
=================  ==========================  ===================================

An integer's PARAM_VALUE carries float(value) (ArduPilot's C-cast encoding, not PX4's bytes),
and a PARAM_SET's value is cast to the parameter's own type whatever type it names, as ArduPilot
does. PX4's names (MPC_*, COM_*, MIS_*, NAV_ACC_RAD, RTL_RETURN_ALT, MC_AIRMODE) are not in the
table; the thesis controllers' own gains (ATT_*, ALT_*, MK_*) are.
"""

from __future__ import annotations

import math

from sitl.server.parameters import INT16, INT32, REAL32, Param

# (ArduCopter name, the commander's parameter, scale to ArduCopter's unit, low, high, unit)
_SCALED = (
    ("WPNAV_SPEED", "MPC_XY_CRUISE", 100.0, 20.0, 2000.0, "cm/s"),
    ("WPNAV_SPEED_UP", "MPC_Z_V_AUTO_UP", 100.0, 10.0, 1000.0, "cm/s"),
    ("WPNAV_SPEED_DN", "MPC_Z_V_AUTO_DN", 100.0, 10.0, 500.0, "cm/s"),
    ("WPNAV_ACCEL", "MPC_ACC_HOR", 100.0, 50.0, 500.0, "cm/s²"),
    ("WPNAV_RADIUS", "NAV_ACC_RAD", 100.0, 5.0, 1000.0, "cm"),
    ("RTL_ALT", "RTL_RETURN_ALT", 100.0, 0.0, 300000.0, "cm"),
    ("PILOT_TKOFF_ALT", "MIS_TAKEOFF_ALT", 100.0, 0.0, 1000.0, "cm"),
    ("LAND_SPEED", "MPC_LAND_SPEED", 100.0, 30.0, 200.0, "cm/s"),
)
# PX4's names this table replaces (or ArduCopter has not)
_PX4_ONLY = ("MPC_THR_HOVER", "MPC_TILTMAX_AIR", "COM_OF_LOSS_T", "COM_OBL_RC_ACT",
             "MIS_TAKEOFF_ALT", "MPC_TKO_SPEED", "MPC_ACC_HOR_MAX", "MPC_ACC_UP_MAX",
             "MPC_ACC_DOWN_MAX", "MPC_LAND_SPEED", "MC_AIRMODE", "COM_DISARM_LAND",
             "MPC_XY_CRUISE", "MPC_ACC_HOR", "MPC_Z_V_AUTO_UP", "MPC_Z_V_AUTO_DN", "NAV_ACC_RAD",
             "RTL_RETURN_ALT", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN",
             "MPC_JERK_AUTO", "COM_RC_LOSS_T", "NAV_RCL_ACT", "NAV_DLL_ACT",
             "COM_DL_LOSS_T")  # fmt: skip
# ArduPilot's stream groups (SRn_*) and the message whose rate each reports
_STREAMS = (("RAW_SENS", "HIGHRES_IMU"), ("EXT_STAT", "SYS_STATUS"),
            ("RC_CHAN", "SERVO_OUTPUT_RAW"), ("POSITION", "GLOBAL_POSITION_INT"),
            ("EXTRA1", "ATTITUDE"), ("EXTRA2", "VFR_HUD"),
            ("EXTRA3", "BATTERY_STATUS"))  # fmt: skip
GUID_OPTIONS = 8  # bit 3: SET_ATTITUDE_TARGET's thrust is thrust (not a climb rate)


def adapt(table: dict[str, Param], cmd, server=None) -> None:
    """Turn PX4's table into ArduCopter's, in place (``cmd`` the commander, ``server`` for the
    stream rates; None leaves the SRn_ parameters out)."""
    hover = table["MPC_THR_HOVER"]
    tilt = table["MPC_TILTMAX_AIR"]
    for name in _PX4_ONLY:
        table.pop(name, None)
    params = cmd.params

    def setter(key, scale):
        def put(v):
            params[key] = v / scale
            if key == "MPC_Z_V_AUTO_UP":  # ArduCopter's take-off climbs at WPNAV_SPEED_UP
                params["MPC_TKO_SPEED"] = v / scale

        return put

    for name, key, scale, low, high, unit in _SCALED:
        table[name] = Param(name, lambda k=key, f=scale: params[k] * f, setter(key, scale), low,
                            high, unit=unit)  # fmt: skip
    params["MPC_TKO_SPEED"] = params["MPC_Z_V_AUTO_UP"]

    def put_delay(v):
        params["COM_DISARM_LAND"] = -1.0 if v == 0 else v

    def put_angle(v):
        tilt.set(v / 100.0)

    def put_timeout(v):
        params["COM_OF_LOSS_T"] = v

    params["COM_OF_LOSS_T"] = 3.0  # GUID_TIMEOUT's default
    imu = cmd.sim.vehicle.imu
    table.update({p.name: p for p in (
        Param("DISARM_DELAY", lambda: max(params["COM_DISARM_LAND"], 0.0), put_delay, 0, 127,
              kind=INT16, unit="s"),
        Param("ANGLE_MAX", lambda: tilt.get() * 100.0, put_angle, 1000, 8000, kind=INT16,
              unit="cdeg"),
        Param("MOT_THST_HOVER", hover.get, None, 0.125, 0.6875),
        Param("GUID_OPTIONS", lambda: GUID_OPTIONS, None, 0, 2**31 - 1, kind=INT32),
        Param("GUID_TIMEOUT", lambda: params["COM_OF_LOSS_T"], put_timeout, 0.1, 5.0, unit="s"),
        Param("SCHED_LOOP_RATE", lambda: round(1.0 / cmd.dt), None, 50, 400, kind=INT16,
              unit="Hz"),
        # the simulated IMU: sampled at its rate, no low-pass (ArduPilot's 0: filter off), at
        # r_S from the centre of mass (INS_POS1_*, m, body frame as FRD), read-only
        Param("INS_GYRO_RATE", lambda: imu.rate, None, 0, 8000, kind=INT16, unit="Hz"),
        Param("INS_GYRO_FILTER", lambda: 0, None, 0, 256, kind=INT16, unit="Hz"),
        Param("INS_ACCEL_FILTER", lambda: 0, None, 0, 256, kind=INT16, unit="Hz"),
        *(Param(f"INS_POS1_{axis}", lambda i=i: float(imu.position[i]), None, -5.0, 5.0,
                unit="m") for i, axis in enumerate("XYZ")),
    )})  # fmt: skip
    if server is not None:
        for n in range(3):
            for group, message in _STREAMS:
                name = f"SR{n}_{group}"
                table[name] = Param(name, lambda m=message: _rate(server, m), None, 0, 400,
                                    kind=INT16, unit="Hz")  # fmt: skip
    for p in table.values():
        p.bytewise = False
        if p.kind == REAL32 and p.name.startswith("SR"):
            p.kind = INT16


def _rate(server, message: str) -> float:
    """Hz of ``message``'s stream now (0: stopped), as an SRn_ parameter reports it."""
    interval = server.rates.interval_us(getattr(server.dialect, f"MAVLINK_MSG_ID_{message}"))
    return 0.0 if interval <= 0 else math.floor(1e6 / interval + 0.5)
