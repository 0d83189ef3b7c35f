"""End to end: the SITL in lockstep and ``crp onboard`` as a separate process over UDP.

The vehicle hits the wall at 2 m/s, in the §4.2.2 experiment set-up (position control into a
target inside the wall) and in the Chapter 3 attitude-controlled set-up (§3.5's runs, ψ = 45°,
ζ = ±25°); the companion must detect the collision within 2 samples of first contact, publish a
CRI whose sign matches the response category (found by flying the same scenario without a
companion), take over in offboard and bring the vehicle upright. The in-process path and a
replay of the flight's tlog must give the companion's outputs exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.companion import OnboardOptions
from bridge.dialect import load as load_dialect
from bridge.replay import replay
from bridge.tlog import read_tlog
from crp_onboard.params import load_params
from sitl.studies.flight import fly
from tests.sitl_harness import free_udp_port, onboard_process

SAMPLE = 0.005  # s
# Perfect sensing, as the thesis verifies its pipeline (§5.5.1, §5.6.2). With Q_acc as white
# noise at 200 Hz the 1 g threshold (5.2) also fires on noise now and then (once per ~33 s of
# hover, more while PX4's Hold brakes after a recovery): a hardening matter, not this test's.
NOISE = False
CASES = {  # scenario: (flight duration s, expected CRI sign, the uncontrolled category); long
    # enough for the hand-back to the hold point off the wall (crp_onboard.handback) to end
    "experiment": (7.0, -1, ("AB", "AS")),
    "fig3-5": (4.0, +1, ("TB", "TS")),
    "fig3-4": (4.0, -1, ("AB", "AS")),
}


def _fly_with_process(scenario, duration, tlog, onboard_tlog, params):
    port = free_udp_port()
    with onboard_process(f"udpin:127.0.0.1:{port}", "--tlog", onboard_tlog, "--params", params):
        return fly(scenario, duration, companion=str(port), tlog=tlog, noise=NOISE)


def _patient_params(folder) -> str:
    """The pipeline's parameters with the live link's watchdog at 2 s instead of 50 ms. The
    watchdog runs on the wall clock, and a lockstep SITL on a loaded machine can take longer
    than 50 ms for a sample: these tests check what the pipeline does with its samples, which
    must not depend on the machine's load (tests/test_hardening.py checks the watchdog)."""
    from crp_onboard.params import DEFAULT_FILE

    text = DEFAULT_FILE.read_text()
    line = next(x for x in text.splitlines() if x.startswith("stale_after"))
    path = folder / "pipeline.toml"
    path.write_text(text.replace(line, "stale_after = 2.0"))
    assert load_params(path).reorientation.stale_after == 2.0
    return str(path)


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    out = {}
    params = _patient_params(tmp_path_factory.mktemp("params"))
    for name, (duration, _, _) in CASES.items():
        folder = tmp_path_factory.mktemp(name)
        tlog, onboard_tlog = str(folder / "sitl.tlog"), str(folder / "onboard.tlog")
        out[name] = (_fly_with_process(name, duration, tlog, onboard_tlog, params), tlog)
    return out


@pytest.mark.parametrize("scenario", list(CASES))
def test_collision_is_detected_characterized_and_recovered(flights, scenario):
    flight, _ = flights[scenario]
    _, sign, categories = CASES[scenario]
    server = flight.server
    assert server.lockstep_timeouts == 0 and not server.dropped
    # 2 m/s at the wall (±0.15 m/s): the speed the issue asks for
    t_c = flight.first_contact
    k_c = int(np.searchsorted(flight.t, t_c)) - 1  # the last sample before contact
    v = np.array(flight.state)[k_c, 3:6]  # body velocity; its norm is the speed
    assert np.linalg.norm(v) == pytest.approx(2.0, abs=0.15)
    # detected within 2 samples of first contact
    t_d = flight.detection_time()
    assert 0.0 <= t_d - t_c <= 2 * SAMPLE + 1e-9
    # the CRI sign matches the category the same collision has without recovery
    uncontrolled = fly(scenario, CASES[scenario][0], companion=None, noise=NOISE)
    assert uncontrolled.category() in categories
    assert math.copysign(1.0, flight.cri()) == sign
    # the companion took over in offboard, flew the hold point off the wall when upright
    # (still Offboard) and handed back in Hold there
    modes = [m for i, m in enumerate(flight.mode) if i == 0 or m != flight.mode[i - 1]]
    assert modes[-2:] == ["OFFBOARD", "HOLD"]
    assert {5, 7, 8} <= set(flight.phases())  # CRP_PHASE_RECOVERED, _HANDBACK, _HELD
    assert -float(server.sim.contact_state()[:, :, 0].max()) >= 0.10  # held off the wall
    tilt = flight.tilt()
    t_rec = next(m.time_usec * 1e-6 for m in flight.status if m.phase == 5)
    k_rec = int(np.searchsorted(flight.t, t_rec))
    # knocked over, and upright again when the pipeline says so (after that, PX4's Hold may
    # tilt the vehicle again to brake)
    assert np.max(tilt[:k_rec]) > 0.3 and tilt[k_rec] < 0.3
    assert np.max(flight.positions[:, 2]) < 0.0  # never touched the ground


