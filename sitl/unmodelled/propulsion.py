"""Propulsion effects: rotors near or touching the wall, and late rotor commands."""

from __future__ import annotations

import numpy as np

from sitl.effects import Effect, Snapshot
from sitl.rotations import quat_rotate
from sitl.unmodelled.delay import FractionalDelay


class ContactThrustLoss(Effect):
    """Rotors near a touching bumper lose thrust, with their own onset and recovery (§4.2.3).

    On intense first contacts Navi's propellers touched the bumper or the wall, which "would
    undoubtedly slow its rotation". Rotor j's loss L_j follows a first-order lag towards its
    target: ``fraction`` while bumper j touches a wall, ``fraction · others`` while another
    bumper touches (0: only the rotors whose bumpers touch lose thrust; 1: all rotors do), 0
    otherwise; it rises with time constant ``onset`` (s) and decays with ``recovery`` (s), 0
    being instantaneous. The thrust gain on k_t Ω² is 1 − L_j. With both time constants 0 and
    ``others`` 0 this is a loss of ``fraction`` exactly while the bumper touches.

    ``min_speed`` (m/s): only flights whose speed at first contact reaches it lose thrust (the
    thesis saw the propellers touch on *intense* first contacts); 0, every flight.
    """

    def __init__(
        self,
        fraction: float,
        onset: float = 0.0,
        recovery: float = 0.0,
        others: float = 0.0,
        min_speed: float = 0.0,
    ):
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"fraction must be within [0, 1], got {fraction}")
        if not (0.0 <= onset <= 1.0 and 0.0 <= recovery <= 2.0):
            raise ValueError(
                f"onset must be within [0, 1] s and recovery within [0, 2] s, got "
                f"{onset}, {recovery}"
            )
        if not 0.0 <= others <= 1.0:
            raise ValueError(f"others must be within [0, 1], got {others}")
        if not 0.0 <= min_speed <= 10.0:
            raise ValueError(f"min_speed must be within [0, 10] m/s, got {min_speed}")
        self.fraction = float(fraction)
        self.onset, self.recovery, self.others = float(onset), float(recovery), float(others)
        self.min_speed = float(min_speed)
        self._loss = np.zeros(4)
        self._t: float | None = None
        self._intense: bool | None = None  # decided at the first contact

    def thrust_gain(self, snap: Snapshot):
        touching = snap.in_contact.any(axis=1)
        if self._intense is None and touching.any():
            self._intense = float(np.linalg.norm(snap.velocity)) >= self.min_speed
        if self._intense is False:
            return None
        if touching.any():
            target = np.where(touching, self.fraction, self.fraction * self.others)
        else:
            target = np.zeros(4)
        dt = 0.0 if self._t is None else max(snap.t - self._t, 0.0)
        self._t = snap.t
        tau = np.where(target > self._loss, self.onset, self.recovery)
        with np.errstate(divide="ignore", over="ignore"):
            step = np.where(tau > 0.0, -np.expm1(-dt / np.where(tau > 0.0, tau, 1.0)), 1.0)
        self._loss = self._loss + step * (target - self._loss)
        if not self._loss.any():
            return None
        return 1.0 - self._loss


class RotorThrustSpread(Effect):
    """Rotor-to-rotor spread of the thrust coefficient k_t (propellers and motors are not
    identical): rotor j's gain on k_t Ω² is ``1 + roll s_roll,j + pitch s_pitch,j + diagonal
    s_diag,j`` with the sign patterns of the quad-x layout (rotors starboard front, starboard
    rear, port rear, port front): s_roll = (+, +, −, −) (starboard stronger), s_pitch =
    (+, −, −, +) (front stronger), s_diag = (+, −, +, −) (one diagonal stronger), plus
    ``common``, the same on every rotor. The three patterns are the spreads that leave the
    total thrust unchanged; with ``common`` the four numbers set each rotor's k_t on its own
    (one weak rotor, rotor 2 at −9 %, is roll = pitch = +2.25 %, diagonal = common = −2.25 %).
    Factors are fractions (0.05: ±5 %).
    """

    PATTERNS = np.array(
        [[1.0, 1.0, -1.0, -1.0], [1.0, -1.0, -1.0, 1.0], [1.0, -1.0, 1.0, -1.0]]
    )  # roll, pitch, diagonal

    def __init__(
        self, roll: float = 0.0, pitch: float = 0.0, diagonal: float = 0.0, common: float = 0.0
    ):
        spread = np.array([roll, pitch, diagonal, common], dtype=float)
        if not np.all(np.abs(spread) <= 0.3):
            raise ValueError(f"spread factors must be within ±0.3, got {spread.tolist()}")
        self.gain = 1.0 + common + spread[:3] @ self.PATTERNS

    def thrust_gain(self, snap: Snapshot):
        return self.gain


