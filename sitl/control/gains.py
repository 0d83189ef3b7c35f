"""Loading params/controllers.toml into the controllers' gain records."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl.control.altitude_hold import AltitudeGains
from sitl.control.attitude_pid import AttitudeGains
from sitl.control.mellinger_kumar import MellingerKumarGains
from sitl.control.px4_attitude import Px4AttitudeGains
from sitl.paramfile import PARAMS_DIR, Field, load_toml

_GAIN = {"low": 0.0, "high": 1e5}

SCHEMA = {
    "rate": Field("float", low=1.0, high=10000.0, unit="Hz"),
    "attitude": {
        "roll": Field("array", shape=(3,), **_GAIN),
        "pitch": Field("array", shape=(3,), **_GAIN),
        "yaw_rate": Field("array", shape=(2,), **_GAIN),
        "integral_limit": Field("float", **_GAIN),
    },
    "altitude": {
        "setpoint": Field("float", low=0.0, high=1000.0, unit="m"),
        "height": Field("array", shape=(3,), **_GAIN),
        "climb_rate": Field("array", shape=(3,), **_GAIN),
        "max_climb_rate": Field("float", low=0.0, low_open=True, high=50.0, unit="m/s"),
        "integral_limit": Field("float", **_GAIN),
        "min_tilt_cos": Field("float", low=0.0, low_open=True, high=1.0),
    },
    "mellinger_kumar": {
        "kp": Field("array", shape=(3,), **_GAIN),
        "kv": Field("array", shape=(3,), **_GAIN),
        "ki": Field("array", shape=(3,), **_GAIN),
        "kr": Field("array", shape=(3,), **_GAIN),
        "kw": Field("array", shape=(3,), **_GAIN),
        "max_tilt": Field("float", low=0.0, low_open=True, high=90.0, unit="deg"),
        "integral_limit": Field("float", **_GAIN),
    },
    "px4_attitude": {
        "attitude_p": Field("array", shape=(3,), low=0.0, high=100.0, unit="1/s"),
        "max_rate": Field("array", shape=(3,), low=0.0, low_open=True, high=1800.0, unit="deg/s"),
        "rate_p": Field("array", shape=(3,), **_GAIN),
        "rate_i": Field("array", shape=(3,), **_GAIN),
        "rate_d": Field("array", shape=(3,), **_GAIN),
        "integral_limit": Field("float", **_GAIN),
        "airmode": Field("bool"),
        "offboard_attitude": Field("str", choices=("px4", "mellinger_kumar")),
    },
}


@dataclass(frozen=True)
class ControllerParams:
    rate: float  # Hz
    attitude: AttitudeGains
    altitude: AltitudeGains
    altitude_setpoint: float  # m above ground
    mellinger_kumar: MellingerKumarGains
    px4_attitude: Px4AttitudeGains
    airmode: bool  # MC_AIRMODE 1 (roll/pitch) in the offboard allocation
    offboard_attitude: str  # "px4" or "mellinger_kumar": what tracks SET_ATTITUDE_TARGET


def load_controllers(path: str | Path | None = None) -> ControllerParams:
    """Load and validate the controller gains (default: params/controllers.toml)."""
    d = load_toml(path or PARAMS_DIR / "controllers.toml", SCHEMA)
    a, h, mk, px = d["attitude"], d["altitude"], d["mellinger_kumar"], d["px4_attitude"]
    return ControllerParams(
        rate=d["rate"],
        attitude=AttitudeGains(
            roll=tuple(a["roll"]),
            pitch=tuple(a["pitch"]),
            yaw_rate=tuple(a["yaw_rate"]),
            integral_limit=a["integral_limit"],
        ),
        altitude=AltitudeGains(
            height=tuple(h["height"]),
            climb_rate=tuple(h["climb_rate"]),
            max_climb_rate=h["max_climb_rate"],
            integral_limit=h["integral_limit"],
            min_tilt_cos=h["min_tilt_cos"],
        ),
        altitude_setpoint=h["setpoint"],
        mellinger_kumar=MellingerKumarGains(
            kp=np.asarray(mk["kp"]),
            kv=np.asarray(mk["kv"]),
            ki=np.asarray(mk["ki"]),
            kr=np.asarray(mk["kr"]),
            kw=np.asarray(mk["kw"]),
            max_tilt=math.radians(mk["max_tilt"]),
            integral_limit=mk["integral_limit"],
        ),
        px4_attitude=Px4AttitudeGains(
            attitude_p=tuple(px["attitude_p"]),
            max_rate=tuple(math.radians(x) for x in px["max_rate"]),
            rate_p=tuple(px["rate_p"]),
            rate_i=tuple(px["rate_i"]),
            rate_d=tuple(px["rate_d"]),
            integral_limit=px["integral_limit"],
        ),
        airmode=px["airmode"],
        offboard_attitude=px["offboard_attitude"],
    )
