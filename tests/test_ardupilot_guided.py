"""ArduCopter's GUIDED as a companion or ground station drives it, through pymavlink's codec,
in-process on the free clock: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT with ArduPilot's
type masks and frames, MAV_CMD_NAV_TAKEOFF, DO_REPOSITION and "fly to here" (current = 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.rotations import yaw_from_quat
from sitl.server import telemetry as tm
from sitl.server.server import personality
from tests.test_sitl_px4_protocol import make_server, run

CUSTOM = 1  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
GUIDED, LOITER = 4, 5
USE_POSITION, USE_VELOCITY, USE_ACCEL, USE_POS_VEL = 3576, 3527, 3135, 3520
YAW_ONLY = 2559  # ArduCopter refuses a target that is a yaw alone
LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED = 1, 7, 8, 9
GLOBAL_RELATIVE_ALT_INT = 6


def ack(server, gcs, cmd, *params, kind="long", frame=0, x=0, y=0, z=0.0):
    p = list(params) + [0.0] * (4 - len(params))
    if kind == "long":
        p = list(params) + [0.0] * (7 - len(params))
        gcs.send(gcs.mav.command_long_encode(1, 1, cmd, 0, *p))
    else:
        gcs.send(gcs.mav.command_int_encode(1, 1, frame, cmd, 0, 0, *p[:4], x, y, z))
    server.step()
    acks = [m for m in gcs.take("COMMAND_ACK") if m.command == cmd]
    assert len(acks) == 1, f"{len(acks)} COMMAND_ACKs for {cmd}"
    return acks[0].result


def shown(server) -> str:
    return server.personality.mode_name(server.cmd.mode)


def position_target(gcs, frame, mask, pos=(0, 0, 0), vel=(0, 0, 0), acc=(0, 0, 0), yaw=0.0,
                    yaw_rate=0.0):  # fmt: skip
    gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 1, 1, frame, mask, *pos, *vel, *acc,
                                                          yaw, yaw_rate))  # fmt: skip


def here(server) -> np.ndarray:
    return server.cmd.position_now


def settled(server, target, tol=0.15):
    return lambda: (np.linalg.norm(here(server) - target) < tol
                    and np.linalg.norm(server.sim.velocity) < 0.1)  # fmt: skip


@pytest.fixture
def airborne():
    """ArduCopter in GUIDED, hovering 2 m above home after MAV_CMD_NAV_TAKEOFF."""
    server, (gcs,) = make_server(personality=personality("ardupilot"))
    assert ack(server, gcs, 176, CUSTOM, GUIDED) == 0 and shown(server) == "GUIDED"
    assert ack(server, gcs, 22, 0, 0, 0, 0, 0, 0, 2.0) == 4  # disarmed: FAILED
    assert ack(server, gcs, 400, 1) == 0
    assert ack(server, gcs, 22, 0, 0, 0, 0, 0, 0, 2.0) == 0
    assert run(server, 20.0, lambda: server.cmd.mode.name == "HOLD")  # take-off complete
    assert run(server, 20.0, settled(server, np.array([0.0, 0.0, -2.0])))
    assert shown(server) == "GUIDED"
    gcs.take()
    return server, gcs


def test_local_ned_frames_position_targets_fly_there(airborne):
    server, gcs = airborne
    # (the thesis wall is 1.5 m north of home: these flights keep south of it)
    target = np.array([-2.0, 1.0, -2.5])
    position_target(gcs, LOCAL_NED, USE_POSITION, pos=target)
    assert run(server, 20.0, settled(server, target))
    # LOCAL_OFFSET_NED: from the vehicle, NED axes
    position_target(gcs, LOCAL_OFFSET_NED, USE_POSITION, pos=(1.0, 0.0, 0.5))
    target = target + np.array([1.0, 0.0, 0.5])
    assert run(server, 20.0, settled(server, target))
    # turn to face east (yaw in LOCAL_NED is absolute), then BODY_OFFSET_NED 1 m forward
    position_target(gcs, LOCAL_NED, USE_POSITION & ~(1 << 10), pos=target, yaw=math.pi / 2)
    assert run(server, 10.0, lambda: abs(yaw_from_quat(server.sim.y[6:10]) - math.pi / 2)
               < 0.02)  # fmt: skip
    position_target(gcs, BODY_OFFSET_NED, USE_POSITION, pos=(1.0, 0.0, 0.0))
    target = target + np.array([0.0, 1.0, 0.0])
    assert run(server, 20.0, settled(server, target))
    assert not server.dropped


def test_velocity_target_moves_then_stops_after_guid_timeout(airborne):
    server, gcs = airborne
    start = here(server)
    # 1 m/s backwards in the body frame: south, the vehicle faces north
    position_target(gcs, BODY_NED, USE_VELOCITY, vel=(-1.0, 0.0, 0.0))
    run(server, 2.0)
    assert server.sim.velocity[0] == pytest.approx(-1.0, abs=0.1)
    # no new target: after GUID_TIMEOUT (3 s) ArduCopter stops and holds
    timeout = server.params["GUID_TIMEOUT"].get()
    run(server, timeout + 3.0)
    assert np.linalg.norm(server.sim.velocity) < 0.05
    moved = here(server) - start
    assert moved[0] == pytest.approx(-(timeout + 0.5), abs=0.8) and abs(moved[1]) < 0.1
    assert shown(server) == "GUIDED"


def test_acceleration_and_position_velocity_targets(airborne):
    server, gcs = airborne
    position_target(gcs, LOCAL_NED, USE_ACCEL, acc=(0.0, 0.5, 0.0))
    run(server, 2.0)
    assert server.sim.velocity[1] == pytest.approx(1.0, abs=0.2)  # 0.5 m/s² for 2 s
    # position + velocity: a point moving east at 0.5 m/s from 1 m east of home
    position_target(gcs, LOCAL_NED, USE_POS_VEL, pos=(0.0, 1.0, -2.0), vel=(0.0, 0.5, 0.0))
    run(server, 2.0)
    assert server.sim.velocity[1] == pytest.approx(0.5, abs=0.15)
    assert here(server)[1] == pytest.approx(2.0, abs=0.3)


def test_global_int_target_and_refused_targets(airborne):
    server, gcs = airborne
    lat, lon = tm.ned_to_geodetic((-3.0, -1.0, 0.0))[:2]
    gcs.send(gcs.mav.set_position_target_global_int_encode(0, 1, 1, GLOBAL_RELATIVE_ALT_INT,
                                                           USE_POSITION, lat, lon, 3.0, 0, 0, 0,
                                                           0, 0, 0, 0, 0))  # fmt: skip
    target = np.array([-3.0, -1.0, -3.0])
    assert run(server, 20.0, settled(server, target))
    # a velocity, then a yaw alone (refused: ArduCopter stops where it is)
    position_target(gcs, LOCAL_NED, USE_VELOCITY, vel=(0.0, 1.0, 0.0))
    run(server, 1.5)
    position_target(gcs, LOCAL_NED, YAW_ONLY, yaw=1.0)
    run(server, 4.0)
    assert np.linalg.norm(server.sim.velocity) < 0.05
    assert abs(here(server)[1] - target[1]) < 2.5  # braked, did not fly on
    assert any("refused" in why for why in server.dropped)
    # outside GUIDED targets are ignored
    assert ack(server, gcs, 176, CUSTOM, LOITER) == 0
    still = here(server)
    position_target(gcs, LOCAL_NED, USE_POSITION, pos=(0.0, 0.0, -2.0))
    run(server, 3.0)
    assert np.linalg.norm(here(server) - still) < 0.1


def test_fly_to_here_and_reposition(airborne):
    server, gcs = airborne
    lat, lon = tm.ned_to_geodetic((-2.0, 2.0, 0.0))[:2]
    gcs.send(gcs.mav.mission_item_int_encode(1, 1, 0, GLOBAL_RELATIVE_ALT_INT, 16, 2, 1, 0, 0, 0,
                                             0, lat, lon, 2.5, 0))  # fmt: skip
    server.step()
    (reply,) = gcs.take("MISSION_ACK")
    assert reply.type == 0  # MAV_MISSION_ACCEPTED
    assert run(server, 20.0, settled(server, np.array([-2.0, 2.0, -2.5])))
    assert server.mission.items == []  # a guided waypoint is not a mission
    # DO_REPOSITION (COMMAND_INT): in GUIDED it goes; outside GUIDED only with the flag
    lat, lon = tm.ned_to_geodetic((-1.0, 1.0, 0.0))[:2]
    assert ack(server, gcs, 192, -1, 0, 0, math.nan, kind="int", frame=6, x=lat, y=lon,
               z=2.0) == 0  # fmt: skip
    assert run(server, 20.0, settled(server, np.array([-1.0, 1.0, -2.0])))
    assert ack(server, gcs, 176, CUSTOM, LOITER) == 0
    assert ack(server, gcs, 192, -1, 0, 0, math.nan, kind="int", frame=6, x=lat, y=lon,
               z=3.0) == 2  # DENIED  # fmt: skip
    assert ack(server, gcs, 192, -1, 1, 0, math.nan, kind="int", frame=6, x=lat, y=lon,
               z=3.0) == 0  # fmt: skip
    assert shown(server) == "GUIDED"
    assert run(server, 20.0, settled(server, np.array([-1.0, 1.0, -3.0])))
    assert ack(server, gcs, 192, -1, 1, 0, math.nan, kind="int", frame=6, x=0, y=0, z=3.0) == 2
    # fly to here outside GUIDED: MISSION_ERROR
    assert ack(server, gcs, 176, CUSTOM, LOITER) == 0
    gcs.send(gcs.mav.mission_item_int_encode(1, 1, 0, GLOBAL_RELATIVE_ALT_INT, 16, 2, 1, 0, 0, 0,
                                             0, lat, lon, 2.5, 0))  # fmt: skip
    server.step()
    (reply,) = gcs.take("MISSION_ACK")
    assert reply.type == 1  # MAV_MISSION_ERROR
