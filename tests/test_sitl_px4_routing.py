"""A ground station on the SITL's second endpoint watches the companion through the autopilot,
as QGroundControl on 14550 watches a companion through PX4's MAVLink forwarding: a `crp demo`
-like run (the §4.2.2 experiment in lockstep, `crp onboard` as its own process)."""

from __future__ import annotations

import time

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
