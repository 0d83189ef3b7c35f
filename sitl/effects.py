"""Plug-in effects: what the thesis model leaves out, added without editing the core.

An effect is an object with the seven hooks of :class:`EffectHooks` (a ``typing.Protocol``: any
object that has them plugs in); the base class :class:`Effect` gives defaults that change
nothing, so a subclass overrides only what it needs. Each sampled hook gets a read-only
:class:`Snapshot` of the vehicle. The simulator samples the hooks at the start of every
``Simulator.step`` (200 Hz in a closed-loop run) and holds their outputs until the next sample,
like any discrete-time plug-in; an effect that needs finer sampling sets ``rate`` (Hz) and the
step is split to match.

=================== ============================================================= ==========
hook                returns                                                       frame/unit
=================== ============================================================= ==========
``wrench``          ``(force, moment)`` added at the CM, or None                  FRD, N, N·m
``thrust_gain``     per-rotor multipliers on k_t Ω² (4,), or None                 —
``motor_command``   the commanded rotor speeds after the effect (4,)              rad/s
``imu``             the IMU sample after the effect (``sitl.sensors.imu.ImuSample``)      FRD
``estimate``        the attitude estimate ``(q, rates)`` the autopilot publishes  FRD → NED
``contact_law``     factors on k, n, μ_C of each contact (4 bumpers × walls × 3)  —
``plant``           the kernel's constants (``ModelArrays``) the physics flies    SI
=================== ============================================================= ==========

``contact_law`` changes the Hunt–Crossley law (2.10)–(2.14) of each bumper against each wall
separately: a softer bumper, a slipperier wall, a bumper whose exponent changes once it has
been crushed; an array that broadcasts to (4, n_walls, 3), or None.

``plant`` is called once, when the simulator is built, with the vehicle's constants, and
returns the ones the physics integrates: mass, inertia, the rotor and bumper positions relative
to the CM (a shifted centre of mass), the contact law's k, n, e (as ``hm_factor``) and μ_C. The
autopilot keeps the vehicle it was given (its mixer and hover thrust), so a ``plant`` change is
a mismatch the controllers do not know about, as on a real vehicle.

``estimate`` changes what ATTITUDE and ATTITUDE_QUATERNION report (and so what a companion
sees), not the state the SITL's own controllers use: its controllers fly on the true state, as
the thesis's simulations assume perfect estimation. A user's effect library for ``crp gap``
(``sitl.gap.candidates``) wraps effects with bounded parameters; see docs/gap-effects.md.

Example, a steady wind gust pushing north with 0.5 N::

    class Gust(Effect):
        def wrench(self, snap):
            f_body = quat_rotate_inv(snap.quaternion, [0.5, 0.0, 0.0])
            return f_body, np.zeros(3)

    sim = Simulator(vehicle, effects=[Gust()])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

HOOKS = ("wrench", "thrust_gain", "motor_command", "imu", "estimate", "contact_law", "plant")


@dataclass(frozen=True)
class Snapshot:
    """The vehicle as an effect sees it. NED/FRD, SI."""

    t: float  # s
    position: np.ndarray  # NED, m
    velocity: np.ndarray  # NED, m/s
    quaternion: np.ndarray  # body FRD → NED
    body_rates: np.ndarray  # FRD, rad/s
    rotor_speeds: np.ndarray  # rad/s
    in_contact: np.ndarray  # (4, n_walls) bool
    first_contact_time: float  # s, NaN before the first contact
    # (4, n_walls, 6) per bumper and wall: δ (m), δ̇ (m/s), F_n (N), friction force NED (N);
    # None while no bumper touches a wall (see Simulator.contact_state)
    contact: np.ndarray | None = None
    # the CM's inertial acceleration (NED, m/s²) and the angular acceleration ω̇ (FRD, rad/s²)
    # at t with the inputs held over the previous step (Simulator.acceleration)
    acceleration: np.ndarray | None = None
    angular_acceleration: np.ndarray | None = None


@runtime_checkable
class EffectHooks(Protocol):
    """What the simulator calls on an effect (the table in the module docstring)."""

    rate: float | None  # Hz at which the hooks are sampled; None: once per Simulator.step

    def wrench(self, snap: Snapshot): ...
    def thrust_gain(self, snap: Snapshot): ...
    def motor_command(self, snap: Snapshot, cmd: np.ndarray) -> np.ndarray: ...
    def imu(self, snap: Snapshot, sample, rng: np.random.Generator): ...
    def estimate(self, snap: Snapshot, q: np.ndarray, rates: np.ndarray): ...
    def contact_law(self, snap: Snapshot): ...
    def plant(self, model): ...


def check_effects(effects) -> list[EffectHooks]:
    """The effects as a list, each checked to have every hook (a clear error if not)."""
    out = list(effects)
    for eff in out:
        if not isinstance(eff, EffectHooks):
            missing = [h for h in ("rate", *HOOKS) if not hasattr(eff, h)]
            raise TypeError(f"effect {type(eff).__name__} lacks {', '.join(missing)}: derive it "
                            "from sitl.effects.Effect, whose defaults change nothing")  # fmt: skip
    return out


class Effect:
    """Base class: every hook leaves the model unchanged."""

    rate: float | None = None  # Hz; None samples once per Simulator.step

    def wrench(self, snap: Snapshot):
        return None

    def thrust_gain(self, snap: Snapshot):
        return None

    def motor_command(self, snap: Snapshot, cmd: np.ndarray) -> np.ndarray:
        return cmd

    def imu(self, snap: Snapshot, sample, rng: np.random.Generator):
        return sample

    def estimate(self, snap: Snapshot, q: np.ndarray, rates: np.ndarray):
        return q, rates

    def contact_law(self, snap: Snapshot):
        return None

    def plant(self, model):
        """The physics' constants (``sitl.physics.model.ModelArrays``) with the effect: return
        ``model._replace(...)``; called once, when the simulator is built."""
        return model


class RotorShutoffOnContact(Effect):
    """Spiri's ESC safety power-off (§4.1.4): after the first bumper contact, every rotor's
    speed decays to zero.

    The thesis matched recorded decay rates per motor; here each rotor decays exponentially
    with its own time constant (s), starting at first contact. The command is overridden, so
    it works with ideal and with first-order motors alike.
    """

    def __init__(self, time_constants=(0.05, 0.05, 0.05, 0.05)):
        tc = np.asarray(time_constants, dtype=float)
        if tc.shape != (4,) or not np.all(tc > 0.0):
            raise ValueError(f"time_constants must be 4 positive numbers (s), got {time_constants}")
        self.time_constants = tc
        self._omega0: np.ndarray | None = None

    def motor_command(self, snap: Snapshot, cmd: np.ndarray) -> np.ndarray:
        if math.isnan(snap.first_contact_time):
            self._omega0 = None
            return cmd
        if self._omega0 is None:
            self._omega0 = snap.rotor_speeds.copy()
        elapsed = snap.t - snap.first_contact_time
        return self._omega0 * np.exp(-elapsed / self.time_constants)
