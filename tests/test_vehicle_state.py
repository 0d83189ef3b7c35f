"""The onboard process acts only for its own autopilot, only when that autopilot can be
commanded, and only on streams fast enough for (5.2): vehicle state, stream health, PX4 vs
ArduCopter vs unknown autopilots, fed as real MAVLink frames (packed and parsed)."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega
from pymavlink.dialects.v20 import common as mavlink

from bridge.companion import OnboardCore, OnboardOptions
from bridge.dialect import load as load_dialect
from bridge.statustext import reassemble
from crp_onboard.frames import G
from crp_onboard.params import load_params
from crp_onboard.stream_health import (
    BEFORE_ATTITUDE,
    STALE_ATTITUDE,
    WRONG_SOURCE,
    StreamHealth,
)
from crp_onboard.vehicle_state import ARDUCOPTER_MODES, Autopilot, VehicleState

DIALECT = load_dialect()
PX4_POSCTL = 3 << 16
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


class Autopilot_:
    """Frames as an autopilot (system, component) sends them, parsed as the process parses."""

    def __init__(self, system=1, component=1, autopilot=mavlink.MAV_AUTOPILOT_PX4):
        self.mav = DIALECT.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = DIALECT.MAVLink(None)
        self.autopilot = autopilot

    def _m(self, msg):
        return self.parser.parse_buffer(msg.pack(self.mav))[0]

    def heartbeat(self, armed=True, custom_mode=PX4_POSCTL):
        base = ARMED if armed else mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return self._m(self.mav.heartbeat_encode(2, self.autopilot, base, custom_mode, 4))

    def landed(self, state):
        return self._m(self.mav.extended_sys_state_encode(0, state))

    def imu(self, t_us, accel):
        return self._m(self.mav.highres_imu_encode(t_us, *accel, 0.0, 0.0, 0.0, 0.2, 0.0, 0.5,
                                                   1000.0, 0.0, 60.0, 25.0, 0x1FFF, 0))  # fmt: skip

    def attitude(self, t_us):
        return self._m(self.mav.attitude_quaternion_encode(t_us // 1000, 1.0, 0.0, 0.0, 0.0,
                                                           0.0, 0.0, 0.0, [0.0] * 4))  # fmt: skip

    def param(self, name, value):
        return self._m(self.mav.param_value_encode(name.encode(), value, 9, 1, 0))


# s of samples before detection may arm ([vehicle] detector_settle, rate_window): a test that
# detects feeds them first, as a companion flying the approach has seen them
SETTLE = 1.0
AT_REST = (0.0, 0.0, -G)  # level, the weight carried: the accelerometer reads -g on z
SPIKE = (3.0 * G, 0.0, -G)  # 3 g horizontal, FRD (level: the same in NED)


def fly_stream(core, ap, seconds, rate=200.0, spike_at=(), vibration=0.0, seed=0, t0=0.0,
               hooks=None, sources=None):  # fmt: skip
    """IMU + attitude at ``rate`` for ``seconds``; a 3 g spike for 4 samples at each time of
    ``spike_at`` (s); ``vibration`` m/s² of white noise on every axis (ground vibration).
    ``hooks`` {sample index: [messages]} go in before that sample. Returns every reply."""
    rng = np.random.default_rng(seed)
    out = []
    n = round(seconds * rate)
    for k in range(n):
        t = round((t0 + k / rate) * 1e6)
        for msg in (hooks or {}).get(k, []):
            out += core.handle(msg)
        spike = any(0 <= t * 1e-6 - s < 4 / rate for s in spike_at)
        a = np.array(SPIKE if spike else AT_REST) + vibration * rng.standard_normal(3)
        src = (sources or {}).get(k, ap)
        out += core.handle(src.imu(t, a))
        out += core.handle(src.attitude(t))
    return out


def kinds(replies, kind):
    return [r for r in replies if r.get_type() == kind]


def mode_commands(replies):
    return [r for r in kinds(replies, "COMMAND_LONG") if r.command == mavlink.MAV_CMD_DO_SET_MODE]


def texts(replies):
    return [r.text for r in kinds(replies, "STATUSTEXT")]


def collided(replies):
    return any(s.collision for s in kinds(replies, "CRP_STATUS"))


def _core(**opts):
    return OnboardCore(load_params(), OnboardOptions(quiet=True, **opts), DIALECT)


def test_landed_armed_vehicle_never_arms_detection_and_take_off_waits_arm_delay():
    core, ap = _core(), Autopilot_()
    out = core.handle(ap.heartbeat(armed=True))
    out += core.handle(ap.landed(mavlink.MAV_LANDED_STATE_ON_GROUND))
    # on the ground, armed, with ground vibration and 3 g spikes: nothing
    out += fly_stream(core, ap, 2.0, spike_at=(0.5, 1.0, 1.5), vibration=3.0)
    assert not collided(out) and not mode_commands(out)
    assert not [s for s in kinds(out, "SET_ATTITUDE_TARGET") if s.thrust != 0.5]  # benign only
    assert core.detection_off == "on the ground"
    assert "CRP: detection off, on the ground" in texts(out)
    # landing and taking off are not "in the air" either
    for state in (mavlink.MAV_LANDED_STATE_LANDING, mavlink.MAV_LANDED_STATE_TAKEOFF):
        core.handle(ap.landed(state))
        more = fly_stream(core, ap, 0.5, spike_at=(2.2,), t0=2.0)
        assert not collided(more) and not mode_commands(more)
        out += more
    # take-off watched: in the air, but a spike within arm_delay (1 s) is still not a wall
    core.handle(ap.landed(mavlink.MAV_LANDED_STATE_IN_AIR))
    early = fly_stream(core, ap, 0.9, spike_at=(3.5,), t0=3.0, hooks={0: [ap.heartbeat()]})
    assert not collided(early) and core.detection_off.startswith("in the air for less")
    # after it: the same spike is detected and PX4's Offboard asked for (the control case)
    late = fly_stream(core, ap, 0.5, spike_at=(4.3,), t0=4.0, hooks={0: [ap.heartbeat()]})
    assert "CRP: detection armed" in texts(late)
    assert collided(late)
    assert [(c.param2, c.param3) for c in mode_commands(late)][:1] == [(6, 0)]  # Offboard
    # the timeline's t_D is the sample whose status first says collision (the detection itself,
    # though the robust detector publishes its ê_N a sample later)
    first = next(s.time_usec for s in kinds(late, "CRP_STATUS") if s.collision)
    assert core.timeline.detect_usec == first


def test_disarm_mid_recovery_aborts_and_hands_back():
    core, ap = _core(), Autopilot_()
    core.handle(ap.heartbeat())
    core.handle(ap.landed(mavlink.MAV_LANDED_STATE_IN_AIR))
    fly_stream(core, ap, SETTLE)
    out = fly_stream(core, ap, 0.065, spike_at=(SETTLE + 0.05,), t0=SETTLE)
    assert core.recovering  # detected, characterization under way
    out = fly_stream(core, ap, 0.1, t0=SETTLE + 0.065, hooks={0: [ap.heartbeat(armed=False)]})
    assert not core.recovering
    assert any("aborted, vehicle disarmed" in t for t in texts(out))
    assert [(c.param2, c.param3) for c in mode_commands(out)][:1] == [(4, 3)]  # Hold


def test_samples_from_another_system_are_dropped_and_counted():
    core, ap, intruder = _core(), Autopilot_(), Autopilot_(system=99)
    core.handle(ap.heartbeat())
    core.handle(ap.landed(mavlink.MAV_LANDED_STATE_IN_AIR))
    # the intruder sends a 3 g spike as system 99 (and a HEARTBEAT claiming to be an autopilot)
    out = core.handle(intruder.heartbeat())
    out += fly_stream(core, ap, SETTLE)
    out += fly_stream(core, ap, 0.5, spike_at=(SETTLE + 0.25,), t0=SETTLE,
                      sources={k: intruder for k in range(50, 55)})  # fmt: skip
    assert not collided(out) and not mode_commands(out)
    assert core.stream.dropped[WRONG_SOURCE] == 2 * 5  # 5 IMU + 5 attitude frames
    assert core.stream.samples_used == 200 + 100 - 5
    assert any("autopilot 99:1 ignored" in t for t in texts(out))
    # nothing is addressed to anyone but the autopilot
    addressed = kinds(out, "COMMAND_LONG") + kinds(out, "SET_ATTITUDE_TARGET")
    assert addressed and {(m.target_system, m.target_component) for m in addressed} == {(1, 1)}


def test_the_autopilot_component_is_autopilot1_or_the_option():
    core, ap2 = _core(), Autopilot_(component=2)
    core.handle(ap2.heartbeat())
    assert core.target == (1, 1) and not core.vehicle.known
    told = _core(target_component=2)
    told.handle(ap2.heartbeat())
    assert told.target == (1, 2) and told.vehicle.known
    fixed = _core(target_system=7, target_component=1)
    fixed.handle(Autopilot_(system=1).heartbeat())  # not system 7: ignored
    assert not fixed.vehicle.known and fixed.target == (7, 1)


def test_unknown_autopilot_gets_detection_and_status_but_no_command():
    core, ap = _core(), Autopilot_(autopilot=mavlink.MAV_AUTOPILOT_GENERIC)
    out = core.handle(ap.heartbeat())
    assert core.vehicle.autopilot is Autopilot.UNKNOWN
    assert any("MONITOR ONLY" in t for t in texts(out))
    core.handle(ap.landed(mavlink.MAV_LANDED_STATE_IN_AIR))
    out += fly_stream(core, ap, SETTLE)
    out += fly_stream(core, ap, 1.0, spike_at=(SETTLE + 0.3,), t0=SETTLE)
    assert collided(out)  # detection and CRI still run...
    assert any(not math.isnan(s.cri) for s in kinds(out, "CRP_STATUS"))
    # ...but nothing that commands: no mode change, no setpoint, no parameter read
    assert not kinds(out, "COMMAND_LONG") and not kinds(out, "SET_ATTITUDE_TARGET")
    assert core.timeline.counts["mode offboard not sent (monitor only)"] == 1


def test_a_25_hz_stream_refuses_to_arm_detection_at_once():
    core, ap = _core(), Autopilot_()
    core.handle(ap.heartbeat())
    core.handle(ap.landed(mavlink.MAV_LANDED_STATE_IN_AIR))
    out = fly_stream(core, ap, 2.0, rate=25.0, spike_at=(1.0,))
    warning = [r for r in kinds(out, "STATUSTEXT") if "25 Hz" in r.text]
    assert warning and warning[0].severity == mavlink.MAV_SEVERITY_WARNING
    whole = [t for t in reassemble(kinds(out, "STATUSTEXT")) if "25 Hz" in t]
    assert whole[0] == (
        "CRP: detection off, IMU 25 Hz, below 150 Hz; requesting HIGHRES_IMU at 200 Hz again"
    )  # and it asks for 200 Hz again
    said = [t for t, text in core.timeline.events if "25 Hz" in text]
    assert said == [40_000]  # at the second sample, 40 ms in, and once
    assert not collided(out) and not mode_commands(out)
    assert core.stream.imu_rate_hz == 25.0


def test_stream_counters_say_why_samples_were_dropped():
    core, ap = _core(), Autopilot_()
    core.handle(ap.heartbeat())
    for k in range(5):  # IMU before any attitude
        core.handle(ap.imu(k * 5000, AT_REST))
    core.handle(ap.attitude(25_000))
    for k in range(6, 16):  # the attitude stream stops: 20 ms later the samples are stale
        core.handle(ap.imu(k * 5000, AT_REST))
    st = core.stream
    # the newest IMU sample before the attitude waits for it (20 ms), the 4 older ones do not
    assert st.dropped[BEFORE_ATTITUDE] == 4
    assert st.dropped[STALE_ATTITUDE] == 5  # 50..70 ms: more than 20 ms after the attitude
    assert st.samples_used == 5 and st.imu_received == 15 and st.attitude_received == 1
    assert st.summary()["max_imu_gap_ms"] == 10.0  # 20 ms → 30 ms: the attitude's IMU slot


def test_stream_health_needs_attitude_and_rate():
    h = StreamHealth(150.0)
    h.imu(0)
    assert h.problem().startswith("settling")  # one sample: its rate judged at the next
    for k in range(1, 10):
        h.imu(k * 5000)
    assert h.problem() == "no attitude (ATTITUDE_QUATERNION or ATTITUDE)"
    for k in range(10):
        h.attitude(k * 10_000)
    assert h.problem() == "attitude 100 Hz, below 150 Hz"


def test_ardupilot_takes_guided_nogps_and_restores_the_prior_mode():
    ap = Autopilot_(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    core = _core()
    loiter, poshold = 5, 16
    out = core.handle(ap.heartbeat(custom_mode=poshold))
    reads = [r.param_id for r in kinds(out, "PARAM_REQUEST_READ")]
    assert reads == ["MOT_THST_HOVER", "GUID_OPTIONS"]  # ArduCopter's names, not MPC_THR_HOVER
    core.handle(ap.landed(mavlink.MAV_LANDED_STATE_IN_AIR))
    # until GUID_OPTIONS says thrust is thrust, nothing is commanded
    out = fly_stream(core, ap, SETTLE + 0.5, spike_at=(SETTLE + 0.2,))
    assert collided(out) and not mode_commands(out) and not kinds(out, "SET_ATTITUDE_TARGET")
    # and GUID_OPTIONS without bit 3 (thrust read as a climb rate) is said, and stays so
    said = core.handle(ap.param("GUID_OPTIONS", 0.0))
    assert texts(said) == ["CRP: GUID_OPTIONS bit 3 off: MONITOR ONLY"]
    assert not core.commanding
    core = _core()
    core.handle(ap.heartbeat(custom_mode=poshold))
    core.handle(ap.param("MOT_THST_HOVER", 0.38))
    core.handle(ap.param("GUID_OPTIONS", 8.0))
    core.handle(ap.landed(mavlink.MAV_LANDED_STATE_IN_AIR))
    assert core.pipeline.reorientation.p.hover_thrust == np.float32(0.38)
    idle = fly_stream(core, ap, SETTLE)
    assert not kinds(idle, "SET_ATTITUDE_TARGET")  # no benign stream: ArduCopter needs none
    beat = [ap.heartbeat(custom_mode=poshold)]
    out = fly_stream(core, ap, 3.0, spike_at=(SETTLE + 0.2,), t0=SETTLE,
                     hooks={0: beat, 200: beat, 400: beat})  # fmt: skip
    asked = [int(c.param2) for c in mode_commands(out)]
    assert asked[0] == 20 and asked[-1] == poshold  # GUIDED_NOGPS, then back to POSHOLD
    assert kinds(out, "SET_ATTITUDE_TARGET")
    # a prior mode that would fly back into the wall (AUTO) hands back to LOITER instead
    assert core.vehicle.handback_custom_mode(3) == loiter
    assert core.vehicle.handback_custom_mode(None) == loiter


def test_arducopter_mode_table_matches_pymavlink_ardupilotmega():
    """Our table (from ArduPilot's docs) against the ardupilotmega dialect's COPTER_MODE."""
    theirs = {v: k.removeprefix("COPTER_MODE_") for k, v in vars(ardupilotmega).items()
              if k.startswith("COPTER_MODE_") and k != "COPTER_MODE_ENUM_END"}  # fmt: skip
    assert theirs == ARDUCOPTER_MODES


def test_vehicle_state_goes_stale_without_heartbeat():
    v = VehicleState()
    v.heartbeat(1, 1, 2, mavlink.MAV_AUTOPILOT_PX4, ARMED, PX4_POSCTL, 0)
    v.extended_sys_state(mavlink.MAV_LANDED_STATE_IN_AIR)
    assert v.gate(1_000_000) is None and v.mode == "POSCTL"
    assert v.gate(3_500_000) == "no HEARTBEAT for 3.5 s"
    v.sys_status(0xFFFF, 0xFFFF, 0xFFFF & ~mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL)
    v.heartbeat(1, 1, 2, mavlink.MAV_AUTOPILOT_PX4, ARMED, PX4_POSCTL, 3_600_000)
    assert "unhealthy" in v.gate(3_600_000)


def test_the_live_process_answers_only_the_autopilots_address():
    """crp onboard on udpin: an intruder that sent a datagram first (pymavlink would answer
    every sender) gets nothing once the autopilot's HEARTBEAT has arrived."""
    import contextlib
    import socket
    import time

    from tests.sitl_harness import free_udp_port, onboard_process

    port = free_udp_port()
    ap, intruder = Autopilot_(), Autopilot_(system=99)
    with (
        onboard_process(f"udpin:127.0.0.1:{port}", "--no-named-value-float"),
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as x,
    ):
        for s in (a, x):
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.05)
        x.sendto(intruder.imu(1000, SPIKE).get_msgbuf(), ("127.0.0.1", port))
        time.sleep(0.2)
        state = (
            ap.heartbeat().get_msgbuf() + ap.landed(mavlink.MAV_LANDED_STATE_IN_AIR).get_msgbuf()
        )
        a.sendto(state, ("127.0.0.1", port))
        got_a, got_x = [], []
        parser = DIALECT.MAVLink(None)
        for k in range(40):
            t = 1_000_000 + 5000 * k
            a.sendto(ap.imu(t, AT_REST).get_msgbuf() + ap.attitude(t).get_msgbuf(),
                     ("127.0.0.1", port))  # fmt: skip
            x.sendto(intruder.imu(t, SPIKE).get_msgbuf(), ("127.0.0.1", port))
            for s, got in ((a, got_a), (x, got_x)):
                with contextlib.suppress(TimeoutError):
                    got += parser.parse_buffer(s.recv(65536)) or []
    assert kinds(got_a, "CRP_STATUS") and not collided(got_a)
    sent_to_x = [m.get_type() for m in got_x]
    assert not {"CRP_STATUS", "COMMAND_LONG", "SET_ATTITUDE_TARGET"} & set(sent_to_x), sent_to_x


def test_a_cameras_heartbeat_is_not_taken_for_the_autopilot():
    """A log's first HEARTBEAT may be a camera's (component 100) with autopilot GENERIC."""
    core, ap = _core(), Autopilot_()
    camera = Autopilot_(component=100, autopilot=mavlink.MAV_AUTOPILOT_GENERIC)
    generic = mavlink.MAV_AUTOPILOT_GENERIC
    hb = camera.mav.heartbeat_encode(mavlink.MAV_TYPE_CAMERA, generic, 0, 0, 4)
    cam_hb = camera._m(hb)
    core.handle(cam_hb)
    assert not core.vehicle.known
    core.handle(ap.heartbeat())
    assert core.target == (1, 1) and core.vehicle.autopilot is Autopilot.PX4
