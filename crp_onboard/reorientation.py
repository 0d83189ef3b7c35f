"""Re-orientation Control (thesis §5.4, §5.6.1): from the CRI back to upright flight.

The thesis summarizes Dicker's phase; what it fixes is used as written, the rest is ours:

- a_ref = 0.75 g · CRI · ê_N if CRI ≥ 0, else 0                                       (5.9)
- stage 1 points the thrust along a_ref − g (NED, g = +g e_Z↓): the attitude whose body −z is
  along f = a_ref − g, heading kept, collective thrust m‖f‖ (normalized: hover · ‖f‖/g), so the
  vertical component still carries the weight;
- stage 2 brings the vehicle upright (thrust straight up, heading kept, hover thrust over the
  cosine of the tilt: the vertical share carries the weight, see :meth:`upright_thrust`).

Setpoints are SET_ATTITUDE_TARGET with thrust, either attitudes (``setpoint_kind = "attitude"``,
the default: PX4's attitude controller turns them into body rates) or FRD body rates
(``"rates"``: ω = k · e_R, the rotation vector from the current to the desired attitude times
``rate_gain``, limited to ``max_rate``), the desired body angular velocities the thesis's
phase 3 hands to the rate controller.

Completion (ours, after Dicker's recovery simulation, see ../shared/thesis-notes.md): stage 1
ends when the thrust axis is within ``stage1_tolerance`` of f; stage 2 ends (recovered) when the
tilt has stayed within ``upright_tolerance`` and every body rate below ``rate_tolerance`` for
``settle_time``; then the hand-back (``crp_onboard.handback``) gives control back to the
autopilot at a hold point off the wall. If recovery has not completed
``timeout`` s after t_D the pipeline aborts and hands back all the same (the thesis counts a
recovery not done within 3 s as failed). Without characterization (the thesis's comparison)
stage 1 is skipped and stage 2 starts at detection.
"""

from __future__ import annotations

import math

import numpy as np

from crp_onboard import topics
from crp_onboard.away import AwayFromWall
from crp_onboard.bus import Bus
from crp_onboard.frames import (
    GRAVITY_NED,
    G,
    attitude_error,
    attitude_with_thrust_along,
    from_euler,
    yaw_of,
)
from crp_onboard.messages import (
    FINISHED,
    RECOVERING,
    AttitudeSetpoint,
    Characterized,
    CollisionDetected,
    ModeRequest,
    Phase,
    PhaseChange,
    Sample,
)
from crp_onboard.params import ReorientationParams
from crp_onboard.release import RELEASE, into_wall
from crp_onboard.release import state as pinned_state
from crp_onboard.vertical import VerticalVelocity


def reference_acceleration(cri: float, e_n, gain: float = 0.75) -> np.ndarray:
    """a_ref (NED, m/s²) by (5.9)."""
    if cri >= 0.0:
        return gain * G * cri * np.asarray(e_n, dtype=float)
    return np.zeros(3)


