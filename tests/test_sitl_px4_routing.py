"""A ground station on the SITL's second endpoint watches the companion through the autopilot,
as QGroundControl on 14550 watches a companion through PX4's MAVLink forwarding: a `crp demo`
-like run (the §4.2.2 experiment in lockstep, `crp onboard` as its own process)."""

from __future__ import annotations

import time
from itertools import pairwise

from pymavlink import mavutil

from bridge.dialect import load as load_dialect
from bridge.statustext import reassemble
from tests.sitl_harness import onboard_process, running_sitl


def test_ground_station_receives_the_companions_statustext_and_named_values():
    with running_sitl("experiment", duration=4.0, links=2, clock="lockstep", noise=False) as (
        server,
        (companion_url, gcs_url),
    ):
        gcs = mavutil.mavlink_connection(gcs_url, source_system=255, source_component=190)
        gcs.mav = load_dialect().MAVLink(gcs, srcSystem=255, srcComponent=190)  # crp dialect
        seen: dict[str, list] = {}
        with onboard_process(companion_url):
            end = time.monotonic() + 120.0  # wall clock, generous: the run is ~4 s simulated
            while time.monotonic() < end and server.sim.t < 3.99:
                m = gcs.recv_match(blocking=True, timeout=0.2)
                if m is not None and m.get_srcComponent() == 191:
                    seen.setdefault(m.get_type(), []).append(m)
        gcs.close()
    assert server.sim.contacts, "the experiment did not reach the wall"
    companion_texts = reassemble(seen.get("STATUSTEXT", []))
    assert any(t.startswith("CRP: collision") for t in companion_texts), companion_texts
    names = {m.name for m in seen.get("NAMED_VALUE_FLOAT", [])}
    assert {"crp_flag", "crp_cri", "crp_phase"} <= names
    assert seen.get("HEARTBEAT") and seen.get("CRP_STATUS")
    # what the companion sends the autopilot alone stays with the autopilot, as in PX4
    assert "SET_ATTITUDE_TARGET" not in seen and "COMMAND_LONG" not in seen
    assert server.router.forwarded > 0


def test_the_companion_ignores_vehicle_state_from_another_system():
    """Forwarding brings a ground station's traffic to the companion: IMU samples from another
    system (a ground station replaying a log, say) are counted and never enter the pipeline."""
    from bridge.companion import OnboardCore, OnboardOptions
    from crp_onboard.params import load_params
    from crp_onboard.stream_health import WRONG_SOURCE

    dialect = load_dialect()
    core = OnboardCore(load_params(), OnboardOptions(quiet=True), dialect)
    autopilot = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    other = dialect.MAVLink(None, srcSystem=42, srcComponent=1)
    parser = dialect.MAVLink(None)

    def deliver(mav, msg):
        return [r for m in parser.parse_buffer(msg.pack(mav)) for r in core.handle(m)]

    deliver(autopilot, autopilot.heartbeat_encode(2, 12, 0, 0, 3))
    deliver(other, other.highres_imu_encode(5000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    deliver(autopilot, autopilot.highres_imu_encode(5000, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                                    0, 0))  # fmt: skip
    assert core.stream.dropped[WRONG_SOURCE] == 1  # only the other's
    assert core.intake.last_imu_usec == 5000  # the autopilot's own sample was taken


def _imu_intervals(conn, n: int, timeout: float = 60.0) -> list[int]:
    """The HIGHRES_IMU time-stamp intervals (µs) of the next ``n`` samples a client receives."""
    stamps: list[int] = []
    end = time.monotonic() + timeout
    while len(stamps) <= n and time.monotonic() < end:
        m = conn.recv_match(type="HIGHRES_IMU", blocking=True, timeout=0.5)
        if m is not None:
            stamps.append(int(m.time_usec))
    return [b - a for a, b in pairwise(stamps)]


def test_a_ground_stations_rate_request_does_not_change_the_companions_link():
    """As PX4: MAV_CMD_SET_MESSAGE_INTERVAL changes the stream on the link it came on. A ground
    station on the second endpoint asks for HIGHRES_IMU at 10 Hz; it gets 10 Hz, the companion's
    link keeps 200 Hz, and each link's GET_MESSAGE_INTERVAL answers its own rate."""
    from pymavlink.dialects.v20 import common as mavlink

    imu = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
    with running_sitl("ground", duration=60.0, links=2) as (_, (companion_url, gcs_url)):
        companion = mavutil.mavlink_connection(companion_url, source_system=1,
                                               source_component=191)  # fmt: skip
        gcs = mavutil.mavlink_connection(gcs_url, source_system=255, source_component=190)
        for c in (companion, gcs):  # a datagram from the SITL first: whom to answer
            assert c.wait_heartbeat(timeout=30) is not None
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, imu, 100_000,
                                  0, 0, 0, 0, 0)  # fmt: skip
        ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=30)
        assert ack is not None and ack.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        slow = _imu_intervals(gcs, 5)
        fast = _imu_intervals(companion, 50)
        answers = []
        for asking in (companion, gcs):  # (an answer goes out on every link: one at a time)
            asking.mav.command_long_send(1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, imu, 0,
                                         0, 0, 0, 0, 0)  # fmt: skip
            got = [c.recv_match(type="MESSAGE_INTERVAL", blocking=True, timeout=30)
                   for c in (companion, gcs)]  # fmt: skip
            assert got[0] is not None and got[1] is not None
            answers.append(got[0 if asking is companion else 1])
        companion.close()
        gcs.close()
    assert len(slow) == 5 and all(iv == 100_000 for iv in slow), slow
    assert len(fast) == 50 and all(iv == 5000 for iv in fast), fast
    assert [a.interval_us for a in answers] == [5000, 100_000]


def test_a_companion_whose_imu_rate_drops_requests_it_again_from_the_sitl():
    """crp onboard against crp sitl: its link's HIGHRES_IMU falls to 10 Hz (as the old shared
    rates did when a ground station asked); the companion says so and asks the SITL for 200 Hz
    again, and the link streams at 200 Hz again."""
    from pymavlink.dialects.v20 import common as mavlink

    from tests.test_hardening import eventually

    with running_sitl("ground", duration=120.0, links=1) as (server, (companion_url,)):
        link = server.links[0]
        with onboard_process(companion_url) as proc:
            # the companion's start-up requests gave its link its own rates
            assert eventually(lambda: server.received["COMMAND_LONG"] >= 4, timeout=60)
            rates = server.rates_of(link, own=True)
            asked = server.received["COMMAND_LONG"]
            assert rates.set_interval(mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 100_000) is None
            assert rates.every["HIGHRES_IMU"] == 20  # 10 Hz
            assert eventually(lambda: rates.every["HIGHRES_IMU"] == 1, timeout=60)
        console = proc.stderr.read()
    assert server.received["COMMAND_LONG"] > asked
    assert "CRP: cannot detect: IMU 10 Hz (below 150 Hz); requesting HIGHRES_IMU" in console, (
        console
    )