def test_response_time_is_within_the_thesis_budget(flights):
    """First contact to first recovery setpoint: the thesis measured ~24 ms on Navi (§5.5.5),
    within a 50 ms budget; at 200 Hz ours is t_D − t_C plus the 15 ms of characterization.
    The first recovery setpoint goes out with the first status in a re-orientation stage."""
    for scenario, (flight, _) in flights.items():
        engaged = next(m.time_usec * 1e-6 for m in flight.status if m.phase in (3, 4))
        assert engaged - flight.first_contact <= 0.030, scenario


def test_in_process_pipeline_gives_the_same_outputs_as_the_process_over_udp(flights):
    """The §4.2.2 flight (hover, approach, collision): a real approach, as the companion meets
    it in flight. (A Chapter 3 preset starts at the wall, so its collision falls on the first
    sample with detection armed; there the mode switch reaches the SITL one sample apart in the
    two set-ups, which is outside what a flight can do.)"""
    udp, _ = flights["experiment"]
    local = fly("experiment", CASES["experiment"][0], companion="inprocess", noise=NOISE)
    assert len(local.status) == len(udp.status) > 800
    assert [m.get_msgbuf() for m in local.status] == [m.get_msgbuf() for m in udp.status]
    assert [m.get_msgbuf() for m in local.setpoints] == [m.get_msgbuf() for m in udp.setpoints]
    assert local.cri() == udp.cri()


def test_replay_of_the_flight_tlog_reproduces_the_companion_exactly(flights, tmp_path):
    _, tlog = flights["experiment"]
    out = tmp_path / "replay.tlog"
    replay(tlog, out, load_params(), OnboardOptions(quiet=True))
    dialect = load_dialect()
    sent = [m.get_msgbuf() for _, m in read_tlog(tlog, dialect) if m.get_srcComponent() == 191]
    replayed = [m.get_msgbuf() for _, m in read_tlog(out, dialect)]
    assert len(sent) > 1000 and replayed == sent


def test_the_flight_recorder_keeps_every_message_in_and_out(flights):
    """crp onboard --tlog: what it received and what it sent, complete after it is stopped."""
    _, tlog = flights["experiment"]
    dialect = load_dialect()
    onboard = list(read_tlog(tlog.replace("sitl.tlog", "onboard.tlog"), dialect))
    sitl = list(read_tlog(tlog, dialect))
    sent_by_sitl = [m.get_msgbuf() for _, m in sitl if m.get_srcComponent() == 1]
    received = [m.get_msgbuf() for _, m in onboard if m.get_srcComponent() == 1]
    assert received == sent_by_sitl  # every frame the SITL sent, in order
    sent = [m.get_msgbuf() for _, m in onboard if m.get_srcComponent() == 191]
    got = [m.get_msgbuf() for _, m in sitl if m.get_srcComponent() == 191]
    assert sent[: len(got)] == got and len(sent) - len(got) < 10  # the last few in flight
    stamps = [t for t, _ in onboard]
    assert stamps == sorted(stamps)


@pytest.mark.parametrize("scenario", ["fig3-5", "fig3-4"])
def test_body_rate_setpoints_recover_too(scenario):
    """setpoint_kind = "rates": the recovery goes out as FRD body rates (attitude ignored)."""
    params = load_params()
    params.reorientation.setpoint_kind = "rates"
    flight = fly(scenario, 2.0, companion="inprocess", params=params, noise=NOISE)
    recovery = [m for m in flight.setpoints if m.type_mask & 0b1000_0000]  # attitude ignored
    assert len(recovery) > 20
    assert max(math.hypot(m.body_roll_rate, m.body_pitch_rate) for m in recovery) > 1.0
    t_rec = next(m.time_usec * 1e-6 for m in flight.status if m.phase == 5)
    assert flight.tilt()[int(np.searchsorted(flight.t, t_rec))] < 0.3  # upright when it says so
    assert np.max(flight.positions[:, 2]) < 0.0
