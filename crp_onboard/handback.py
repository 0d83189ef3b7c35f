"""The hand-back (ours, past the thesis): from "recovered" to the autopilot holding off the wall.

The thesis's recovery ends when the vehicle is upright (§5.4; its completion instant is
:class:`~crp_onboard.reorientation.ReorientationControl`'s and stays so, for Table 5–2's recovery
time and drift). At that instant the vehicle is a few centimetres from the wall, often still
moving back toward it after its rebound; an autopilot mode that captures the position then
(PX4 Hold, ArduCopter LOITER) parks it at the wall, and a mission resumed from there flies the
leg into the wall again. This node is the phase after it (CRP_PHASE_HANDBACK):

* **hold point** from the autopilot's position estimate (LOCAL_POSITION_NED, NED m), where it is
  valid (a message within ``position_timeout`` of the IMU sample, both on the autopilot's boot
  clock), each extrapolated to the sample's time with its own velocity::

      p_C  = the estimate at t_D                 (the CM at the contact)
      v'   = v − min(0, v · ê_N) ê_N              (its velocity, none toward the wall)
      p'   = p + v' ‖v'‖ / (2 a)                  (where that stops it, braking at a, m;
                                                    horizontally and vertically apart)
      off  = (p' − p_C) · ê_N                     (how far off the contact that is, m)
      m_ζ  = reach − reach_min √(1 − (ê_N · b_z)²)   (b_z: the body z axis at t_D, NED)
      hold = p' + max(0, d + m_ζ − off) ê_N         (where it stops: a vehicle that fell is
                                                    not flown back up along the wall, nor one
                                                    leaving the wall back to it)

  with ``d = hold_distance``, ``a = approach_accel`` and ê_N the identified wall normal (5.3),
  horizontal: at least ``d`` off the contact point along ê_N and never back toward it. m_ζ
  bounds what the level vehicle, at whatever heading, reaches further toward the wall than the
  tilted one that touched it: the bumpers lie in the body x–y plane, so their extent along ê_N
  is between ``reach_min`` and ``reach`` (CM to the bumpers' outer edge along a body axis and
  along a diagonal; Navi 0.26 and 0.32 m) level and shrinks by √(1 − (ê_N · b_z)²) with the
  tilt (m_ζ = 6 cm level, 14 cm at 45° of pitch). The heading is kept as it is at the
  hand-back: turning a vehicle whose bumper is millimetres from the wall swings another into
  it. It is flown as a position setpoint (PX4: Offboard, a position and velocity reference
  that starts where the vehicle is, with v', and approaches the point at ``approach_speed``
  and ``approach_accel``; ArduCopter: GUIDED, the point itself, which its waypoint controller
  approaches smoothly; the ``"guided"`` mode request) until the vehicle is within
  ``arrive_tolerance`` of it and slower than ``arrive_speed`` (or ``handback_timeout`` has
  passed, said at WARNING); then the policy's mode, which holds there;
* **IMU-only fallback** without a valid estimate (said so at WARNING): the attitude setpoint
  keeps the thrust tilted ``fallback_tilt`` toward ê_N until the IMU's lower bound of the
  distance moved off the wall (:class:`crp_onboard.away.AwayFromWall`, tracked from t_D) reaches
  ``d``, or ``fallback_timeout`` passes; then the policy's mode, which captures where it is;
* **policy** (``policy``): the mode flown after the hand-back: ``hold`` (PX4 Hold or Position,
  ``reorientation.handback_mode``; ArduCopter the mode flown before unless it would fly back into
  the wall, ``vehicle.ardupilot_handback``), ``land``, ``rtl``, or ``resume`` (the mode flown
  before the collision, a mission included): a mission is not resumed into the wall unless asked;
* **report**: once per collision, when its recovery ends (:class:`CollisionReport`: t_D, p_C,
  ê_N, CRI, how it ended, the hold point), for the ground station.

A recovery that was aborted (stale input, timeout, landed) gets no hold point: the policy's mode
at once, as before. A new collision during the hand-back ends it (the recovery takes over).
"""

from __future__ import annotations

import math

import numpy as np

