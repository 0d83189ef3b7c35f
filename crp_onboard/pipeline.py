"""The Collision Recovery Pipeline (thesis Figure 5–1) wired on one bus, a sample at a time.

This is the whole flight code without I/O: the companion process (``bridge.onboard``) feeds it
the paired MAVLink samples and sends what it returns; a Monte Carlo campaign feeds it simulated
samples directly. Both get the same outputs for the same samples.

Collision detection is gated here, not in the detector: the identification node receives its
samples on ``detection_sample``, which :meth:`Pipeline.step` publishes only while
:attr:`Pipeline.detection_armed` is set (the onboard process sets it from the vehicle's state
and the streams' health, ``crp_onboard.vehicle_state``; a simulated campaign leaves it set).
While it is clear the detector only observes (:meth:`CollisionIdentification.observe`): it
keeps learning the recent mean and the vehicle's noise, so that it meets the take-off settled,
but it cannot flag. Every other node keeps its per-sample state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.characterization import CollisionCharacterization
from crp_onboard.fuzzy import from_dict
from crp_onboard.handback import HandBack
from crp_onboard.identification import CollisionIdentification
from crp_onboard.messages import (
    FINISHED,
    AttitudeSetpoint,
    Characterized,
    CollisionDetected,
    CollisionReport,
    DetectionFlag,
    ModeRequest,
    PhaseChange,
    PositionEstimate,
    PositionSetpoint,
    Sample,
    Status,
)
from crp_onboard.params import PipelineParams, load_params, range_of
from crp_onboard.reorientation import ReorientationControl


@dataclass(slots=True)
class StepOutput:
    """Everything one sample produced."""

    status: Status
    setpoint: AttitudeSetpoint | None = None
    phases: list[PhaseChange] = field(default_factory=list)
    modes: list[ModeRequest] = field(default_factory=list)
    detected: CollisionDetected | None = None
    characterized: Characterized | None = None
    position_setpoint: PositionSetpoint | None = None  # the hand-back's hold point
    report: CollisionReport | None = None  # a collision's report, at its recovery's end


class Pipeline:
    """Identification → Characterization → Re-orientation → Hand-back, each a node on one
    :class:`Bus`. The autopilot's position estimate comes in apart (:meth:`position`): only the
    hand-back uses it."""

    def __init__(self, params: PipelineParams | None = None, keep_log: bool = False):
        self.params = params if params is not None else load_params()
        p = self.params
        self.bus = Bus(keep_log=keep_log)
        self.identification = CollisionIdentification(
            self.bus.remapped({topics.SAMPLE: topics.DETECTION_SAMPLE}), p.identification
        )
        self.detection_armed = True
        self.fuzzy = from_dict(p.fuzzy)
        self.characterization = (
            CollisionCharacterization(self.bus, p.characterization, self.fuzzy)
            if p.characterization.enabled
            else None
        )
        self.reorientation = ReorientationControl(
            self.bus, p.reorientation, characterization=p.characterization.enabled,
            imu_position=p.identification.imu_position,
        )  # fmt: skip
        self.handback = HandBack(self.bus, p.handback, p.reorientation,
                                 imu_position=p.identification.imu_position)  # fmt: skip
        self.bus.subscribe(topics.RECOVERED, self.identification.clear)
        self.status = Status()
        # What one step returns is collected as the pipeline's own subscriptions, in bus order.
        self._out = StepOutput(status=self.status)
        self.bus.subscribe(topics.SETPOINT, self._on_setpoint)
        self.bus.subscribe(topics.PHASE, self._on_phase)
        self.bus.subscribe(topics.MODE, self._on_mode)
        self.bus.subscribe(topics.COLLISION_DETECTED, self._on_detected)
        self.bus.subscribe(topics.CHARACTERIZED, self._on_characterized)
        self.bus.subscribe(topics.DETECTION_FLAG, self._on_flag)
        self.bus.subscribe(topics.POSITION_SETPOINT, self._on_position_setpoint)
        self.bus.subscribe(topics.COLLISION_REPORT, self._on_report)

    @property
    def hover_thrust(self) -> float:
        """The normalized thrust that hovers (the autopilot's MPC_THR_HOVER or MOT_THST_HOVER)."""
        return self.reorientation.p.hover_thrust

    @hover_thrust.setter
    def hover_thrust(self, value: float) -> None:
        lo, hi = range_of("hover_thrust")
        if not lo <= value <= hi:
            raise ValueError(f"hover thrust {value}: allowed [{lo}, {hi}]")
        self.reorientation.p.hover_thrust = value

    def _on_setpoint(self, m: AttitudeSetpoint) -> None:
        if m.recovery or not self.handback.active:  # the hand-back's replace the benign stream
            self._out.setpoint = m

    def _on_position_setpoint(self, m: PositionSetpoint) -> None:
        self._out.position_setpoint = m

    def _on_report(self, m: CollisionReport) -> None:
        self._out.report = m

    def _on_phase(self, m: PhaseChange) -> None:
        self._out.phases.append(m)

    def _on_mode(self, m: ModeRequest) -> None:
        self._out.modes.append(m)

    def _on_detected(self, m: CollisionDetected) -> None:
        self._out.detected = m
        self.status.wall_normal = m.wall_normal

    def _on_characterized(self, m: Characterized) -> None:
        self._out.characterized = m
        self.status.cri = m.cri

    def _on_flag(self, m: DetectionFlag) -> None:
        self.status.collision = m.collision

    def position(self, m: PositionEstimate) -> None:
        """The autopilot's position estimate (LOCAL_POSITION_NED), whenever one arrives; nothing
        is sent on it (the hand-back reads the newest on its samples)."""
        self.bus.publish(topics.POSITION, m)
        self.bus.spin()

    def step(self, sample: Sample, abort: str | None = None) -> StepOutput:
        """Run every node on one sample; returns what it produced, in bus order. ``abort``
        (a reason) ends a recovery or hand-back under way first: the vehicle can no longer be
        commanded."""
        if abort is not None:
            self.reorientation.abort(sample.time_usec, abort)
            self.handback.abort(sample.time_usec, abort)
        self.bus.publish(topics.SAMPLE, sample)
        if self.detection_armed:
            self.bus.publish(topics.DETECTION_SAMPLE, sample)
        else:
            self.identification.observe(sample)
        out = self._out = StepOutput(status=self.status)
        self.bus.spin()
        st = self.status
        st.time_usec = sample.time_usec
        st.phase = self.reorientation.phase
        if self.handback.phase is not None:  # after RECOVERED: HANDBACK, then HELD
            st.phase = self.handback.phase
        out.status = Status(st.time_usec, st.collision, st.cri, st.wall_normal.copy(), st.phase)
        if st.phase in FINISHED and out.phases:
            # The collision is over: the next status starts clean (the phase says how it ended).
            st.cri, st.wall_normal = math.nan, np.full(3, np.nan)
        return out
