"""The hand-back after a recovery (crp_onboard.handback): the hold point off the wall from the
autopilot's position estimate, the IMU-only fallback, the post-collision policy and the report;
as a node on its own bus, through the companion's MAVLink, and flown by the SITL."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from bridge.companion import OnboardCore, OnboardOptions
from bridge.companion.modes import ModeHandshake
from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.frames import G, from_euler, rotate
from crp_onboard.handback import HandBack
from crp_onboard.messages import (
    AttitudeSetpoint,
    Characterized,
    CollisionDetected,
    Indicators,
    ModeRequest,
    Phase,
    PositionEstimate,
    PositionSetpoint,
    Sample,
)
from crp_onboard.params import HandbackParams, ReorientationParams, VehicleParams, load_params
from crp_onboard.vehicle_state import ARDUCOPTER_NUMBERS, VehicleState

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
AT_REST = np.array([0.0, 0.0, -G])
E_N = np.array([-1.0, 0.0, 0.0])  # the thesis's wall at X = d: away from it is −X


def _sample(k: int, q=LEVEL, accel=AT_REST) -> Sample:
    return Sample(k * 5000, np.asarray(accel, float), np.zeros(3), np.asarray(q, float))


def _position(k: int, p, v=(0.0, 0.0, 0.0)) -> PositionEstimate:
    return PositionEstimate(k * 5000, np.asarray(p, float), np.asarray(v, float))


class _Node:
    """A HandBack on its own bus, with everything it publishes collected."""

    def __init__(self, **params):
        self.bus = Bus()
        self.node = HandBack(self.bus, HandbackParams(**params), ReorientationParams())
        kept = (topics.POSITION_SETPOINT, topics.SETPOINT, topics.MODE, topics.PHASE,
                topics.COLLISION_REPORT)  # fmt: skip
        self.got: dict = {t: [] for t in kept}
        for topic, out in self.got.items():
            self.bus.subscribe(topic, out.append)

    def send(self, topic, msg) -> None:
        self.bus.publish(topic, msg)
        self.bus.spin()

    def collide(self, k: int, p_contact, q=LEVEL, cri=0.3) -> None:
        self.send(topics.SAMPLE, _sample(k, q))
        self.send(topics.POSITION, _position(k, p_contact))
        self.send(topics.COLLISION_DETECTED, CollisionDetected(k * 5000, E_N, np.zeros(3),
                                                               np.zeros(3)))  # fmt: skip
        self.send(topics.CHARACTERIZED, Characterized(k * 5000, cri, Indicators(0, 0, 0, 0)))

    def modes(self) -> list[str]:
        return [m.mode for m in self.got[topics.MODE]]


def test_the_hold_point_is_hold_distance_off_the_contact_along_the_wall_normal():
    """Level at the contact: the hold point is hold_distance + (reach − reach_min) off p_C along
    ê_N (any heading's bumpers clear the wall by hold_distance), at the altitude the vehicle is
    at, wherever it drifted back to (toward the wall here). The position setpoint is a reference
    that starts where the vehicle is, with none of its velocity toward the wall, and leads to the
    point; there and slow, the policy's mode (Hold)."""
    n = _Node(hold_distance=0.15, reach=0.32, reach_min=0.26)
    p_c = np.array([1.20, 0.30, -2.00])
    n.collide(10, p_c)
    for k in range(11, 60):  # recovering: the vehicle bounces off and drifts back to 2 cm
        n.send(topics.SAMPLE, _sample(k))
    p = p_c + np.array([-0.02, 0.05, 0.10])
    n.send(topics.POSITION, _position(60, p, v=(0.4, -0.3, 0.0)))  # 0.4 m/s toward the wall
    n.send(topics.RECOVERED, Phase.RECOVERED)
    assert n.node.phase is None  # the recovery's own sample stays RECOVERED
    n.send(topics.SAMPLE, _sample(60))
    assert n.node.phase is Phase.HANDBACK
    sp = n.got[topics.POSITION_SETPOINT][-1]
    # where its velocity along the wall stops it at 3 m/s², 0.21 m off the contact
    np.testing.assert_allclose(sp.hold, [1.20 - 0.21, 0.35 - 0.3**2 / 6.0, -1.90], atol=1e-9)
    np.testing.assert_allclose(sp.position, p, atol=2e-3)  # the reference starts where it is
    assert -3.0 / 200.0 <= sp.velocity[0] < 0.0  # braked, then toward the point at 3 m/s²
    assert sp.velocity[1] == pytest.approx(-0.3, abs=0.01)  # along the wall: kept, then braked
    assert sp.yaw == pytest.approx(0.0)
    assert n.modes() == ["guided"]  # PX4: Offboard (already); ArduCopter: GUIDED
    report = n.got[topics.COLLISION_REPORT][-1]
    np.testing.assert_allclose(report.position, p_c)
    np.testing.assert_allclose(report.hold, sp.hold)
    assert report.cri == pytest.approx(0.3) and report.outcome is Phase.RECOVERED
    # the reference reaches the point at approach_accel and approach_speed, and stops there
    for k in range(61, 400):
        n.send(topics.SAMPLE, _sample(k))
    sp = n.got[topics.POSITION_SETPOINT][-1]
    np.testing.assert_allclose(sp.position, sp.hold, atol=1e-3)
    assert np.linalg.norm(sp.velocity) < 0.02
    speeds = [np.linalg.norm(m.velocity) for m in n.got[topics.POSITION_SETPOINT]]
    assert max(speeds) <= 0.5 + 1e-9
    assert n.node.phase is Phase.HANDBACK  # the vehicle has not come: still flying it
    # there but still moving: not yet; there and slow: handed back
    near = sp.hold + np.array([0.01, 0.0, 0.0])
    n.send(topics.POSITION, _position(400, near, v=(-0.3, 0.0, 0.0)))
    n.send(topics.SAMPLE, _sample(400))
    assert n.node.phase is Phase.HANDBACK
    n.send(topics.POSITION, _position(401, near, v=(-0.05, 0.0, 0.0)))
    n.send(topics.SAMPLE, _sample(401))
    assert n.node.phase is Phase.HELD and n.modes() == ["guided", "hold"]
    count = len(n.got[topics.POSITION_SETPOINT])
    n.send(topics.SAMPLE, _sample(402))
    assert len(n.got[topics.POSITION_SETPOINT]) == count  # handed back: no more setpoints


def test_a_vehicle_already_far_enough_off_is_held_where_it_is_not_flown_back():
    n = _Node(hold_distance=0.15)
    p_c = np.array([1.2, 0.0, -2.0])
    n.collide(10, p_c)
    n.send(topics.POSITION, _position(50, [0.8, 0.1, -1.9]))  # 0.40 m off already
    n.send(topics.RECOVERED, Phase.RECOVERED)
    n.send(topics.SAMPLE, _sample(50))
    np.testing.assert_allclose(n.got[topics.COLLISION_REPORT][-1].hold, [0.8, 0.1, -1.9],
                               atol=1e-9)  # fmt: skip
    assert n.node.phase is Phase.HELD  # there already, at rest: handed back at once


def test_a_tilted_contact_adds_what_the_level_vehicle_reaches_further():
    """Pitched 45° at the contact, the bumpers' extent along ê_N was at least reach_min · cos 45°:
    level, at any heading, at most reach: the difference is added to the hold distance."""
    n = _Node(hold_distance=0.15, reach=0.32, reach_min=0.26)
    q = from_euler(0.0, math.radians(45.0), 0.0)
    p_c = np.array([1.2, 0.0, -2.0])
    n.collide(10, p_c, q=q)
    n.send(topics.POSITION, _position(50, p_c))
    n.send(topics.RECOVERED, Phase.RECOVERED)
    n.send(topics.SAMPLE, _sample(51))
    margin = 0.32 - 0.26 * math.cos(math.radians(45.0))
    assert n.node.margin == pytest.approx(margin)
    hold = n.got[topics.POSITION_SETPOINT][-1].hold
    assert hold[0] == pytest.approx(1.2 - 0.15 - margin)


def test_without_a_valid_position_estimate_the_imu_fallback_tilts_off_the_wall_and_says_so():
    """No LOCAL_POSITION_NED (or one older than position_timeout): attitude setpoints tilted
    fallback_tilt toward ê_N, said at WARNING, until the IMU's lower bound of the distance off
    the wall reaches hold_distance; then the policy's mode."""
    n = _Node(hold_distance=0.15, fallback_tilt=0.25, position_timeout=0.2)
    n.collide(10, [1.2, 0.0, -2.0])  # an estimate at t_D ...
    for k in range(11, 200):  # ... and none since (1 s): not valid at the hand-back
        n.send(topics.SAMPLE, _sample(k))
    n.send(topics.RECOVERED, Phase.RECOVERED)
    n.send(topics.SAMPLE, _sample(200))
    start = n.got[topics.PHASE][-1]
    assert start.phase is Phase.HANDBACK and start.severity == 4
    assert "IMU" in start.text and not n.got[topics.POSITION_SETPOINT]
    sp = n.got[topics.SETPOINT][-1]
    assert isinstance(sp, AttitudeSetpoint) and sp.recovery
    thrust_axis = rotate(sp.q, (0.0, 0.0, -1.0))
    assert math.degrees(math.acos(-thrust_axis[2])) == pytest.approx(14.3, abs=0.1)
    assert thrust_axis[0] < 0.0  # toward −X, off the wall
    # free flight accelerating off the wall at g tan(0.25): ½ a t² = 0.15 m after ~0.27 s
    a = G * math.tan(0.25)
    q_tilt = sp.q
    accel = rotate(np.array([q_tilt[0], -q_tilt[1], -q_tilt[2], -q_tilt[3]]),
                   np.array([-a, 0.0, -G]))  # the specific force, body FRD  # fmt: skip
    k = 201
    while n.node.phase is Phase.HANDBACK and k < 400:
        n.send(topics.SAMPLE, _sample(k, q=q_tilt, accel=accel))
        k += 1
    assert n.node.phase is Phase.HELD and n.modes()[-1] == "hold"
    assert 0.2 < (k - 201) * 0.005 < 0.4
    assert n.node.away.x >= 0.15


@pytest.mark.parametrize("policy, mode", [("hold", "hold"), ("land", "land"), ("rtl", "rtl"),
                                          ("resume", "resume")])  # fmt: skip
def test_the_policy_is_what_the_autopilot_flies_after_the_hand_back(policy, mode):
    n = _Node(hold_distance=0.0, policy=policy)  # no hold point: the policy's mode at once
    n.collide(10, [1.2, 0.0, -2.0])
    n.send(topics.RECOVERED, Phase.RECOVERED)
    n.send(topics.SAMPLE, _sample(11))
    assert n.modes() == [mode] and n.node.phase is Phase.HELD


def test_an_aborted_recovery_gets_the_policy_at_once_and_a_report_without_hold_point():
    n = _Node(policy="land")
    n.collide(10, [1.2, 0.0, -2.0])
    n.send(topics.RECOVERED, Phase.ABORTED)
    assert n.modes() == ["land"]
    report = n.got[topics.COLLISION_REPORT][-1]
    assert report.outcome is Phase.ABORTED and np.all(np.isnan(report.hold))
    n.send(topics.SAMPLE, _sample(11))
    assert not n.got[topics.POSITION_SETPOINT] and n.node.phase is None


def test_a_new_collision_during_the_hand_back_ends_it():
    n = _Node()
    n.collide(10, [1.2, 0.0, -2.0])
    n.send(topics.POSITION, _position(50, [1.19, 0.0, -2.0]))
    n.send(topics.RECOVERED, Phase.RECOVERED)
    n.send(topics.SAMPLE, _sample(51))
    assert n.node.active
    n.collide(52, [1.19, 0.0, -2.0])
    assert not n.node.active and n.node.phase is None
    assert n.got[topics.PHASE][-1].text.endswith("interrupted by a new collision")


# ----- the companion's MAVLink --------------------------------------------------------------
def _handshake(autopilot: int, custom_mode: int) -> tuple[ModeHandshake, VehicleState]:
    from collections import Counter

    core = OnboardCore(load_params(), OnboardOptions(quiet=True))
    v = VehicleState(VehicleParams(), 1, None)
    v.heartbeat(1, 1, mavlink.MAV_TYPE_QUADROTOR, autopilot,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode, 0)  # fmt: skip
    return ModeHandshake(core.mav, v, Counter()), v


PX4_MISSION = (4 << 16) | (4 << 24)


@pytest.mark.parametrize("mode, expected", [("guided", (6, 0)), ("hold", (4, 3)),
                                            ("land", (4, 6)), ("rtl", (4, 5)),
                                            ("resume", (4, 4))])  # fmt: skip
def test_px4_mode_numbers_of_the_hand_back_and_the_policies(mode, expected):
    """PX4 (px4_custom_mode.h): Offboard for the position setpoints; Hold, Land, Return, or the
    mode flown before the takeover (a mission: AUTO.MISSION) for ``resume``."""
    hs, v = _handshake(mavlink.MAV_AUTOPILOT_PX4, PX4_MISSION)
    hs.request("offboard", 0)
    v.custom_mode = 6 << 16  # in Offboard now: the prior mode is still the mission
    msg = hs.request(mode, 1000)
    assert (msg.param2, msg.param3) == expected


@pytest.mark.parametrize("prior, mode, expected", [
    ("AUTO", "guided", "GUIDED"), ("AUTO", "hold", "LOITER"), ("ALT_HOLD", "hold", "ALT_HOLD"),
    ("AUTO", "land", "LAND"), ("AUTO", "rtl", "RTL"), ("AUTO", "resume", "AUTO"),
])  # fmt: skip
def test_ardupilot_mode_numbers_of_the_hand_back_and_the_policies(prior, mode, expected):
    """ArduCopter: GUIDED for the position targets; ``hold`` goes back to the mode flown before
    unless it would fly back into the wall (AUTO: LOITER instead); ``resume`` resumes even AUTO."""
    hs, v = _handshake(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, ARDUCOPTER_NUMBERS[prior])
    hs.request("offboard", 0)
    v.custom_mode = ARDUCOPTER_NUMBERS["GUIDED"]  # during the hand-back
    msg = hs.request(mode, 1000)
    assert msg.param2 == ARDUCOPTER_NUMBERS[expected]


def test_the_companion_sends_the_hold_point_and_the_report():
    """Through OnboardCore's output: SET_POSITION_TARGET_LOCAL_NED (LOCAL_NED; PX4: the reference's
    position, velocity and yaw) to the autopilot, and the report as CRP_COLLISION and a
    STATUSTEXT."""
    from bridge.companion.publisher import POSITION_VELOCITY_YAW
    from crp_onboard.messages import CollisionReport, Status
    from crp_onboard.pipeline import StepOutput

    core = OnboardCore(load_params(), OnboardOptions(quiet=True))
    core.vehicle.heartbeat(1, 1, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                           mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6 << 16, 0)  # fmt: skip
    report = CollisionReport(2_000_000, 1_500_000, np.array([1.2, 0.3, -2.0]), E_N, 0.41,
                             Phase.RECOVERED, np.array([1.05, 0.3, -2.0]), "hold")  # fmt: skip
    out = StepOutput(status=Status(time_usec=2_000_000), report=report,
                     position_setpoint=PositionSetpoint(2_000_000, np.array([1.1, 0.3, -2.0]),
                                                        np.array([-0.2, 0.0, 0.0]), 0.5,
                                                        report.hold),
                     modes=[ModeRequest(2_000_000, "guided")])  # fmt: skip
    sent = core._on_output(out)
    kinds = [m.get_type() for m in sent]
    target = next(m for m in sent if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED")
    assert target.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert target.type_mask == POSITION_VELOCITY_YAW  # PX4: the reference, with velocity
    assert (target.x, target.y, target.z, target.yaw) == pytest.approx((1.1, 0.3, -2.0, 0.5))
    assert (target.vx, target.vy, target.vz) == pytest.approx((-0.2, 0.0, 0.0))
    collision = next(m for m in sent if m.get_type() == "CRP_COLLISION")
    assert collision.time_usec == 1_500_000 and collision.outcome == 5
    assert collision.position == pytest.approx([1.2, 0.3, -2.0])
    assert collision.hold == pytest.approx([1.05, 0.3, -2.0])
    assert collision.cri == pytest.approx(0.41)
    text = "".join(m.text for m in sent if m.get_type() == "STATUSTEXT")
    assert "collision at 1.500 s" in text and "CRI +0.41" in text and "N +1.20" in text
    assert kinds.index("SET_POSITION_TARGET_LOCAL_NED") < kinds.index("COMMAND_LONG")


# ----- flown by the SITL ----------------------------------------------------------------------
def _clearance(server) -> float:
    """The nearest bumper's distance from the wall (m)."""
    return -float(server.sim.contact_state()[:, :, 0].max())


def _fly_experiment(drop_position: bool = False):
    """§4.2.2's experiment (position control into a target inside the wall, 2 m/s at contact),
    with the companion in this process; ``drop_position``: the autopilot has no valid position
    estimate (it sends no LOCAL_POSITION_NED, as PX4 and ArduPilot do then)."""
    from sitl.studies.flight import fly

    received: list = []

    def hook(core, server):
        handle = core.handle

        def handle_without_position(msg):
            if msg.get_type() == "LOCAL_POSITION_NED" and drop_position:
                return []
            out = handle(msg)
            received.extend(out)
            return out

        core.handle = handle_without_position
        hook.core = core

    def until(f):
        st = f.status[-1] if f.status else None
        handed_back = st is not None and st.phase in (Phase.HANDBACK, Phase.HELD)
        if handed_back and not hasattr(until, "t0"):
            until.t0 = st.time_usec * 1e-6
        return hasattr(until, "t0") and f.t[-1] >= until.t0 + 4.0

    flight = fly("experiment", 10.0, companion="inprocess", noise=False, until=until,
                 companion_hook=hook)  # fmt: skip
    return flight, hook.core, received, until.t0


def test_flown_the_hand_back_holds_the_vehicle_off_the_wall_and_tells_the_ground_station():
    flight, core, sent, _t0 = _fly_experiment()
    server = flight.server
    phases = [m.phase for m in flight.status]
    k_rec = phases.index(Phase.RECOVERED)
    assert phases[k_rec + 1] == Phase.HANDBACK  # the new phase after the thesis's "recovered"
    assert Phase.HELD in phases[k_rec:]
    modes = [m for i, m in enumerate(flight.mode) if i == 0 or m != flight.mode[i - 1]]
    assert modes[-2:] == ["OFFBOARD", "HOLD"]  # the hold point in Offboard, then Hold there
    assert _clearance(server) >= 0.10  # 4 s after the hand-back started
    assert len(server.sim.contacts) >= 1
    t_rec = flight.status[k_rec].time_usec * 1e-6
    assert not [c for c in server.sim.contacts if c.t_start > t_rec]  # not hit again
    hold = core.pipeline.handback.hold
    assert hold is not None and np.linalg.norm(server.sim.y[0:3] - hold) < 0.06
    kinds = [m.get_type() for m in sent]
    assert kinds.count("CRP_COLLISION") == 1
    assert "SET_POSITION_TARGET_LOCAL_NED" in kinds
    assert any("CRP: collision at" in text for _, text in core.timeline.events)


def test_flown_without_a_position_estimate_the_imu_fallback_still_leaves_the_wall():
    flight, core, sent, _t0 = _fly_experiment(drop_position=True)
    kinds = [m.get_type() for m in sent]
    assert "SET_POSITION_TARGET_LOCAL_NED" not in kinds
    assert any("from the IMU alone" in text for _, text in core.timeline.events)
    assert flight.mode[-1] == "HOLD"
    assert _clearance(flight.server) >= 0.10


def test_the_monte_carlo_flies_on_past_the_hand_back_and_counts_it():
    """A full-pipeline trial goes on HANDBACK_WATCH s past the hand-back with the autopilot
    flying the hold point, and its row and the summary say how far off the wall it ended."""
    from sitl.studies.montecarlo import HANDBACK_WATCH, draw_trials, run_full_trial, summarize

    rows = [run_full_trial(t) for t in draw_trials(3, 1, "full", noise=True)]
    ok = [r for r in rows if r.get("success")]
    assert ok
    for r in ok:
        assert r["handback_time"] > r["recovery_time"]  # the phase after "recovered"
        assert math.isfinite(r["wall_gap_after_handback"])
        assert r["min_wall_gap_after_handback"] <= r["wall_gap_after_handback"]
        assert r["mode_after_handback"] in ("OFFBOARD", "HOLD")
    s = summarize(rows)
    gaps = [r["wall_gap_after_handback"] for r in ok]
    assert s["off_wall_after_handback_rate"] == sum(g >= 0.10 for g in gaps) / len(ok)
    assert s["second_contact_trials"] == sum(r["second_contact"] for r in ok)
    assert HANDBACK_WATCH >= 2.0
