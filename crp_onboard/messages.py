"""The typed messages the pipeline nodes exchange on the bus (crp's uORB topics).

Times are the autopilot's ``time_usec`` (µs since its boot) of the IMU sample a message was
computed from, so that a replayed flight gives the same messages as the live one. Vectors are
numpy arrays: NED for inertial quantities, FRD for body quantities, SI units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from crp_onboard.frames import G, apply, rotation_matrix


class _Once:
    """A value derived from a frozen message on first use and kept in its ``__dict__`` (a
    non-data descriptor: later reads find the attribute and never come here). functools'
    cached_property does the same under a lock on Python 3.11, which costs as much as the
    arithmetic it saves on a 3-vector."""

    def __init__(self, fn):
        self.fn = fn
        self.__doc__ = fn.__doc__

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.fn(obj)
        return value


class Phase(IntEnum):
    """Pipeline phase; the values are the crp dialect's CRP_PHASE enum (bridge/dialect/crp.xml)."""

    IDLE = 0
    IDENTIFIED = 1
    CHARACTERIZED = 2
    REORIENT_THRUST = 3
    REORIENT_UPRIGHT = 4
    RECOVERED = 5
    ABORTED = 6
    HANDBACK = 7  # after RECOVERED: flying to the hold point off the wall (crp_onboard.handback)
    HELD = 8  # handed back: the autopilot flies the policy's mode


# between a detection and the end of its recovery
RECOVERING = frozenset({Phase.IDENTIFIED, Phase.CHARACTERIZED, Phase.REORIENT_THRUST,
                        Phase.REORIENT_UPRIGHT})  # fmt: skip
# how a recovery ends: upright (RECOVERED) or handed back (ABORTED)
FINISHED = frozenset({Phase.RECOVERED, Phase.ABORTED})
# after a RECOVERED (shown for its one sample): the hand-back, then handed back
HANDED_BACK = frozenset({Phase.HANDBACK, Phase.HELD})


@dataclass(frozen=True)
class Sample:
    """One 200 Hz input sample: IMU plus the autopilot's attitude estimate q̂ paired with it."""

    time_usec: int
    accel: np.ndarray  # ã_acc, specific force at the IMU, m/s², FRD
    gyro: np.ndarray  # ω̂, rad/s, FRD
    q: np.ndarray  # q̂, (w, x, y, z) FRD → NED

    # Derived once per sample, on first use, for every node that needs them (several do, each
    # sample: on 3-vectors a rotation costs more in calls than in arithmetic).
    @_Once
    def rotation(self) -> tuple:
        """R(q̂), FRD → NED, as nested float tuples (``crp_onboard.frames.rotation_matrix``)."""
        return rotation_matrix(self.q)

    @_Once
    def accel_ned(self) -> np.ndarray:
        """â = q̂ ⊙ ã_acc + g by (5.1), NED m/s² (shared by every node: never modified)."""
        x, y, z = apply(self.rotation, self.accel)
        return np.array((x, y, z + G))

    @_Once
    def thrust_axis(self) -> np.ndarray:
        """The direction of thrust, body −z, in NED (shared: never modified)."""
        r0, r1, r2 = self.rotation
        return np.array((-r0[2], -r1[2], -r2[2]))


@dataclass(frozen=True)
class CollisionDetected:
    """§5.2: the collision detection flag rose at ``time_usec`` = t_D."""

    time_usec: int
    wall_normal: np.ndarray  # ê_N by (5.3), NED unit vector (horizontal), away from the wall
    accel: np.ndarray  # â by (5.1), NED m/s², at t_D
    accel_wall_normal: np.ndarray  # the acceleration (5.3) used: (5.1), or (5.4) if selected


@dataclass(frozen=True)
class DetectionFlag:
    """§5.2 per sample: the collision detection flag, latched once per spike."""

    time_usec: int
    collision: bool
    horizontal_accel: float  # ‖[â_X, â_Y]‖, m/s²


