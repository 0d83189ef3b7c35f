"""sitl.server.telemetry's table: one encoder per MAVLink stream, each handed the server's
read-only view (TelemetryView), never the server."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.control.gains import load_controllers
from sitl.server import telemetry
from sitl.server.server import ServerOptions, SitlServer
from sitl.server.sitl_scenario import load_sitl_scenario
from sitl.vehicle import load_vehicle


@pytest.fixture(scope="module")
def server():
    sc = load_sitl_scenario("ground")
    s = SitlServer(load_vehicle(sc.vehicle), load_controllers(), sc,
                   ServerOptions(endpoints=(), clock="free", quiet=True, noise=False))  # fmt: skip
    for _ in range(3):
        s.step()
    yield s
    s.close()


@pytest.mark.parametrize("name", list(telemetry.STREAMS))
def test_each_stream_encodes_its_own_message_from_the_view(server, name):
    msg = telemetry.build(server.mav, name, server.view)
    assert msg.get_type() == name
    # it packs as the dialect defines the message (every field of the right type and range)
    assert server.mav.parse_char(msg.pack(server.mav)).get_type() == name


def test_the_default_rates_are_the_tables(server):
    rates = telemetry.StreamRates(server.dialect)
    on_request = {n for n, s in telemetry.STREAMS.items() if s.rate is None}
    assert on_request == {"AUTOPILOT_VERSION"}
    assert list(rates.every) == [n for n in telemetry.STREAMS if n not in on_request]
    for name, every in rates.every.items():
        rate = telemetry.STREAMS[name].rate
        assert every == (round(telemetry.SAMPLE_RATE / rate) if rate > 0 else 0)
    assert telemetry.build(server.mav, "NOT_A_STREAM", server.view) is None


def test_the_view_reports_the_state_and_cannot_change_it(server):
    v = server.view
    assert v.t == server.sim.t
    assert np.array_equal(v.state.position, server.sim.position)
    with pytest.raises(ValueError, match="read-only"):
        v.state.position[2] = -10.0
    home = v.home
    home[2] = -10.0  # a copy: the commander's home stays
    assert server.cmd.home[2] != -10.0
    with pytest.raises(AttributeError):
        v.armed = True
    alt = telemetry.build(server.mav, "ALTITUDE", v)
    assert alt.altitude_local == pytest.approx(-server.sim.position[2], abs=1e-6)
    assert math.isfinite(alt.bottom_clearance)  # the ground is simulated
