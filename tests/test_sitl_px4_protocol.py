"""PX4 behaviour of the SITL seen through pymavlink's codec, flown in-process on the free clock:
full STATUSTEXT, typed parameters, message intervals, Return, DO_REPOSITION, DO_CHANGE_SPEED,
the mission protocol, and forwarding between endpoints.

Every message goes through pymavlink's encoder into the server and every reply comes back as
bytes parsed by pymavlink, as over UDP, but without sockets or the wall clock, so the flights
take a fraction of their simulated time."""

from __future__ import annotations

import math
import struct
from collections import Counter

import numpy as np
import pytest

from bridge.dialect import load as load_dialect
from bridge.statustext import CHUNK, StatusTextSender, chunks, reassemble
from sitl.control.gains import load_controllers
from sitl.server import telemetry as tm
from sitl.server.server import ServerOptions, SitlServer
from sitl.server.sitl_scenario import load_sitl_scenario
from sitl.vehicle import load_vehicle

DIALECT = load_dialect()


class Endpoint:
    """One endpoint of the server: a ground station's codec on the other side of a link."""

    url = "in-process"

    def __init__(self, system=255, component=190):
        self.mav = DIALECT.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = DIALECT.MAVLink(None)  # what the server sends
        self.parser.robust_parsing = True
        self.server_side = DIALECT.MAVLink(None)  # what this end sends, as the server reads it
        self.server_side.robust_parsing = True
        self.inbox: list = []  # what the server sent here, parsed
        self.outbox = bytearray()  # what this end sends, read by the server

    # the Link interface the server uses
    def fileno(self):
        return None

    def write(self, buf: bytes) -> None:
        self.inbox += [m for m in self.parser.parse_buffer(buf) or [] if m.get_type() != "BAD_DATA"]

    def receive(self, dropped: Counter):
        data, self.outbox = bytes(self.outbox), bytearray()
        for m in self.server_side.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA":
                yield m

    def close(self) -> None:
        pass

    # the ground station's side
    def send(self, msg) -> None:
        self.outbox += msg.pack(self.mav)

    def take(self, kind: str | None = None) -> list:
        got = [m for m in self.inbox if kind is None or m.get_type() == kind]
        self.inbox = [m for m in self.inbox if not (kind is None or m.get_type() == kind)]
        return got


def make_server(scenario="ground", endpoints=1, **options):
    sc = load_sitl_scenario(scenario)
    opts = ServerOptions(endpoints=(), clock="free", quiet=True, noise=False, **options)
    server = SitlServer(load_vehicle(sc.vehicle), load_controllers(), sc, opts)
    ends = [Endpoint() for _ in range(endpoints)]
    for e in ends:
        server.attach(e)
    return server, ends


def run(server, seconds, until=lambda: False):
    end = server.sim.t + seconds
    while server.sim.t < end - 1e-9:
        server.step()
        if until():
            return True
    return False


