"""The SITL's parameters for the MAVLink parameter protocol: controller gains and failsafes.

Names follow PX4 where PX4 has the parameter (COM_OF_LOSS_T, COM_OBL_RC_ACT, MIS_TAKEOFF_ALT,
MPC_TKO_SPEED, MPC_LAND_SPEED, MPC_TILTMAX_AIR, MPC_ACC_HOR_MAX, MC_AIRMODE) and are ours for
the thesis's controllers (ATT_*, ALT_*, MK_*). A PARAM_SET with an unknown name, a non-finite
value or a value out of range changes nothing; the server answers with the current value and a
STATUSTEXT saying why.

PARAM_SET must name the parameter's own type (MAV_PARAM_TYPE): PX4 and MAVSDK encode an integer
parameter byte-wise in the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), so the
same four bytes mean 5 as INT32 and 7.0e-45 as REAL32; a set of the wrong type is refused
rather than guessed at.

MPC_THR_HOVER is read-only here: PX4 learns it (or is told it); in the SITL it follows from the
vehicle, m g / (4 k_t Ω_max²), the normalized thrust of SET_ATTITUDE_TARGET that hovers.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from sitl.server.commander import Commander

REAL32, INT32 = 9, 6  # MAV_PARAM_TYPE
INT8, INT16 = 2, 4
INTEGER_TYPES = frozenset({1, 2, 3, 4, 5, 6, 7, 8})
TYPE_NAMES = {1: "UINT8", 2: "INT8", 3: "UINT16", 4: "INT16", 5: "UINT32", 6: "INT32",
              7: "UINT64", 8: "INT64", 9: "REAL32", 10: "REAL64"}  # fmt: skip


@dataclass
class Param:
    name: str
    get: Callable[[], float]
    set: Callable[[float], None] | None  # None: read-only
    low: float
    high: float
    kind: int = REAL32
    unit: str = ""
    # an integer's encoding in the float field: its bytes (PX4) or float(value) (ArduPilot's
    # C cast, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    bytewise: bool = True

    @property
    def integer(self) -> bool:
        return self.kind in INTEGER_TYPES

    def encode(self) -> float:
        """PARAM_VALUE.param_value: the number, or an INT32's bytes read as a float (PX4's
        byte-wise encoding, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)."""
        value = self.get()
        if self.kind == INT32 and self.bytewise:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return float(round(value)) if self.integer else float(value)

    def decode(self, raw: float) -> float:
        if self.kind == INT32 and self.bytewise:
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        if self.integer:  # ArduPilot: the float's value, cast to the integer
            return float(int(raw)) if math.isfinite(raw) else math.nan
        return float(raw)


def _pid_params(prefix: str, pid, scale: float = 1.0) -> list[Param]:
    out = []
    for suffix, attr in (("P", "kp"), ("I", "ki"), ("D", "kd")):

        def get(pid=pid, attr=attr):
            return getattr(pid, attr)

        def put(v, pid=pid, attr=attr):
            setattr(pid, attr, v)

        out.append(Param(f"{prefix}_{suffix}", get, put, 0.0, 1e4 * scale))
    return out


def _vector_params(name_xy: str, name_z: str, vec) -> list[Param]:
    def put_xy(v):
        vec[0] = vec[1] = v

    def put_z(v):
        vec[2] = v

    return [
        Param(name_xy, lambda: vec[0], put_xy, 0.0, 1e4),
        Param(name_z, lambda: vec[2], put_z, 0.0, 1e4),
    ]


def build_params(cmd: Commander) -> dict[str, Param]:
    """Every parameter of one commander, by name."""
    att, alt, mk = cmd.attitude, cmd.altitude, cmd.position.k
    table: list[Param] = []
    table += _pid_params("ATT_ROLL", att.roll)
    table += _pid_params("ATT_PITCH", att.pitch)
    table += [p for p in _pid_params("ATT_YAWRATE", att.yaw_rate) if not p.name.endswith("_D")]
    table += _pid_params("ALT_POS", alt.outer)
    table += _pid_params("ALT_VEL", alt.inner)
    table += _vector_params("MK_XY_P", "MK_Z_P", mk.kp)
    table += _vector_params("MK_XY_VEL", "MK_Z_VEL", mk.kv)
    table += _vector_params("MK_XY_I", "MK_Z_I", mk.ki)
    table += _vector_params("MK_RP_R", "MK_YAW_R", mk.kr)
    table += _vector_params("MK_RP_W", "MK_YAW_W", mk.kw)

    def put_tilt(v):
        mk.max_tilt = math.radians(v)

    def failsafe(name):
        def put(v):
            cmd.params[name] = v

        return put

    def put_airmode(v: float) -> None:
        cmd.allocator.airmode = bool(int(v))

    table += [
        Param("MPC_THR_HOVER", lambda: cmd.hover_thrust, None, 0.0, 1.0),
        Param("MPC_TILTMAX_AIR", lambda: math.degrees(mk.max_tilt), put_tilt, 20.0, 89.0,
              unit="deg"),
        Param("COM_OF_LOSS_T", lambda: cmd.params["COM_OF_LOSS_T"], failsafe("COM_OF_LOSS_T"),
              0.0, 60.0, unit="s"),
        Param("COM_OBL_RC_ACT", lambda: cmd.params["COM_OBL_RC_ACT"], failsafe("COM_OBL_RC_ACT"),
              0, 7, kind=INT32),
        Param("MIS_TAKEOFF_ALT", lambda: cmd.params["MIS_TAKEOFF_ALT"],
              failsafe("MIS_TAKEOFF_ALT"), 0.0, 100.0, unit="m"),
        Param("MPC_TKO_SPEED", lambda: cmd.params["MPC_TKO_SPEED"], failsafe("MPC_TKO_SPEED"),
              0.1, 5.0, unit="m/s"),
        Param("MPC_ACC_HOR_MAX", lambda: cmd.params["MPC_ACC_HOR_MAX"],
              failsafe("MPC_ACC_HOR_MAX"), 2.0, 15.0, unit="m/s²"),
        Param("MPC_ACC_UP_MAX", lambda: cmd.params["MPC_ACC_UP_MAX"],
              failsafe("MPC_ACC_UP_MAX"), 1.0, 15.0, unit="m/s²"),
        Param("MPC_ACC_DOWN_MAX", lambda: cmd.params["MPC_ACC_DOWN_MAX"],
              failsafe("MPC_ACC_DOWN_MAX"), 1.0, 15.0, unit="m/s²"),
        Param("MPC_LAND_SPEED", lambda: cmd.params["MPC_LAND_SPEED"],
              failsafe("MPC_LAND_SPEED"), 0.1, 5.0, unit="m/s"),
        # the offboard allocation's airmode: 0 collective only lowered, 1 roll/pitch (PX4's 2,
        # roll/pitch/yaw, is not modelled)
        Param("MC_AIRMODE", lambda: float(cmd.allocator.airmode), put_airmode, 0, 1,
              kind=INT32),
    ]  # fmt: skip
    for name, low, high, unit in (
        ("COM_DISARM_LAND", -1.0, 20.0, "s"),
        ("MPC_XY_CRUISE", 0.1, 20.0, "m/s"),
        ("MPC_ACC_HOR", 0.5, 15.0, "m/s²"),
        ("MPC_Z_V_AUTO_UP", 0.1, 8.0, "m/s"),
        ("MPC_Z_V_AUTO_DN", 0.1, 4.0, "m/s"),
        ("NAV_ACC_RAD", 0.05, 200.0, "m"),
        ("RTL_RETURN_ALT", 0.0, 150.0, "m"),
        ("MPC_XY_VEL_MAX", 0.5, 20.0, "m/s"),
        ("MPC_Z_VEL_MAX_UP", 0.5, 8.0, "m/s"),
        ("MPC_Z_VEL_MAX_DN", 0.5, 4.0, "m/s"),
        ("MPC_JERK_AUTO", 1.0, 80.0, "m/s³"),
        ("COM_RC_LOSS_T", 0.0, 35.0, "s"),
        ("COM_DL_LOSS_T", 5.0, 300.0, "s"),
    ):
        table.append(Param(name, lambda n=name: cmd.params[n], failsafe(name), low, high,
                           unit=unit))  # fmt: skip
    for name, low, high in (("NAV_RCL_ACT", 0, 6), ("NAV_DLL_ACT", 0, 6)):
        table.append(Param(name, lambda n=name: cmd.params[n], failsafe(name), low, high,
                           kind=INT32))  # fmt: skip
    return {p.name: p for p in table}


def apply_set(
    table: dict[str, Param], name: str, raw: float, kind: int | None = None
) -> tuple[Param | None, str | None]:
    """Validate and apply a PARAM_SET (``kind``: its param_type; None: the parameter's own).
    Returns (param or None, problem or None); problems say why first, then what is allowed."""
    p = table.get(name)
    if p is None:
        return None, f"Unknown parameter {name!r}: not set"
    if kind is not None and kind != p.kind and p.bytewise:  # (ArduPilot casts what it gets)
        sent, wanted = TYPE_NAMES.get(kind, str(kind)), TYPE_NAMES[p.kind]
        return p, f"Wrong type for {name}: {sent} sent, it is {wanted}; not set"
    if p.set is None:
        return p, f"Read-only {name}: it follows from the vehicle; not set"
    value = p.decode(raw)
    if not math.isfinite(value) or not p.low <= value <= p.high:
        rng = f"[{p.low:g}, {p.high:g}]" + (f" {p.unit}" if p.unit else "")
        shown = int(value) if p.integer and math.isfinite(value) else value
        return p, f"Out of range, {name} {shown:g} rejected: allowed {rng}"
    p.set(value)
    return p, None
