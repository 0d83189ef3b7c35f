"""The pipeline's topics, declared once: each with its message type and what it carries.

The equivalent of PX4's ``msg/`` definitions for the in-process bus (:mod:`crp_onboard.bus`).
Nodes subscribe and publish these objects, never names typed where they are used, so a topic's
name, type and meaning live here only; the bus checks that every message published has its
topic's type. Times are the autopilot's ``time_usec`` of the sample that caused the message.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

from crp_onboard.messages import (
    AttitudeSetpoint,
    Characterized,
    CollisionDetected,
    CollisionReport,
    DetectionFlag,
    ModeRequest,
    Phase,
    PhaseChange,
    PositionEstimate,
    PositionSetpoint,
    Sample,
)

M = TypeVar("M")


@dataclass(frozen=True, eq=False)  # compared and hashed by identity: one object per topic
class Topic(Generic[M]):
    name: str
    message: type[M]
    description: str

    def __repr__(self) -> str:
        return f"Topic({self.name})"


SAMPLE: Topic[Sample] = Topic(
    "sample", Sample, "every paired IMU + attitude sample (200 Hz), FRD body, q̂ body → NED"
)
DETECTION_SAMPLE: Topic[Sample] = Topic(
    "detection_sample",
    Sample,
    "the samples the detector may flag on: SAMPLE while detection is armed (vehicle state "
    "and stream health allow it)",
)
DETECTION_FLAG: Topic[DetectionFlag] = Topic(
    "detection_flag", DetectionFlag, "the collision flag (5.2) and ‖â_xy‖, every detection sample"
)
COLLISION_DETECTED: Topic[CollisionDetected] = Topic(
    "collision_detected", CollisionDetected, "t_D and the wall normal ê_N (5.3), once a collision"
)
CHARACTERIZED: Topic[Characterized] = Topic(
    "characterized", Characterized, "the four indicators of Table 5–1 and the CRI, once a collision"
)
SETPOINT: Topic[AttitudeSetpoint] = Topic(
    "setpoint", AttitudeSetpoint, "the attitude or body-rate setpoint to send (5.9)"
)
PHASE: Topic[PhaseChange] = Topic("phase", PhaseChange, "each change of the pipeline's phase")
MODE: Topic[ModeRequest] = Topic(
    "mode", ModeRequest, "a flight-mode request: take control (offboard) or hand it back"
)
RECOVERED: Topic[Phase] = Topic(
    "recovered", Phase, "how a recovery ended (RECOVERED or ABORTED): detection re-arms"
)
POSITION: Topic[PositionEstimate] = Topic(
    "position", PositionEstimate, "the autopilot's position estimate (LOCAL_POSITION_NED), NED"
)
POSITION_SETPOINT: Topic[PositionSetpoint] = Topic(
    "position_setpoint", PositionSetpoint, "the hand-back's hold point to fly (NED, heading)"
)
COLLISION_REPORT: Topic[CollisionReport] = Topic(
    "collision_report", CollisionReport, "a collision for the ground station, once, at its end"
)

TOPICS: tuple[Topic, ...] = (
    SAMPLE,
    DETECTION_SAMPLE,
    DETECTION_FLAG,
    COLLISION_DETECTED,
    CHARACTERIZED,
    SETPOINT,
    PHASE,
    MODE,
    RECOVERED,
    POSITION,
    POSITION_SETPOINT,
    COLLISION_REPORT,
)