class WallEffect(Effect):
    """Thrust of a rotor near a wall, like the ground effect turned sideways (§6.2).

    Rotor j's thrust gain is ``1 + coefficient · (R / d_j)²`` with d_j the distance (m) from its
    hub to the nearest wall, floored at R, and R the bumper radius (the propeller's size scale):
    the gain is ``1 + coefficient`` with the bumper touching and fades as 1/d². The coefficient
    is dimensionless; a ground effect at one radius gives about +0.07.
    """

    def __init__(self, coefficient: float, rotor_positions, radius: float, walls):
        if not -0.5 <= coefficient <= 0.5:
            raise ValueError(f"coefficient must be within [-0.5, 0.5], got {coefficient}")
        self.coefficient = float(coefficient)
        self.rotors = np.asarray(rotor_positions, dtype=float)  # (4, 3) FRD, m
        self.radius = float(radius)
        self.normals = np.array([w.normal for w in walls], dtype=float)  # (n, 3) NED
        self.offsets = np.array([w.offset for w in walls], dtype=float)

    def thrust_gain(self, snap: Snapshot):
        hubs = snap.position + np.array([quat_rotate(snap.quaternion, r) for r in self.rotors])
        d = (hubs @ self.normals.T - self.offsets).min(axis=1)  # (4,) m, nearest wall
        d = np.maximum(d, self.radius)
        return 1.0 + self.coefficient * (self.radius / d) ** 2


class PerRotorMotorLag(Effect):
    """Each motor follows its command with its own first-order time constant (ESCs and motors
    not matched): τ_j = τ + roll s_roll,j + pitch s_pitch,j + diagonal s_diag,j (s), with
    :class:`RotorThrustSpread`'s sign patterns (four rotors, four numbers: any set of four
    time constants), floored at 0 (an ideal motor).

    The lag is this effect's, per rotor, on the simulator's step (200 Hz in a SITL flight):
    the exact zero-order-hold discretisation Ω_{k+1} = Ω_k + (1 − e^(−Δt/τ_j)) (Ω_cmd − Ω_k);
    the physics flies ideal motors under it (``plant``), the autopilot keeps its vehicle file.
    """

    def __init__(self, tau: float, roll: float = 0.0, pitch: float = 0.0, diagonal: float = 0.0,
                 step: float = 0.005):  # fmt: skip
        taus = tau + np.array([roll, pitch, diagonal], dtype=float) @ RotorThrustSpread.PATTERNS
        self.taus = np.maximum(taus, 0.0)  # (4,) s
        with np.errstate(divide="ignore"):
            self.a = np.where(self.taus > 0.0, -np.expm1(-step / self.taus), 1.0)
        self.omega: np.ndarray | None = None

    def plant(self, model):
        return model._replace(motor_tau=0.0)

    def motor_command(self, snap: Snapshot, cmd: np.ndarray) -> np.ndarray:
        if self.omega is None:  # the motors spun at their current speed before the record
            self.omega = np.array(snap.rotor_speeds, dtype=float)
        self.omega = self.omega + self.a * (np.asarray(cmd, dtype=float) - self.omega)
        return self.omega.copy()


class ActuatorLatency(Effect):
    """Rotor commands reach the motors ``latency`` seconds late (ESC protocol, PWM period).

    A fractional delay line (``sitl.unmodelled.delay``) at the simulator's step (200 Hz in a
    SITL flight): any latency is applied as given, between whole steps by interpolating the
    two commands around the delayed instant.
    """

    def __init__(self, latency: float, step: float = 0.005):
        if not 0.0 <= latency <= 0.2:
            raise ValueError(f"latency must be within [0, 0.2] s, got {latency}")
        self.latency = float(latency)
        self._line = FractionalDelay(latency / step)

    def motor_command(self, snap: Snapshot, cmd: np.ndarray) -> np.ndarray:
        if self._line.delay == 0.0:
            return cmd
        if self._line.empty:  # the motors spun at the current speed before the record began
            self._line.prime(snap.rotor_speeds)
        return self._line(cmd)