from crp_onboard import topics
from crp_onboard.away import AwayFromWall
from crp_onboard.bus import Bus
from crp_onboard.frames import GRAVITY_NED, G, attitude_with_thrust_along, yaw_of
from crp_onboard.messages import (
    AttitudeSetpoint,
    Characterized,
    CollisionDetected,
    CollisionReport,
    ModeRequest,
    Phase,
    PhaseChange,
    PositionEstimate,
    PositionSetpoint,
    Sample,
)
from crp_onboard.params import HandbackParams, ReorientationParams

_NAN3 = (math.nan, math.nan, math.nan)


class HandBack:
    """Subscribes to ``sample``, ``position``, ``collision_detected``, ``characterized`` and
    ``recovered``; publishes ``position_setpoint`` (or ``setpoint`` in the IMU-only fallback),
    ``phase`` (HANDBACK, HELD), ``mode`` and ``collision_report``."""

    def __init__(self, bus: Bus, params: HandbackParams, reorientation: ReorientationParams,
                 imu_position=(0.019, 0.0081, -0.048)):  # fmt: skip
        self.bus = bus
        self.p = params
        self.r = reorientation  # hover thrust, PX4's hold flavour
        self.phase: Phase | None = None  # HANDBACK while under way, HELD after; None: none yet
        self.away = AwayFromWall(imu_position, reorientation.away_contact_g,
                                 reorientation.away_rebound)  # fmt: skip
        self._position: PositionEstimate | None = None  # the newest LOCAL_POSITION_NED
        self._pending = False  # recovered: the hand-back starts with the next sample
        self._tracking = False  # between t_D and the end of the hand-back: AwayFromWall runs
        self._last: Sample | None = None
        self._reset_collision()
        bus.subscribe(topics.POSITION, self.on_position)
        bus.subscribe(topics.COLLISION_DETECTED, self.on_detected)
        bus.subscribe(topics.CHARACTERIZED, self.on_characterized)
        bus.subscribe(topics.RECOVERED, self.on_recovered)
        bus.subscribe(topics.SAMPLE, self.on_sample)

    def _reset_collision(self) -> None:
        self.t_detect = 0
        self.e_n = np.full(3, math.nan)
        self.contact = np.full(3, math.nan)  # p_C, m NED (NaN: no valid estimate at t_D)
        self.cri = math.nan
        self.yaw = 0.0
        self.margin = 0.0  # m_ζ, m
        self.hold: np.ndarray | None = None  # the hold point, m NED (None: IMU-only / none)
        # what the position setpoint follows to it: m, m/s NED, rad (_advance_reference)
        self.reference, self.reference_v = np.zeros(3), np.zeros(3)
        self.reference_yaw = 0.0
        self._last_time: int | None = None
        self._started = 0  # µs: the hand-back's start

    @property
    def active(self) -> bool:
        """True while the hand-back flies (its setpoints replace the benign stream)."""
        return self.phase is Phase.HANDBACK

    # ----- events -------------------------------------------------------------------------
    def on_position(self, m: PositionEstimate) -> None:
        if np.all(np.isfinite(m.position)) and np.all(np.isfinite(m.velocity)):
            self._position = m

    def position_at(self, t_usec: int) -> np.ndarray | None:
        """The position estimate (m NED) extrapolated to ``t_usec`` with its velocity, or None
        when there is none within ``position_timeout`` (not valid)."""
        m = self._position
        if m is None:
            return None
        age = (t_usec - m.time_usec) * 1e-6
        if abs(age) > self.p.position_timeout:
            return None
        return m.position + m.velocity * age

    def on_detected(self, d: CollisionDetected) -> None:
        if self.phase is Phase.HANDBACK:
            self._say(d.time_usec, Phase.HELD, "CRP: hand-back interrupted by a new collision",
                      severity=4)  # fmt: skip
        self.phase = None
        self._pending = False
        self._reset_collision()
        self.t_detect, self.e_n = d.time_usec, _horizontal(d.wall_normal)
        p = self.position_at(d.time_usec)
        if p is not None:
            self.contact = p
        self.margin = 0.0
        if self._last is not None:
            self.yaw = yaw_of(self._last.q)
            b_z = -self._last.thrust_axis  # the body z axis at t_D, NED
            c = min(1.0, abs(float(b_z @ self.e_n))) if np.all(np.isfinite(self.e_n)) else 0.0
            self.margin = max(0.0, self.p.reach - self.p.reach_min * math.sqrt(1.0 - c * c))
        self.away.reset(self._last, self.e_n)
        self._tracking = True

    def on_characterized(self, c: Characterized) -> None:
        self.cri = c.cri

    def on_recovered(self, how: Phase) -> None:
        if how is Phase.RECOVERED:
            self._pending = True  # the hand-back is a phase after "recovered": next sample
            return
        # aborted: no hold point (the vehicle may not be upright, or cannot be commanded)
        self._tracking = False
        t = self._last.time_usec if self._last is not None else self.t_detect
        self._report(t, how)
        self.bus.publish(topics.MODE, ModeRequest(t, self._policy_mode()))

    def abort(self, t: int, text: str) -> None:
        """End a hand-back under way now (the vehicle landed or disarmed): no more setpoints."""
        if self.phase is Phase.HANDBACK or self._pending:
            self._pending, self._tracking = False, False
            self._say(t, Phase.HELD, text, severity=2)

    # ----- per sample ---------------------------------------------------------------------
    def on_sample(self, s: Sample) -> None:
        last, self._last = self._last, s
        if self._tracking and last is not None:
            self.away.update(s)
        if self._pending:
            self._pending = False
            self._start(s)
        elif self.phase is Phase.HANDBACK:
            self._fly(s)

    def _start(self, s: Sample) -> None:
        t = s.time_usec
        self._started = t
        p = self.position_at(t)
        d = self.p.hold_distance
        if d <= 0.0 or not np.all(np.isfinite(self.e_n)):
            self._report(t, Phase.RECOVERED)
            self._hand_over(t, "CRP: handed back (no hold distance)")
            return
        if p is not None and np.all(np.isfinite(self.contact)):
            v = self._position.velocity if self._position is not None else np.zeros(3)
            # the reference starts where the vehicle is, with its velocity but none toward the
            # wall: the autopilot brakes that at once (at its own acceleration limit); braking
            # the rest at once as well asks for a tilt step the re-armed detector takes for a
            # wall (and its ê_N is then wrong). Where that velocity would stop it, braking at
            # approach_accel, is where it holds (not flown back), if far enough off the wall.
            v = v - min(0.0, float(v @ self.e_n)) * self.e_n
            stop = p + _stopping(v, self.p.approach_accel)
            off = float((stop - self.contact) @ self.e_n)
            self.hold = stop + max(0.0, d + self.margin - off) * self.e_n
            self.reference, self.reference_v = p.copy(), v
            self.reference_yaw = yaw_of(s.q)  # kept: turning near the wall swings a bumper in
            self._say(t, Phase.HANDBACK, f"CRP: hand-back, holding {max(d + self.margin, off):.2f}"
                      " m off the contact (position estimate)")  # fmt: skip
            self._report(t, Phase.RECOVERED)
            self.bus.publish(topics.MODE, ModeRequest(t, "guided"))
        else:
            self._say(t, Phase.HANDBACK, f"CRP: no position estimate, hand-back {d:.2f} m off "
                      "the wall from the IMU alone", severity=4)  # fmt: skip
            self._report(t, Phase.RECOVERED)
        self._fly(s)

    def _fly(self, s: Sample) -> None:
        t = s.time_usec
        elapsed = (t - self._started) * 1e-6
        if self.hold is not None:
            m = self._position
            p = self.position_at(t)
            if p is not None and m is not None:
                near = float(np.linalg.norm(p - self.hold)) < self.p.arrive_tolerance
                if near and float(np.linalg.norm(m.velocity)) < self.p.arrive_speed:
                    self._hand_over(t, "CRP: at the hold point, handed back")
                    return
            if elapsed > self.p.handback_timeout:
                self._hand_over(t, f"CRP: hold point not reached in {self.p.handback_timeout:g} "
                                "s, handed back", severity=4)  # fmt: skip
                return
            self._advance_reference(s)
            self.bus.publish(topics.POSITION_SETPOINT, PositionSetpoint(
                t, self.reference.copy(), self.reference_v.copy(), self.reference_yaw,
                self.hold))  # fmt: skip
            return
        # IMU-only: tilted toward ê_N until surely hold_distance off (crp_onboard.away)
        if self.away.x >= self.p.hold_distance:
            self._hand_over(t, f"CRP: {self.away.x:.2f} m off the wall (IMU), handed back")
            return
        if elapsed > self.p.fallback_timeout:
            self._hand_over(t, f"CRP: {self.away.x:.2f} m off the wall by the IMU after "
                            f"{self.p.fallback_timeout:g} s, handed back", severity=4)  # fmt: skip
            return
        tilt = self.p.fallback_tilt
        f = G * math.tan(tilt) * self.e_n - GRAVITY_NED
        thrust = min(self.r.max_thrust, self.r.hover_thrust / math.cos(tilt))
        q = attitude_with_thrust_along(f, self.yaw)
        self.bus.publish(topics.SETPOINT, AttitudeSetpoint(t, q, None, thrust, recovery=True))

    def _advance_reference(self, s: Sample) -> None:
        """One sample of the reference the position setpoint follows: from where the vehicle
        was (and its velocity) to the hold point, its velocity turned toward the braking curve
        v = min(approach_speed, √(2 a d)) at no more than a = approach_accel, horizontally and
        vertically apart. A setpoint that
        starts where the vehicle is asks the autopilot for no sudden acceleration (a step to
        the hold point would: the collision detector, re-armed, takes that for a wall)."""
        dt = 1.0 / 200.0
        if self._last_time is not None and s.time_usec > self._last_time:
            dt = (s.time_usec - self._last_time) * 1e-6
        self._last_time = s.time_usec
        a_max, v_max = self.p.approach_accel, self.p.approach_speed
        # horizontally and vertically apart: a vehicle still falling fast is not held back
        # from leaving the wall while the reference brakes its fall
        for axes in (slice(0, 2), slice(2, 3)):
            to_go = self.hold[axes] - self.reference[axes]
            dist = float(np.linalg.norm(to_go))
            speed = min(v_max, math.sqrt(2.0 * a_max * dist))
            v_des = to_go * (speed / dist) if dist > 1e-9 else np.zeros_like(to_go)
            dv = v_des - self.reference_v[axes]
            step = float(np.linalg.norm(dv))
            if step > a_max * dt:
                dv *= a_max * dt / step
            v = self.reference_v[axes] + dv
            if dist < 1e-3 and float(np.linalg.norm(v)) < a_max * dt:
                self.reference[axes], v = self.hold[axes], np.zeros_like(to_go)
            self.reference_v[axes] = v
            self.reference[axes] = self.reference[axes] + v * dt

    def _hand_over(self, t: int, text: str, severity: int = 6) -> None:
        self._tracking = False
        self._say(t, Phase.HELD, text, severity)
        self.bus.publish(topics.MODE, ModeRequest(t, self._policy_mode()))

    def _policy_mode(self) -> str:
        """The mode request of the policy (``crp_onboard.messages.ModeRequest``)."""
        if self.p.policy == "hold":
            return self.r.handback_mode
        return self.p.policy

    def _say(self, t: int, phase: Phase, text: str, severity: int = 6) -> None:
        self.phase = phase
        self.bus.publish(topics.PHASE, PhaseChange(t, phase, text, severity))

    def _report(self, t: int, how: Phase) -> None:
        hold = self.hold if self.hold is not None else np.array(_NAN3)
        self.bus.publish(topics.COLLISION_REPORT, CollisionReport(
            t, self.t_detect, self.contact.copy(), self.e_n.copy(), self.cri, how,
            hold.copy(), self.p.policy))  # fmt: skip


def _stopping(v: np.ndarray, a: float) -> np.ndarray:
    """How far (m) velocity ``v`` (m/s NED) carries a reference braking at ``a`` (m/s²),
    horizontally and vertically apart (as it flies: :meth:`HandBack._advance_reference`)."""
    out = np.zeros(3)
    for axes in (slice(0, 2), slice(2, 3)):
        out[axes] = v[axes] * float(np.linalg.norm(v[axes])) / (2.0 * a)
    return out


def _horizontal(e_n) -> np.ndarray:
    """ê_N with its vertical part dropped, unit (NaN if it has no horizontal part)."""
    e = np.array([float(e_n[0]), float(e_n[1]), 0.0])
    n = math.hypot(e[0], e[1])
    return e / n if n > 1e-9 and math.isfinite(n) else np.full(3, math.nan)