def command(server, gcs, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    gcs.send(gcs.mav.command_long_encode(1, 1, cmd, 0, *p))
    server.step()
    acks = [m for m in gcs.take("COMMAND_ACK") if m.command == cmd]
    assert acks, f"no COMMAND_ACK for {cmd}"
    return acks[-1].result


def take_off(server, gcs, altitude=2.0):
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", altitude, 9))
    assert command(server, gcs, 400, 1) == 0
    assert command(server, gcs, 22) == 0
    assert run(server, 20.0, lambda: server.cmd.mode.name == "HOLD")


def texts(gcs) -> list[str]:
    return reassemble(gcs.take("STATUSTEXT"))


# ----- STATUSTEXT ------------------------------------------------------------------------
@pytest.mark.parametrize("length", [0, 1, 49, 50, 51, 99, 100, 101, 399])
def test_statustext_chunks_reassemble_to_the_text(length):
    text = "".join(chr(ord("a") + i % 26) for i in range(length))
    parts = chunks(text)
    assert all(len(p) <= CHUNK for p in parts)
    assert len(parts[-1]) < CHUNK or len(parts) == 1  # a receiver knows where it ends
    mav = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
    sender = StatusTextSender(mav)
    parser = DIALECT.MAVLink(None)
    wire = b"".join(m.pack(mav) for m in sender.messages(6, text))
    msgs = parser.parse_buffer(wire)
    assert reassemble(msgs) == [text]
    ids = {m.id for m in msgs}
    assert ids == ({0} if length <= CHUNK else {1})  # one id per chunked text, 0 if whole


def test_statustext_never_splits_a_character_and_caps_a_flood():
    text = "Wall normal ê_N " + "é" * 40  # two-byte characters across the 50-byte boundary
    assert all(p.decode() for p in chunks(text))  # each chunk decodes on its own
    assert "".join(p.decode() for p in chunks(text)) == text
    flood = chunks("x" * 10_000)
    assert len(flood) <= 9 and (flood[-1].decode().endswith("…") or flood[-1] == b"")


def test_long_sitl_texts_arrive_whole_reason_first():
    server, (gcs,) = make_server()
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MPC_TILTMAX_AIR", 150.0, 9))
    server.step()
    (said,) = texts(gcs)
    assert said.startswith("Out of range")  # the reason first
    assert said.endswith("allowed [20, 89] deg") and len(said) > CHUNK  # and nothing lost
    assert server.params["MPC_TILTMAX_AIR"].get() != 150.0


# ----- parameters ------------------------------------------------------------------------
def test_param_set_is_checked_against_the_parameter_type():
    server, (gcs,) = make_server()
    as_int32 = struct.unpack("<f", struct.pack("<i", 5))[0]  # 5 byte-wise: 7.0e-45 as REAL32
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", as_int32, 6))
    server.step()
    assert server.cmd.params["MIS_TAKEOFF_ALT"] == 2.5  # unchanged
    (said,) = texts(gcs)
    assert said.startswith("Wrong type for MIS_TAKEOFF_ALT: INT32 sent, it is REAL32")
    (value,) = gcs.take("PARAM_VALUE")
    assert value.param_type == 9 and value.param_value == 2.5  # the value in force
    # an integer parameter takes INT32 bytes, and answers with them
    gcs.send(gcs.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", as_int32, 6))
    server.step()
    assert server.cmd.params["COM_OBL_RC_ACT"] == 5
    (value,) = gcs.take("PARAM_VALUE")
    assert value.param_type == 6 and struct.pack("<f", value.param_value) == struct.pack("<i", 5)
    gcs.send(gcs.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", 4.0, 9))  # a float for an int
    server.step()
    assert server.cmd.params["COM_OBL_RC_ACT"] == 5 and texts(gcs)[0].startswith("Wrong type")


# ----- message intervals -----------------------------------------------------------------
def test_message_intervals_are_reported_and_impossible_rates_refused():
    server, (gcs,) = make_server()
    imu = DIALECT.MAVLINK_MSG_ID_HIGHRES_IMU
    assert command(server, gcs, 510, imu) == 0  # GET_MESSAGE_INTERVAL
    (interval,) = gcs.take("MESSAGE_INTERVAL")
    assert (interval.message_id, interval.interval_us) == (imu, 5000)
    assert command(server, gcs, 511, imu, 1000) == 2  # 1 kHz: denied, not pretended
    assert "at most 200 Hz" in texts(gcs)[0]
    command(server, gcs, 510, imu)
    assert gcs.take("MESSAGE_INTERVAL")[0].interval_us == 5000  # unchanged
    assert command(server, gcs, 511, DIALECT.MAVLINK_MSG_ID_GPS_RAW_INT, -1) == 0  # stop
    command(server, gcs, 510, DIALECT.MAVLINK_MSG_ID_GPS_RAW_INT)
    assert gcs.take("MESSAGE_INTERVAL")[0].interval_us == -1
    command(server, gcs, 510, 31337)
    assert gcs.take("MESSAGE_INTERVAL")[0].interval_us == 0  # not a stream of ours


# ----- Return, reposition, speed ---------------------------------------------------------
def test_reposition_change_speed_then_return_lands_at_home_and_disarms_after_the_delay():
    server, (gcs,) = make_server()
    take_off(server, gcs)
    home = server.cmd.home.copy()
    # DO_REPOSITION (COMMAND_INT, global frame, AMSL) 1.0 m north, 0.5 m east, 3 m above home
    lat, lon = (round(v * 1e7) for v in _latlon(1.0, 0.5))
    gcs.send(gcs.mav.command_int_encode(1, 1, 5, 192, 0, 0, 0.5, 1, 0, math.nan, lat, lon,
                                        tm.HOME_ALT + 3.0))  # fmt: skip
    server.step()
    assert gcs.take("COMMAND_ACK")[-1].result == 0
    assert server.cmd.mode.name == "HOLD"
    speeds = []
    run(server, 3.0, lambda: speeds.append(np.linalg.norm(server.sim.velocity[0:2])) or False)
    # param 1, the ground speed asked for, not MPC_XY_CRUISE's 5 m/s: up to it on this short
    # leg, along the jerk-limited profile, without overshoot
    assert 0.4 < max(speeds) < 0.55
    assert run(server, 15.0, lambda: np.linalg.norm(server.sim.y[0:3] - [1.0, 0.5, -3.0]) < 0.1)
    assert command(server, gcs, 178, 1, 2.0, -1) == 0  # DO_CHANGE_SPEED ground 2 m/s
    assert server.cmd.nav.speed() == 2.0
    # … for Hold's legs: Return flies MPC_XY_CRUISE again, as PX4
    # Return: RTL_RETURN_ALT (3 m) is already reached, so straight home, then land there
    assert command(server, gcs, 20) == 0
    assert server.cmd.mode.name == "RTL"
    assert server.cmd.nav.speed() == server.cmd.params["MPC_XY_CRUISE"]
    assert run(server, 30.0, lambda: server.cmd.landed)
    touched = server.sim.t
    assert np.linalg.norm(server.sim.y[0:2] - home[0:2]) < 0.15
    assert server.cmd.armed  # PX4 waits COM_DISARM_LAND before disarming
    assert run(server, 5.0, lambda: not server.cmd.armed)
    assert server.sim.t - touched == pytest.approx(2.0, abs=0.011)
    said = texts(gcs)
    assert "Landing detected" in said and "Disarmed by auto disarm on land" in said


def test_return_and_reposition_are_refused_on_the_ground_with_a_reason():
    server, (gcs,) = make_server()
    assert command(server, gcs, 20) == 2
    assert texts(gcs) == ["Return refused: not in the air"]
    assert command(server, gcs, 176, 1, 4, 5) == 2  # DO_SET_MODE AUTO.RTL, the same rule
    gcs.send(gcs.mav.command_int_encode(1, 1, 5, 192, 0, 0, -1, 1, 0, math.nan, 0, 0, 70))
    server.step()
    assert gcs.take("COMMAND_ACK")[-1].result == 2


# ----- the mission protocol ----------------------------------------------------------------
def _latlon(north, east):
    lat = tm.HOME_LAT + math.degrees(north / tm.EARTH_RADIUS)
    lon = tm.HOME_LON + math.degrees(east / (tm.EARTH_RADIUS * math.cos(math.radians(tm.HOME_LAT))))
    return lat, lon


def _item(mav, seq, command, north=0.0, east=0.0, up=0.0, frame=6, params=(0, 0, 0, math.nan)):
    lat, lon = (round(v * 1e7) for v in _latlon(north, east)) if frame != 2 else (0, 0)
    return mav.mission_item_int_encode(1, 1, seq, frame, command, 0, 1, *params, lat, lon, up, 0)


def upload(server, gcs, items):
    gcs.send(gcs.mav.mission_count_encode(1, 1, len(items), 0))
    for _ in range(len(items) + 1):
        server.step()
        for req in gcs.take("MISSION_REQUEST_INT"):
            gcs.send(items[req.seq])
    server.step()
    return gcs.take("MISSION_ACK")


def test_mission_upload_download_clear_and_a_bad_item_refused():
    server, (gcs, other) = make_server(endpoints=2)
    items = [_item(gcs.mav, 0, 16, 0.5, 0.0, 2.0), _item(gcs.mav, 1, 178, frame=2,
             params=(1, 1.0, -1, 0)), _item(gcs.mav, 2, 21, 0.0, 0.0, 0.0)]  # fmt: skip
    (ack,) = upload(server, gcs, items)
    assert ack.type == 0 and len(server.mission.items) == 3
    assert texts(gcs) == ["Mission accepted: 3 items"]
    gcs.send(gcs.mav.mission_request_list_encode(1, 1, 0))
    server.step()
    (count,) = gcs.take("MISSION_COUNT")
    assert count.count == 3
    got = []
    for seq in range(3):
        gcs.send(gcs.mav.mission_request_int_encode(1, 1, seq, 0))
        server.step()
        got += gcs.take("MISSION_ITEM_INT")
    for sent, back in zip(items, got, strict=True):
        assert (back.seq, back.command, back.frame, back.x, back.y, back.z) == (
            sent.seq, sent.command, sent.frame, sent.x, sent.y, sent.z)  # fmt: skip
    gcs.send(gcs.mav.mission_ack_encode(1, 1, 0, 0))
    # a camera item (2000) is not flown here: refused whole, the plan kept, the reason said
    (ack,) = upload(server, gcs, [items[0], _item(gcs.mav, 1, 2000, frame=2)])
    assert ack.type == 3 and len(server.mission.items) == 3  # MAV_MISSION_UNSUPPORTED
    assert texts(gcs) == ["Mission rejected: item 1: command 2000 not supported"]
    # geofence uploads are refused, their download is empty (a PX4 without a fence)
    gcs.send(gcs.mav.mission_count_encode(1, 1, 2, 1))
    server.step()
    assert gcs.take("MISSION_ACK")[0].type == 3
    gcs.send(gcs.mav.mission_request_list_encode(1, 1, 1))
    server.step()
    assert gcs.take("MISSION_COUNT")[0].count == 0
    gcs.send(gcs.mav.mission_clear_all_encode(1, 1, 0))
    server.step()
    assert gcs.take("MISSION_ACK")[0].type == 0 and server.mission.items == []
    # the protocol is between the ground station and the autopilot: not forwarded to others
    assert not [m for m in other.inbox if m.get_type().startswith("MISSION_")
                and m.get_srcSystem() == 255]  # fmt: skip


def test_mission_from_the_ground_takes_off_reports_progress_and_lands_at_the_end():
    server, (gcs,) = make_server()
    items = [
        _item(gcs.mav, 0, 16, 0.0, 0.0, 2.0),
        _item(gcs.mav, 1, 16, 0.8, 0.4, 2.5),
        _item(gcs.mav, 2, 178, frame=2, params=(1, 0.5, -1, 0)),
        _item(gcs.mav, 3, 16, 0.2, 0.8, 2.0),
        gcs.mav.mission_item_int_encode(1, 1, 4, 6, 21, 0, 1, 0, 0, 0, math.nan, 0, 0, 0.0, 0),
    ]  # fmt: skip  (land where it is: x = y = 0)
    assert upload(server, gcs, items)[0].type == 0
    assert command(server, gcs, 400, 1) == 0
    assert command(server, gcs, 300, 0, 0) == 0  # MAV_CMD_MISSION_START
    assert server.cmd.mode.name == "MISSION"
    speeds = set()
    assert run(server, 60.0, lambda: speeds.add(server.cmd.nav.cruise) or (
        server.cmd.landed and not server.cmd.armed))  # fmt: skip
    reached = [m.seq for m in gcs.take("MISSION_ITEM_REACHED")]
    assert reached == [0, 1, 3]  # the waypoints, in order (DO_CHANGE_SPEED has no place)
    assert np.linalg.norm(server.sim.y[0:2] - [0.2, 0.8]) < 0.15  # landed at the last one
    current = gcs.take("MISSION_CURRENT")
    assert {m.seq for m in current} >= {0, 1, 3, 4} and current[-1].total == 5
    assert 0.5 in speeds  # the plan's DO_CHANGE_SPEED, flown …
    assert server.cmd.nav.cruise is None  # … and over with the mission


# ----- forwarding ----------------------------------------------------------------------------
def test_forwarding_between_endpoints_follows_px4_rules():
    server, (companion, gcs) = make_server(endpoints=2)
    companion.mav.srcSystem, companion.mav.srcComponent = 1, 191
    companion.send(companion.mav.statustext_encode(6, b"CRP: collision", 0, 0))
    companion.send(companion.mav.named_value_float_encode(0, b"crp_cri", -0.8))
    companion.send(companion.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    gcs.send(gcs.mav.command_long_encode(1, 191, 31010, 0, 0, 0, 0, 0, 0, 0, 0))  # to the companion
    server.step()
    from_companion = [m for m in gcs.inbox if m.get_srcComponent() == 191]
    assert {m.get_type() for m in from_companion} == {"STATUSTEXT", "NAMED_VALUE_FLOAT"}
    assert server.cmd.armed  # the command for the autopilot was taken here, not passed on
    to_companion = [m for m in companion.inbox if m.get_srcSystem() == 255]
    assert [m.command for m in to_companion if m.get_type() == "COMMAND_LONG"] == [31010]
    # nothing comes back where it came from
    assert not [m for m in companion.inbox if m.get_srcComponent() == 191]
    # a frame of our own coming back (a looped link) is not passed on again
    loops = server.router.loops
    echo = server.mav.statustext_encode(6, b"an echo of the autopilot", 0, 0)
    gcs.outbox += echo.pack(server.mav)
    companion.take()
    server.step()
    assert server.router.loops == loops + 1
    assert "an echo of the autopilot" not in [m.text for m in companion.take("STATUSTEXT")]
    # the same frame arriving twice (a ground station that also forwards) goes on once
    twice = gcs.mav.named_value_float_encode(7, b"gcs_value", 1.0).pack(gcs.mav)
    gcs.outbox += twice + twice
    server.step()
    assert len([m for m in companion.take("NAMED_VALUE_FLOAT") if m.name == "gcs_value"]) == 1


def test_do_land_start_jumps_to_the_plans_landing_sequence():
    server, (gcs,) = make_server()
    items = [_item(gcs.mav, 0, 16, 1.0, 0.0, 2.0), _item(gcs.mav, 1, 16, 1.0, 1.0, 2.0),
             _item(gcs.mav, 2, 189, frame=2), _item(gcs.mav, 3, 16, 0.3, 0.3, 1.5),
             _item(gcs.mav, 4, 21, 0.3, 0.3, 0.0)]  # fmt: skip
    assert command(server, gcs, 189) == 2  # no plan yet: refused, and said why
    assert "no DO_LAND_START" in texts(gcs)[0]
    assert upload(server, gcs, items)[0].type == 0
    take_off(server, gcs)
    assert command(server, gcs, 189) == 0  # MAV_CMD_DO_LAND_START
    assert server.cmd.mode.name == "MISSION"
    assert run(server, 40.0, lambda: server.cmd.landed)
    assert [m.seq for m in gcs.take("MISSION_ITEM_REACHED")] == [3]  # 0 and 1 were skipped
    assert np.linalg.norm(server.sim.y[0:2] - [0.3, 0.3]) < 0.15


def test_land_with_auto_disarm_off_stays_armed_and_idle_on_the_ground():
    server, (gcs,) = make_server()
    take_off(server, gcs)
    gcs.send(gcs.mav.param_set_encode(1, 1, b"COM_DISARM_LAND", -1.0, 9))  # PX4: never
    assert command(server, gcs, 21) == 0  # MAV_CMD_NAV_LAND
    assert run(server, 20.0, lambda: server.cmd.landed)
    run(server, 5.0)
    assert server.cmd.armed and server.cmd.landed and server.on_ground  # idle, not lifting
    assert np.all(server.rotor_cmd <= server.sim.vehicle.omega_min + 1e-6)


def test_pause_and_continue_a_mission_from_its_current_item():
    server, (gcs,) = make_server()
    items = [_item(gcs.mav, 0, 16, 0.0, 0.0, 2.0), _item(gcs.mav, 1, 16, 1.0, 0.0, 2.0),
             _item(gcs.mav, 2, 16, 1.0, 1.0, 2.0)]  # fmt: skip
    assert upload(server, gcs, items)[0].type == 0
    assert command(server, gcs, 193, 0) == 2  # nothing to pause
    assert command(server, gcs, 400, 1) == 0
    assert command(server, gcs, 300) == 0
    assert run(server, 30.0, lambda: server.mission.current == 1)
    assert command(server, gcs, 193, 0) == 0  # pause: Hold where it is
    assert server.cmd.mode.name == "HOLD"
    run(server, 2.0)
    assert command(server, gcs, 193, 1) == 0  # continue: item 1 onwards, not from the start
    assert run(server, 30.0, lambda: server.cmd.nav.finished)
    reached = [m.seq for m in gcs.take("MISSION_ITEM_REACHED")]
    assert reached[0] == 0 and reached[-2:] == [1, 2]


def test_mission_speed_item_is_kept_to_without_overshoot_and_ends_with_the_mission():
    """A 2.0 m/s DO_CHANGE_SPEED: the leg peaks at 2.0 m/s (the jerk-limited profile, with its
    acceleration fed forward; it peaked at 2.48 before), and a goto after the mission flies
    MPC_XY_CRUISE again (the issue saw the mission's 1.0 m/s persist)."""
    server, (gcs,) = make_server()
    take_off(server, gcs)
    items = [_item(gcs.mav, 0, 178, params=(1, 2.0, -1, 0), frame=2),
             _item(gcs.mav, 1, 16, north=-10.0, up=2.0)]  # fmt: skip
    assert upload(server, gcs, items)[-1].type == 0
    assert command(server, gcs, 300, 0, 1) == 0
    peak = []
    assert run(server, 30.0, lambda: peak.append(float(np.linalg.norm(server.sim.velocity[:2])))
               or server.cmd.nav.finished)  # fmt: skip
    assert 1.9 < max(peak) <= 2.0 * 1.02
    assert server.cmd.nav.speed() == 2.0
    lat, lon = (round(v * 1e7) for v in _latlon(-10.0, 4.0))
    gcs.send(gcs.mav.command_int_encode(1, 1, 6, 192, 0, 0, -1, 1, 0, math.nan, lat, lon, 2.0))
    server.step()
    assert gcs.take("COMMAND_ACK")[-1].result == 0
    assert server.cmd.nav.leg.speed == server.cmd.params["MPC_XY_CRUISE"]


def test_px4_default_streams_and_parameters_mavsdk_examples_read():
    """ODOMETRY 30 Hz, SCALED_PRESSURE 1 Hz and WIND_COV 10 Hz, as PX4's onboard link sends them
    by default; ACTUATOR_OUTPUT_STATUS when asked for; MPC_XY_VEL_MAX, COM_RC_LOSS_T and the
    link-loss actions readable, MPC_XY_VEL_MAX bounding a goto's speed."""
    server, (gcs,) = make_server()
    gcs.take()
    run(server, 2.0)
    got = gcs.take()
    seen = Counter(m.get_type() for m in got)
    # (30 Hz on the 200 Hz clock: every 7th sample, 28.6 Hz)
    assert abs(seen["ODOMETRY"] - 57) <= 1 and (seen["SCALED_PRESSURE"], seen["WIND_COV"]) == (
        2,
        20,
    )
    assert seen["ACTUATOR_OUTPUT_STATUS"] == 0
    odo = [m for m in got if m.get_type() == "ODOMETRY"][-1]
    assert (odo.frame_id, odo.child_frame_id) == (1, 12)  # LOCAL_NED, BODY_FRD
    assert command(server, gcs, 511, 375, 1e5) == 0  # ACTUATOR_OUTPUT_STATUS at 10 Hz
    run(server, 1.0)
    outputs = gcs.take("ACTUATOR_OUTPUT_STATUS")
    assert len(outputs) == 10 and outputs[-1].active == 0b1111
    values = {}
    for name in ("MPC_XY_VEL_MAX", "COM_RC_LOSS_T", "NAV_RCL_ACT", "NAV_DLL_ACT", "MPC_JERK_AUTO"):
        gcs.send(gcs.mav.param_request_read_encode(1, 1, name.encode(), -1))
        server.step()
        (m,) = gcs.take("PARAM_VALUE")
        values[name] = m.param_value if m.param_type == 9 else struct.unpack(
            "<i", struct.pack("<f", m.param_value))[0]  # fmt: skip
    assert values == {"MPC_XY_VEL_MAX": 12.0, "COM_RC_LOSS_T": 0.5, "NAV_RCL_ACT": 2,
                      "NAV_DLL_ACT": 0, "MPC_JERK_AUTO": 4.0}  # fmt: skip
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", 1.0, 9))
    take_off(server, gcs)
    lat, lon = (round(v * 1e7) for v in _latlon(-6.0, 0.0))
    gcs.send(gcs.mav.command_int_encode(1, 1, 6, 192, 0, 0, -1, 1, 0, math.nan, lat, lon, 2.0))
    server.step()
    assert server.cmd.nav.leg.speed == 1.0  # MPC_XY_CRUISE 5 m/s bounded by MPC_XY_VEL_MAX
