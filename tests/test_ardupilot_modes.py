"""ArduCopter's modes and their rules, through pymavlink's codec on the free clock: the mode
numbers in HEARTBEAT, where arming is allowed, BRAKE (MAVSDK's hold()), STABILIZE, attitude
targets in GUIDED, and AUTO with item 0 as home."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.statustext import reassemble
from sitl.rotations import euler_from_quat
from sitl.server import telemetry as tm
from sitl.server.server import personality
from tests.test_ardupilot_guided import CUSTOM, USE_VELOCITY, ack, position_target, settled
from tests.test_sitl_px4_protocol import make_server, run

NUMBERS = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
           "LAND": 9, "POSHOLD": 16, "BRAKE": 17, "GUIDED_NOGPS": 20}  # fmt: skip
FAILED = 4


def heartbeat_mode(server, gcs) -> int:
    run(server, 1.01)
    return gcs.take("HEARTBEAT")[-1].custom_mode


def ardu():
    return make_server(personality=personality("ardupilot"))


def fly_guided(server, gcs, alt=2.0):
    assert ack(server, gcs, 176, CUSTOM, 4) == 0
    assert ack(server, gcs, 400, 1) == 0
    assert ack(server, gcs, 22, 0, 0, 0, 0, 0, 0, alt) == 0
    assert run(server, 20.0, lambda: server.cmd.mode.name == "HOLD")
    assert run(server, 20.0, settled(server, np.array([0.0, 0.0, -alt])))
    gcs.take()


@pytest.mark.parametrize("name", ["STABILIZE", "ALT_HOLD", "LOITER", "POSHOLD", "BRAKE",
                                  "GUIDED", "GUIDED_NOGPS", "RTL", "LAND"])  # fmt: skip
def test_each_mode_is_entered_shown_and_armed_as_arducopter_allows(name):
    server, (gcs,) = ardu()
    assert ack(server, gcs, 176, CUSTOM, NUMBERS[name]) == 0
    assert heartbeat_mode(server, gcs) == NUMBERS[name]
    result = ack(server, gcs, 400, 1)
    if name in ("BRAKE", "RTL", "LAND"):  # ArduCopter: not armable
        assert result == FAILED and not server.cmd.armed
        assert "Arm: Mode not armable" in reassemble(gcs.take("STATUSTEXT"))
    else:
        assert result == 0 and server.cmd.armed
        run(server, 2.0)
        assert server.cmd.landed  # arming alone does not take off
    assert heartbeat_mode(server, gcs) == NUMBERS[name]


def test_unflown_and_auto_without_mission_fail():
    server, (gcs,) = ardu()
    assert ack(server, gcs, 176, CUSTOM, 1) == FAILED  # ACRO: not flown here
    assert ack(server, gcs, 176, CUSTOM, 3) == FAILED  # AUTO: no mission
    assert heartbeat_mode(server, gcs) == NUMBERS["LOITER"]


def test_brake_stops_a_moving_vehicle_and_holds():
    server, (gcs,) = ardu()
    fly_guided(server, gcs)
    position_target(gcs, 1, USE_VELOCITY, vel=(-1.5, 0.0, 0.0))
    run(server, 2.5)
    assert server.sim.velocity[0] < -1.2
    assert ack(server, gcs, 176, CUSTOM, NUMBERS["BRAKE"]) == 0
    run(server, 3.0)
    assert np.linalg.norm(server.sim.velocity) < 0.05
    stop = server.cmd.position_now
    run(server, 3.0)
    assert np.linalg.norm(server.cmd.position_now - stop) < 0.05
    assert heartbeat_mode(server, gcs) == NUMBERS["BRAKE"]
    # GUIDED targets are not flown in BRAKE
    position_target(gcs, 1, USE_VELOCITY, vel=(-1.0, 0.0, 0.0))
    run(server, 2.0)
    assert np.linalg.norm(server.sim.velocity) < 0.05


def test_attitude_target_in_guided_and_stabilize_in_the_air():
    server, (gcs,) = ardu()
    fly_guided(server, gcs)
    hover = server.params["MOT_THST_HOVER"].get()
    roll = math.radians(5.0)
    q = [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]
    for _ in range(40):  # 2 s of targets at 20 Hz
        gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 0b111, q, 0, 0, 0, hover))
        run(server, 0.05)
    assert euler_from_quat(server.sim.y[6:10])[0] == pytest.approx(roll, abs=0.02)
    assert heartbeat_mode(server, gcs) == NUMBERS["GUIDED"]
    # thrust ignored: ArduCopter refuses the target and holds
    gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 0b111 | 64, q, 0, 0, 0, hover))
    run(server, 4.0)
    assert server.cmd.mode.name == "HOLD"
    assert np.linalg.norm(server.sim.velocity) < 0.1
    # STABILIZE in the air: level, holding its weight
    assert ack(server, gcs, 176, CUSTOM, NUMBERS["STABILIZE"]) == 0
    z = server.cmd.position_now[2]
    run(server, 3.0)
    assert abs(server.cmd.position_now[2] - z) < 0.5
    assert abs(euler_from_quat(server.sim.y[6:10])[0]) < 0.02
    assert heartbeat_mode(server, gcs) == NUMBERS["STABILIZE"]


def _upload(server, gcs, items):
    gcs.send(gcs.mav.mission_count_encode(1, 1, len(items), 0))
    server.step()
    for it in items:
        gcs.send(it)
        server.step()
    assert gcs.take("MISSION_ACK")[-1].type == 0


def _wp(gcs, seq, north, east, up, command=16, frame=6):
    lat, lon = tm.ned_to_geodetic((north, east, 0.0))[:2]
    return gcs.mav.mission_item_int_encode(1, 1, seq, frame, command, 0, 1, 0, 0, 0, math.nan,
                                           lat, lon, up, 0)  # fmt: skip


def test_auto_treats_item_zero_as_home_and_needs_a_take_off_on_the_ground():
    server, (gcs,) = ardu()
    home = _wp(gcs, 0, 0.0, 0.0, 0.0, frame=0)  # item 0: home, as MAVProxy's wp load sends it
    _upload(server, gcs, [home, _wp(gcs, 1, -2.0, 1.0, 2.5), _wp(gcs, 2, -2.0, -1.0, 2.5)])
    assert ack(server, gcs, 400, 1) == 0  # in LOITER
    assert ack(server, gcs, 176, CUSTOM, 3) == FAILED  # armed on the ground, no take-off item
    assert "Missing Takeoff Cmd" in " ".join(reassemble(gcs.take("STATUSTEXT")))
    # in the air, AUTO flies items 1 and 2, never towards home's 0 m
    assert ack(server, gcs, 176, CUSTOM, 4) == 0
    assert ack(server, gcs, 22, 0, 0, 0, 0, 0, 0, 2.0) == 0
    assert run(server, 20.0, lambda: server.cmd.mode.name == "HOLD")
    assert ack(server, gcs, 176, CUSTOM, 3) == 0
    lowest = []
    assert run(server, 40.0, lambda: lowest.append(server.cmd.position_now[2]) or
               server.cmd.nav.finished)  # fmt: skip
    reached = [m.seq for m in gcs.take("MISSION_ITEM_REACHED")]
    assert reached == [1, 2]
    assert max(lowest) < -1.5  # never descended towards item 0's altitude
    assert np.linalg.norm(server.cmd.position_now - [-2.0, -1.0, -2.5]) < 0.3
    assert heartbeat_mode(server, gcs) == NUMBERS["AUTO"]


def test_arducopter_parameters_names_units_and_c_cast_encoding():
    """ArduCopter's names and units, live; integers carry float(value) (not PX4's bytes), a
    PARAM_SET of another type is cast, and PX4's names are absent."""
    server, (gcs,) = ardu()

    def read(name):
        gcs.send(gcs.mav.param_request_read_encode(1, 1, name.encode(), -1))
        server.step()
        got = [m for m in gcs.take("PARAM_VALUE") if m.param_id == name]
        return got[-1] if got else None

    speed = read("WPNAV_SPEED")
    assert speed.param_value == pytest.approx(server.cmd.params["MPC_XY_CRUISE"] * 100.0)
    assert speed.param_type == 9  # REAL32
    delay = read("DISARM_DELAY")
    assert delay.param_type == 4 and delay.param_value == 2.0  # INT16 2 s, as the float 2.0
    assert read("GUID_OPTIONS").param_value == 8.0 and read("GUID_OPTIONS").param_type == 6
    assert read("SR0_EXTRA1").param_value == 200.0  # ATTITUDE's stream rate in force, Hz
    assert read("RTL_ALT").param_value == pytest.approx(300.0)  # cm
    imu = server.sim.vehicle.imu
    assert read("INS_GYRO_RATE").param_value == imu.rate
    assert read("INS_POS1_Z").param_value == pytest.approx(imu.position[2])
    for px4_name in ("MPC_XY_CRUISE", "MC_AIRMODE", "COM_OF_LOSS_T", "MIS_TAKEOFF_ALT"):
        assert read(px4_name) is None
    # WPNAV_SPEED 150 cm/s flies GUIDED legs at 1.5 m/s; DISARM_DELAY set as a REAL32 is cast
    gcs.send(gcs.mav.param_set_encode(1, 1, b"WPNAV_SPEED", 150.0, 9))
    gcs.send(gcs.mav.param_set_encode(1, 1, b"DISARM_DELAY", 5.0, 9))
    server.step()
    values = {m.param_id: m.param_value for m in gcs.take("PARAM_VALUE")}
    assert values == {"WPNAV_SPEED": 150.0, "DISARM_DELAY": 5.0}
    assert server.cmd.params["MPC_XY_CRUISE"] == 1.5 and server.cmd.params["COM_DISARM_LAND"] == 5
    fly_guided(server, gcs)
    position_target(gcs, 1, 3576, pos=(-4.0, 0.0, -2.0))
    fastest = []
    run(server, 8.0, lambda: fastest.append(float(np.linalg.norm(server.sim.velocity))) and False)
    # the leg's jerk-limited profile cruises at 1.5 m/s (not the default 5), no faster
    assert server.cmd.nav.leg.speed == pytest.approx(1.5)
    assert 1.4 < max(fastest) <= 1.5 * 1.02


def test_loiter_and_mission_start_commands_change_arducopter_modes():
    server, (gcs,) = ardu()
    fly_guided(server, gcs)
    assert ack(server, gcs, 17) == 0  # MAV_CMD_NAV_LOITER_UNLIM: LOITER
    assert heartbeat_mode(server, gcs) == NUMBERS["LOITER"]
    assert ack(server, gcs, 300) == FAILED  # MISSION_START is AUTO: no mission here
    home = _wp(gcs, 0, 0.0, 0.0, 0.0, frame=0)
    _upload(server, gcs, [home, _wp(gcs, 1, -1.0, 0.0, 2.0)])
    assert ack(server, gcs, 300) == 0
    assert heartbeat_mode(server, gcs) == NUMBERS["AUTO"] and server.mission.current >= 1
