"""Gates that cannot be fooled (issue 24): the stream rate from a robust window, the flight-mode
allow-list, the detector settled before it may arm, the autopilot chosen by its id and not by
who spoke first, live warnings and re-requests of slow streams, repeated STATUSTEXT held back.
Fed as real MAVLink frames (packed and parsed), as the process gets them."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from bridge.companion import OnboardCore, OnboardOptions
from bridge.statustext import reassemble
from crp_onboard.params import DEFAULT_FILE, PipelineParamError, load_params, params_from_dict
from crp_onboard.paramspec import read_toml
from crp_onboard.stream_health import StreamHealth
from tests.test_vehicle_state import (
    AT_REST,
    DIALECT,
    SETTLE,
    SPIKE,
    Autopilot_,
    collided,
    fly_stream,
    kinds,
    mode_commands,
    texts,
)

PX4_STABILIZED = 7 << 16
PX4_HOLD = 4 << 16 | 3 << 24
ARDU_STABILIZE, ARDU_LOITER = 0, 5


def _core(params=None, **opts):
    return OnboardCore(params or load_params(), OnboardOptions(quiet=True, **opts), DIALECT)


def _in_air(core, ap, **hb):
    out = core.handle(ap.heartbeat(**hb))
    return out + core.handle(ap.landed(mavlink.MAV_LANDED_STATE_IN_AIR))


def _fooling_stream(core, ap, rate, seconds, spikes=()):
    """``rate`` Hz samples with one extra sample 5 ms after every 20th (one 5 ms pair in 20
    intervals), a HEARTBEAT each second, a 3 g spike at each sample index in ``spikes``."""
    out, t, k = [], 0, 0
    period = round(1e6 / rate)
    while t < seconds * 1e6:
        stamps = [t, t + 5000] if k % 20 == 19 else [t]
        for s in stamps:
            if s % 1_000_000 < period:
                out += core.handle(ap.heartbeat())
            accel = SPIKE if k in spikes else AT_REST
            out += core.handle(ap.imu(s, accel)) + core.handle(ap.attitude(s))
        t += period
        k += 1
    return out


@pytest.mark.parametrize("rate", [20.0, 50.0])
def test_a_slow_stream_with_one_5_ms_pair_in_20_never_arms_detection(rate):
    core, ap = _core(), Autopilot_()
    _in_air(core, ap)
    out = _fooling_stream(core, ap, rate, 10.0, spikes=set(range(19, 400, 20)))
    assert "CRP: detection armed" not in texts(out)
    assert not collided(out) and not mode_commands(out)
    assert core.stream.imu_rate_hz == pytest.approx(rate, rel=0.01)  # the median interval
    assert core.detection_off == f"IMU {rate:.0f} Hz, below 150 Hz"


def test_the_rate_is_hysteretic_and_lost_samples_are_gaps_not_a_slower_stream():
    h = StreamHealth(150.0, window_s=1.0, hysteresis=0.2, settle_s=1.0)
    t = 0
    for _ in range(300):  # 200 Hz with every third sample lost: the median stays 5 ms
        for dt in (5000, 5000, 10_000):
            t += dt
            h.imu(t)
            h.attitude(t)
    assert h.problem() is None and h.imu_rate_hz == 200.0
    for _ in range(300):  # 130 Hz: below 150 Hz, above 120 Hz: still armed
        t += 7692
        h.imu(t)
        h.attitude(t)
        assert h.problem() is None
    for _ in range(300):  # 100 Hz: off
        t += 10_000
        h.imu(t)
        h.attitude(t)
    assert h.problem() == "IMU 100 Hz, below 150 Hz"
    for _ in range(300):  # 130 Hz again: not enough to arm again
        t += 7692
        h.imu(t)
        h.attitude(t)
    assert h.problem() == "IMU 130 Hz, below 150 Hz"


def test_a_companion_with_under_1_s_of_samples_does_not_arm():
    """A companion started in flight: a spike 0.5 s after its first sample is not taken for a
    wall; a second later, settled, the same spike is. A stall starts the settling again."""
    core, ap = _core(), Autopilot_()
    _in_air(core, ap)
    early = fly_stream(core, ap, 0.9, spike_at=(0.5,))
    assert not collided(early) and not mode_commands(early)
    assert core.detection_off == "settling, 1 s of samples first"
    late = fly_stream(core, ap, 1.1, spike_at=(1.5,), t0=0.9, hooks={0: [ap.heartbeat()]})
    assert "CRP: detection armed" in texts(late) and collided(late)
    # the IMU stalls for 0.3 s (more than identification.restart_after): settle again
    core2, ap2 = _core(), Autopilot_()
    _in_air(core2, ap2)
    fly_stream(core2, ap2, 1.2)
    assert core2.detection_off is None
    after = fly_stream(core2, ap2, 0.5, spike_at=(1.8,), t0=1.5, hooks={0: [ap2.heartbeat()]})
    assert not collided(after) and core2.detection_off == "settling, 1 s of samples first"


@pytest.mark.parametrize(
    ("autopilot", "manual", "flown"),
    [(mavlink.MAV_AUTOPILOT_PX4, PX4_STABILIZED, PX4_HOLD),
     (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, ARDU_STABILIZE, ARDU_LOITER)],
)  # fmt: skip
def test_a_manual_mode_is_not_taken_over_unless_enabled(autopilot, manual, flown):
    ap = Autopilot_(autopilot=autopilot)
    ardu = autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def core_with(params):
        core = _core(params)
        said = _in_air(core, ap, custom_mode=manual)
        if ardu:  # ArduCopter commands only once GUID_OPTIONS reads thrust as thrust
            core.handle(ap.param("GUID_OPTIONS", 8.0))
        return core, said

    beat = [ap.heartbeat(custom_mode=manual)]
    core, said = core_with(load_params())
    announced = " ".join(reassemble(kinds(said, "STATUSTEXT")))
    assert "takes over in" in announced and "manual_takeover off" in announced
    out = fly_stream(core, ap, 2.5, spike_at=(1.5,), hooks={0: beat, 200: beat, 400: beat})
    assert not collided(out) and not mode_commands(out)
    assert core.detection_off.startswith("flight mode ") and "not taken over" in core.detection_off
    # the same collision in a mode of the allow-list is taken over
    core, _ = core_with(load_params())
    hold = [ap.heartbeat(custom_mode=flown)]
    out = fly_stream(core, ap, 2.5, spike_at=(1.5,), hooks={0: hold, 200: hold, 400: hold})
    assert collided(out) and mode_commands(out)
    # and with manual_takeover on, the manual mode too
    params = load_params()
    params.vehicle.manual_takeover = True
    core, said = core_with(params)
    assert "manual modes" in " ".join(reassemble(kinds(said, "STATUSTEXT")))
    out = fly_stream(core, ap, 2.5, spike_at=(1.5,), hooks={0: beat, 200: beat, 400: beat})
    assert collided(out) and mode_commands(out)


def test_takeover_mode_lists_are_checked_when_loaded():
    data = read_toml(DEFAULT_FILE, "pipeline parameter file")
    data["vehicle"]["px4_takeover_modes"] = "POSCTL, WARP"
    with pytest.raises(PipelineParamError, match=r"not PX4 mode\(s\) WARP"):
        params_from_dict(data, "test.toml")
    data["vehicle"]["px4_takeover_modes"] = "POSCTL, MANUAL"
    with pytest.raises(PipelineParamError, match="MANUAL is a manual mode"):
        params_from_dict(data, "test.toml")
    data["vehicle"]["manual_takeover"] = True
    assert params_from_dict(data, "test.toml").vehicle.manual_takeover


def test_a_spoofed_heartbeat_from_another_component_does_not_take_the_autopilots_place():
    core = _core()
    spoof = Autopilot_(component=2)  # says PX4, arrives first
    ap = Autopilot_(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    said = core.handle(spoof.heartbeat())
    assert not core.vehicle.known and core.target == (1, 1)
    assert "CRP: autopilot 1:2 ignored, serving 1:1" in texts(said)
    said = core.handle(ap.heartbeat(custom_mode=ARDU_LOITER))
    assert core.vehicle.known and core.vehicle.autopilot.value == "ArduPilot"
    assert "CRP: serving ArduPilot 1:1" in texts(said)
    # the spoofer's samples are dropped; its heartbeats change nothing
    core.handle(spoof.heartbeat(armed=False))
    assert core.vehicle.armed is True
    fly_stream(core, ap, 0.2, sources={k: spoof for k in range(10)})
    assert core.stream.dropped["wrong system/component"] == 20


def test_a_companion_whose_imu_rate_drops_says_so_and_requests_it_again():
    core, ap = _core(), Autopilot_()
    _in_air(core, ap)
    out = fly_stream(core, ap, 2.0, hooks={0: [ap.heartbeat()], 200: [ap.heartbeat()]})
    assert core.detection_off is None
    # the IMU drops to 10 Hz (a ground station asked for it on a shared link, say)
    beats = {k: [ap.heartbeat()] for k in range(0, 100, 10)}
    out = fly_stream(core, ap, 10.0, rate=10.0, t0=2.0, hooks=beats)
    asked = [c for c in kinds(out, "COMMAND_LONG")
             if c.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
             and c.param1 == mavlink.MAVLINK_MSG_ID_HIGHRES_IMU]  # fmt: skip
    assert all(c.param2 == 5000 for c in asked)  # 200 Hz
    # at once, then backing off (1, 2, 4 s ...), not at each of the 10 HEARTBEATs
    assert 3 <= len(asked) <= 5, len(asked)
    said = reassemble(kinds(out, "STATUSTEXT"))
    # said when it falls, and at the next HEARTBEAT with the attitude's state
    assert (
        "CRP: detection off, IMU 10 Hz, below 150 Hz; requesting HIGHRES_IMU at 200 Hz again"
        in said
    )
    assert any(t.startswith("CRP: cannot detect: IMU 10 Hz, attitude 10 Hz (below 150 Hz); "
                            "requesting") for t in said)  # fmt: skip


def test_a_missing_or_foreign_imu_is_said_live():
    core, ap, other = _core(), Autopilot_(), Autopilot_(system=7)
    out = _in_air(core, ap)
    for k in range(4):  # heartbeats, and the only IMU from another system
        out += core.handle(ap.heartbeat())
        t = k * 1_000_000
        out += core.handle(other.imu(t, AT_REST)) + core.handle(other.attitude(t))
    said = reassemble(kinds(out, "STATUSTEXT"))
    # (each HEARTBEAT: the other system's HIGHRES_IMU and ATTITUDE_QUATERNION since the last)
    assert ("CRP: cannot detect: no IMU (HIGHRES_IMU) from 1:1, 2 input messages from another "
            "system/component; requesting HIGHRES_IMU at 200 Hz again") in said  # fmt: skip
    loud = [r for r in kinds(out, "STATUSTEXT") if r.text.startswith("CRP: cannot detect")]
    assert loud[0].severity == mavlink.MAV_SEVERITY_CRITICAL
    assert any(c.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
               for c in kinds(out, "COMMAND_LONG"))  # fmt: skip


def test_the_same_statustext_goes_out_at_most_once_per_10_s():
    """A vehicle that arms and disarms every 0.5 s for 30 s (a flapping state): each text at
    most once per 10 s of the autopilot's clock."""
    core, ap = _core(), Autopilot_()
    _in_air(core, ap)
    out = []
    for half in range(60):
        hb = [ap.heartbeat(armed=half % 2 == 0)]
        out += fly_stream(core, ap, 0.5, t0=half * 0.5, hooks={0: hb})
    said = texts(out)
    for text in set(said):
        assert said.count(text) <= 4, (text, said.count(text))  # 30 s: at 0, 10, 20 (, 30)
    assert said.count("CRP: detection off, disarmed") >= 3
    assert core.timeline.counts["STATUSTEXT repeats held back"] > 20


def test_warm_up_history_lets_a_companion_at_the_wall_arm_at_once():
    """sitl.studies.flight gives an in-process companion the approach's time stamps; with them
    a collision at its first samples is detected, as on a vehicle that flew the approach."""
    core, ap = _core(), Autopilot_()
    from crp_onboard.messages import Sample

    for k in range(round(SETTLE * 200), 0, -1):
        core.warm_up(Sample(2_000_000 - 5000 * k, np.zeros(3), np.zeros(3),
                            np.array([1.0, 0, 0, 0])), observe=False)  # fmt: skip
    _in_air(core, ap)
    out = fly_stream(core, ap, 0.2, spike_at=(2.02,), t0=2.0)
    assert collided(out)