class ReorientationControl:
    """Subscribes to ``sample``, ``collision_detected`` and ``characterized``; publishes
    ``setpoint`` every sample (the benign stream while idle), ``phase`` changes, ``mode``
    requests and ``recovered`` (which clears the detection flag)."""

    def __init__(self, bus: Bus, params: ReorientationParams, characterization: bool = True,
                 imu_position=(0.019, 0.0081, -0.048)):  # fmt: skip
        self.bus = bus
        self.p = params
        self.characterization = characterization
        self.phase = Phase.IDLE
        self.t_detect = 0
        self.yaw = 0.0  # rad: the heading to keep, the last one before the collision
        self._level = from_euler(0.0, 0.0, 0.0)  # the upright attitude at that heading
        self.e_n = np.full(3, np.nan)
        self.f_stage1 = -GRAVITY_NED
        self._samples = 0
        self._last: Sample | None = None  # the sample being processed
        self._upright_since: int | None = None  # µs: since when the stage-2 criteria hold
        self._righted = False  # upright and steady once since t_D: the away tilt may start
        self.v_z = VerticalVelocity(imu_position)  # fall since t_D, for vertical damping
        # how far surely off the wall since t_D (crp_onboard.away)
        self.away = AwayFromWall(imu_position, params.away_contact_g, params.away_rebound)
        bus.subscribe(topics.COLLISION_DETECTED, self.on_detected)
        bus.subscribe(topics.CHARACTERIZED, self.on_characterized)
        bus.subscribe(topics.SAMPLE, self.on_sample)

    # ----- events -------------------------------------------------------------------------
    def _enter(self, t: int, phase: Phase, text: str, severity: int = 6) -> None:
        self.phase = phase
        self.bus.publish(topics.PHASE, PhaseChange(t, phase, text, severity))

    def on_detected(self, d: CollisionDetected) -> None:
        if self.phase in RECOVERING:
            return
        self._upright_since = None
        self._righted = False
        self.v_z.reset(self._last)
        self.away.reset(self._last, d.wall_normal)
        # the heading to keep: the sample's under way, the last before the collision (taken
        # here, once, rather than from every idle sample); level at it, the same array for
        # every setpoint of the recovery (read-only)
        self.yaw = yaw_of(self._last.q) if self._last is not None else 0.0
        self._level = from_euler(0.0, 0.0, self.yaw)
        self._level.flags.writeable = False
        self.t_detect, self.e_n = d.time_usec, d.wall_normal
        self._enter(d.time_usec, Phase.IDENTIFIED,
                    f"CRP: collision, e_N {d.wall_normal[0]:+.2f} {d.wall_normal[1]:+.2f}",
                    severity=4)  # fmt: skip
        self.bus.publish(topics.MODE, ModeRequest(d.time_usec, "offboard"))
        if not self.characterization:
            self._enter(d.time_usec, Phase.REORIENT_UPRIGHT, "CRP: upright (no characterization)")
            self._control(self._last)

    def on_characterized(self, c: Characterized) -> None:
        if self.phase != Phase.IDENTIFIED:
            return
        self._enter(c.time_usec, Phase.CHARACTERIZED, f"CRP: CRI {c.cri:+.2f}")
        a_ref = reference_acceleration(c.cri, self.e_n, self.p.a_ref_gain)  # (5.9)
        self.f_stage1 = a_ref - GRAVITY_NED
        self._enter(c.time_usec, Phase.REORIENT_THRUST, "CRP: stage 1, thrust along a_ref - g")
        self._control(self._last)  # engage in this very sample: the response time counts

    # ----- per sample ---------------------------------------------------------------------
    def on_sample(self, s: Sample) -> None:
        self._samples += 1
        gap = s.time_usec - self._last.time_usec if self._last is not None else 0
        self._last = s
        t = s.time_usec
        if self.phase in RECOVERING and gap > self.p.stale_after * 1e6:
            # Samples stopped mid-recovery: the state it was steering on is stale. Stop, and
            # ask for the hand-back mode (PX4's offboard timeout may already have acted).
            self._finish(t, Phase.ABORTED, f"CRP: aborted, no IMU for {gap / 1000:.0f} ms",
                         severity=2)  # fmt: skip
            return
        if self.phase in FINISHED or self.phase in (Phase.IDLE, Phase.IDENTIFIED):
            # The benign stream: PX4 enters offboard only with live setpoints, so they flow
            # before any collision (from the first sample on); they hold the current attitude
            # at hover thrust, and are acted on only between detection and the first recovery
            # setpoint, while characterization is under way.
            if self.phase == Phase.IDENTIFIED or (self._samples - 1) % self.p.benign_every == 0:
                benign = AttitudeSetpoint(t, s.q, None, self.p.hover_thrust, recovery=False)
                self.bus.publish(topics.SETPOINT, benign)
            return
        self._control(s)

    def _control(self, s: Sample) -> None:
        """The recovery setpoint of one sample (or the end of a stage)."""
        t = s.time_usec
        self.v_z.update(s)
        if self.p.away_distance > 0.0:  # the away stage's estimate, only when it is on
            self.away.update(s)
        if (t - self.t_detect) * 1e-6 > self.p.timeout:
            self._finish(t, Phase.ABORTED, f"CRP: aborted, not upright {self.p.timeout:g} s after "
                         "detection", severity=2)  # fmt: skip
            return
        if self.p.law == "release":
            pinned = pinned_state(s.q, s.gyro, self.e_n, self.p.pinned_angle, self.p.arrest_rate,
                                  s.rotation)  # fmt: skip
            if pinned == RELEASE:
                # let go (crp_onboard.release): no thrust, and no moment asked of the rate loop
                self._upright_since = None
                self.bus.publish(topics.SETPOINT, AttitudeSetpoint(t, None, np.array(s.gyro, float),
                                                              0.0, recovery=True))  # fmt: skip
                return
        if self.phase == Phase.REORIENT_THRUST:
            f = self.f_stage1
            error = math.acos(max(-1.0, min(1.0, float(s.thrust_axis @ f) / math.hypot(*f))))
            if error < self.p.stage1_tolerance:
                self._enter(t, Phase.REORIENT_UPRIGHT, "CRP: stage 2, upright")
            else:
                q_d = attitude_with_thrust_along(f, self.yaw)
                thrust = min(self.p.max_thrust, self.p.hover_thrust * math.hypot(*f) / G)
                self._publish(s, q_d, self._unpin(s, thrust))
                return
        # stage 2: upright
        tilt = math.acos(max(-1.0, min(1.0, s.rotation[2][2])))  # R_zz = thrust axis · up
        # roll and pitch rates only: a yaw spin left by the impact does not stop a vehicle that
        # is upright from flying (and PX4's yaw loop, the weakest, takes longest to end it)
        p_rate, q_rate, _ = s.gyro.tolist() if isinstance(s.gyro, np.ndarray) else s.gyro
        steady = max(abs(p_rate), abs(q_rate)) < self.p.rate_tolerance
        # and off the wall: the horizontal acceleration (5.1) back below (5.2)'s threshold, so a
        # vehicle still upright and slow at the instant of impact is not taken as recovered
        a_hat = s.accel_ned  # (5.1)
        free = math.hypot(a_hat[0], a_hat[1]) < self.p.contact_free_g * G
        # and, with the release law, surely off the wall by away_distance (crp_onboard.away)
        away = self._away_needed()
        upright = tilt < self.p.upright_tolerance and steady and free
        self._righted = self._righted or upright
        if not (upright and away is None):
            self._upright_since = None
        elif self._upright_since is None:
            self._upright_since = t
        # Upright and steady for settle_time, not for one sample: at the instant of impact a
        # vehicle is often still upright and slow, a moment before the contact turns it.
        if self._upright_since is not None and t - self._upright_since >= self.p.settle_time * 1e6:
            recovery_ms = (t - self.t_detect) / 1000.0
            self._finish(t, Phase.RECOVERED, f"CRP: recovered {recovery_ms:.0f} ms after detection")
            return
        if away is None or not self._righted:
            q_d = self._level
        else:  # upright plus away_tilt toward ê_N: the horizontal thrust takes it off the wall.
            # Only once righted: tilting the target from detection slows the righting itself
            # (docs/recovery.md §7, with the true distance: 0.316 → 0.308 s, 0.223 → 0.207 m)
            q_d = attitude_with_thrust_along(away, self.yaw)
        self._publish(s, q_d, self._unpin(s, self.upright_thrust(tilt)))

    def _away_needed(self) -> np.ndarray | None:
        """The thrust direction (NED, along a − g) that moves the vehicle off the wall, while it
        is short of ``away_distance`` (release law); ``None`` once far enough, or when off."""
        if self.p.law != "release" or self.p.away_distance <= 0.0:
            return None
        if self.away.x >= self.p.away_distance or not np.all(np.isfinite(self.e_n)):
            return None
        return G * math.tan(self.p.away_tilt) * np.asarray(self.e_n, float) - GRAVITY_NED

    def _publish(self, s: Sample, q_d: np.ndarray, thrust: float) -> None:
        """The recovery setpoint toward attitude ``q_d``, as an attitude or as body rates."""
        if self.p.setpoint_kind == "rates":
            rates = self.p.rate_gain * attitude_error(s.q, q_d)
            n = math.hypot(*rates)
            if n > self.p.max_rate:
                rates *= self.p.max_rate / n
            sp = AttitudeSetpoint(s.time_usec, None, rates, thrust, recovery=True)
        else:
            sp = AttitudeSetpoint(s.time_usec, q_d, None, thrust, recovery=True)
        self.bus.publish(topics.SETPOINT, sp)

    def upright_thrust(self, tilt: float) -> float:
        """Stage-2 thrust: hover thrust over cos(tilt), so that the weight stays carried while
        the vehicle rights itself, up to ``max_thrust``; beyond 60° of tilt (and upside down)
        just hover thrust, which then mostly turns the vehicle rather than lifting it."""
        c = math.cos(tilt)
        thrust = self.p.hover_thrust / c if c > 0.5 else self.p.hover_thrust
        return min(self.p.max_thrust, thrust)

    def _damped(self, thrust: float) -> float:
        if self.p.law == "thesis":
            return min(self.p.max_thrust, thrust)
        """Thrust scaled by (g + k v_Z)/g: more while falling, less while climbing (ours; the
        thesis does not stabilize vertical velocity), within [0.5, 1.5] of the undamped."""
        scale = 1.0 + self.p.vertical_damping * self.v_z.v / G
        return min(self.p.max_thrust, thrust * min(1.5, max(0.5, scale)))

    def _unpin(self, s: Sample, thrust: float) -> float:
        if self.p.law == "thesis":
            return min(self.p.max_thrust, thrust)  # §5.4 as printed: no additions of ours
        if self.p.law == "release":
            return self._damped(thrust)  # the pinned case is crp_onboard.release's
        return self._pinned_thrust(s, thrust)

    def _pinned_thrust(self, s: Sample, thrust: float) -> float:
        """Less thrust while the thrust axis points into the wall (more than ``pinned_angle``
        from ê_N's opposite... i.e. within it of −ê_N): pressed flat against the wall, thrust
        only adds normal force and friction, and the attitude loop cannot turn the vehicle
        (the thesis's "stuck" cases of Figure 5–13, ζ > 28°)."""
        if into_wall(s.q, self.e_n, s.rotation) > math.cos(self.p.pinned_angle):
            return self.p.pinned_thrust * self.p.hover_thrust
        return self._damped(thrust)

    def abort(self, t: int, text: str) -> None:
        """End a recovery now and hand back (the vehicle landed or disarmed under it)."""
        if self.phase in RECOVERING:
            self._finish(t, Phase.ABORTED, text, severity=2)

    def _finish(self, t: int, phase: Phase, text: str, severity: int = 6) -> None:
        # which mode the autopilot flies next, and where, is the hand-back's
        # (crp_onboard.handback), on ``recovered``
        self._enter(t, phase, text, severity)
        self.bus.publish(topics.RECOVERED, phase)