@dataclass(frozen=True)
class Indicators:
    """§5.3.1's four collision response indicators (the fuzzy inputs), in the thesis's units."""

    inclination_deg: float  # 1: pre-collision ζ by (3.1) from q̂ two samples before t_D
    accel_xy_g: float  # 2: ‖[ã_x, ã_y]‖ in g, at t_D + 8 ms
    flip_angle_deg: float  # 3: η by (5.5), at t_D + 8 ms
    omega_xy: float  # 4: ‖[p̂, q̂]‖ in rad/s, at t_D + 12 ms
    times_usec: tuple[int, int, int, int] = (0, 0, 0, 0)  # the sample each was taken at

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.inclination_deg, self.accel_xy_g, self.flip_angle_deg, self.omega_xy)


@dataclass(frozen=True)
class Characterized:
    """§5.3: the Collision Response Intensity (CRI) in [−1, 1]; > 0 flips toward the wall."""

    time_usec: int
    cri: float
    indicators: Indicators


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What SET_ATTITUDE_TARGET carries: attitude and/or FRD body rates, thrust 0..1."""

    time_usec: int
    q: np.ndarray | None  # (w, x, y, z) FRD → NED, or None to command rates only
    body_rates: np.ndarray | None  # rad/s FRD, or None
    thrust: float  # normalized collective thrust, 0..1 (PX4's convention)
    recovery: bool  # True for recovery setpoints, False for the benign pre-collision stream


@dataclass(frozen=True)
class PhaseChange:
    """The pipeline entered ``phase``; ``text`` is what the process says in STATUSTEXT."""

    time_usec: int
    phase: Phase
    text: str
    severity: int = 6  # MAV_SEVERITY: 6 INFO, 4 WARNING, 2 CRITICAL


@dataclass(frozen=True)
class ModeRequest:
    """Ask the autopilot for a flight mode: ``offboard`` at detection (attitude setpoints: PX4
    Offboard, ArduCopter GUIDED_NOGPS), ``guided`` for the hand-back's position setpoints (PX4
    Offboard, ArduCopter GUIDED), then the policy's: ``hold`` or ``position`` (PX4 Hold or
    Position; ArduCopter the mode flown before or its fallback), ``land``, ``rtl``, ``resume``
    (the mode flown before the collision)."""

    time_usec: int
    mode: str  # "offboard", "guided", "hold", "position", "land", "rtl" or "resume"


@dataclass(frozen=True)
class PositionEstimate:
    """The autopilot's position estimate (LOCAL_POSITION_NED): m and m/s NED from its local
    origin, at ``time_usec`` (its ``time_boot_ms`` in µs, the IMU's clock)."""

    time_usec: int
    position: np.ndarray
    velocity: np.ndarray


@dataclass(frozen=True)
class PositionSetpoint:
    """What SET_POSITION_TARGET_LOCAL_NED carries for the hand-back (NED from the autopilot's
    local origin): the reference to follow now (position m, velocity m/s, heading rad) and the
    hold point it leads to (m)."""

    time_usec: int
    position: np.ndarray
    velocity: np.ndarray
    yaw: float
    hold: np.ndarray


@dataclass(frozen=True)
class CollisionReport:
    """One collision, for the ground station, sent when its recovery ends (the CRP_COLLISION
    message and a STATUSTEXT). Position and hold point are NaN without a valid estimate."""

    time_usec: int  # when the recovery ended (the sample that reports it)
    detect_usec: int  # t_D
    position: np.ndarray  # p_C: the position estimate at t_D, m NED
    wall_normal: np.ndarray  # ê_N (5.3), horizontal unit vector, NED
    cri: float  # the CRI (NaN: not characterized)
    outcome: Phase  # RECOVERED or ABORTED
    hold: np.ndarray  # the hold point, m NED
    policy: str  # what the autopilot flies after the hand-back


@dataclass
class Status:
    """The per-sample status (the CRP_STATUS message), assembled by the pipeline."""

    time_usec: int = 0
    collision: bool = False
    cri: float = float("nan")
    wall_normal: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    phase: Phase = Phase.IDLE
