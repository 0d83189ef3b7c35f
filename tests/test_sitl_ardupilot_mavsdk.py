"""MAVSDK 4 flies the ArduCopter personality as it flies ArduCopter SITL: discovery as
ArduPilot, arm and take-off, offboard velocity (GUIDED with SET_POSITION_TARGET_LOCAL_NED),
offboard.stop() and hold() (BRAKE), goto, a mission (AUTO, home at item 0), clear_mission() in
AUTO, and Return. What is asserted is what the vehicle did, never how fast."""

from __future__ import annotations

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio", reason="MAVSDK 4 is in the test extra")
from mavsdk.asyncio import Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan  # noqa: E402
from mavsdk.asyncio.plugins.offboard import (  # noqa: E402
    OffboardAsync,
    PositionNedYaw,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from sitl.server import telemetry as tm  # noqa: E402
from sitl.server.server import personality  # noqa: E402
from tests.sitl_harness import running_sitl  # noqa: E402
from tests.test_sitl_px4_mavsdk import connect, first, latlon, sdk_config  # noqa: E402

MAVSDK_ARDUPILOT = 2  # mavsdk.Autopilot.ARDUPILOT


def mode(server) -> str:
    return server.personality.mode_name(server.cmd.mode)


async def until(cond, timeout=60.0):
    """Wait (wall clock, polling) until ``cond()`` holds; False if it never did."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while loop.time() < end:
        if cond():
            return True
        await asyncio.sleep(0.05)
    return False


def _item(north, east, up):
    lat, lon = latlon(north, east)
    return MissionItem(lat, lon, up, 1.0, True, math.nan, math.nan, MissionItem.CameraAction.NONE,
                       math.nan, math.nan, 0.2, math.nan, math.nan,
                       MissionItem.VehicleAction.NONE)  # fmt: skip


@pytest.mark.asyncio
async def test_mavsdk_flies_arducopter_takeoff_offboard_brake_goto_mission_and_return():
    with running_sitl("ground", duration=400.0, personality=personality("ardupilot")) as (
        server,
        (url,),
    ):
        async with Mavsdk(sdk_config()) as sdk:
            drone = await connect(sdk, url)
            assert await drone.autopilot_type() == MAVSDK_ARDUPILOT
            telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
            offboard, mission = OffboardAsync(drone), MissionAsync(drone)
            await first(telemetry.subscribe_health(), lambda h: h.is_global_position_ok)
            # ArduCopter's parameters, its integers C-cast (MAVSDK reads ArduPilot's encoding)
            params = ParamAsync(drone)
            assert await params.get_param_float("WPNAV_SPEED") == pytest.approx(500.0)
            assert await params.get_param_int("DISARM_DELAY") == 2
            await params.set_param_int("DISARM_DELAY", 3)
            assert server.cmd.params["COM_DISARM_LAND"] == 3

            await action.set_takeoff_altitude(2.0)
            await action.arm()
            assert await until(lambda: server.cmd.armed)
            await action.takeoff()
            assert await until(lambda: server.cmd.position_now[2] < -1.85)
            assert await until(lambda: server.cmd.mode.name != "TAKEOFF")

            # offboard velocity: MAVSDK takes GUIDED and streams SET_POSITION_TARGET_LOCAL_NED
            await offboard.set_velocity_ned(VelocityNedYaw(-1.0, 0.0, 0.0, 0.0))
            await offboard.start()
            assert mode(server) == "GUIDED"
            start = server.cmd.position_now
            assert await until(lambda: server.cmd.position_now[0] < start[0] - 2.0, 30.0)
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            # offboard position (LOCAL_NED from the origin, yaw given)
            await offboard.set_position_ned(PositionNedYaw(-3.0, -1.0, -2.0, 0.0))
            assert await until(lambda: abs(server.cmd.position_now[1] + 1.0) < 0.15
                               and abs(server.cmd.position_now[0] + 3.0) < 0.15, 30.0)  # fmt: skip
            await offboard.stop()  # MAVSDK asks for BRAKE
            assert await until(lambda: mode(server) == "BRAKE", 10.0)
            assert await until(lambda: math.hypot(*server.sim.velocity[:2]) < 0.05, 20.0)

            # goto (GUIDED), then hold(): BRAKE
            lat, lon = latlon(-1.0, 1.0)
            await action.goto_location(lat, lon, tm.HOME_ALT + 2.5, 0.0)
            assert await until(lambda: abs(server.cmd.position_now[1] - 1.0) < 0.2
                               and abs(server.cmd.position_now[0] + 1.0) < 0.2, 40.0)  # fmt: skip
            await action.hold()
            assert await until(lambda: mode(server) == "BRAKE", 10.0)

            # a mission: MAVSDK 4.1 sends its items as they are (each waypoint with a speed
            # item after it), and ArduCopter reads item 0 as home: AUTO starts at item 1, so
            # the first waypoint is not flown, as on ArduCopter itself
            await mission.set_return_to_launch_after_mission(False)
            await mission.upload_mission(MissionPlan([_item(-2.0, -1.0, 2.0),
                                                      _item(-3.0, 1.0, 2.0),
                                                      _item(-2.0, 1.5, 2.0)]))  # fmt: skip
            assert len(server.mission.items) == 6
            await mission.start_mission()
            assert await until(lambda: mode(server) == "AUTO", 10.0)
            assert server.mission.current >= 1
            # at the second waypoint (item 2), never having gone for the first
            assert await until(lambda: server.mission.current >= 4, 60.0)
            assert server.cmd.position_now[0] < -2.5
            # clear_mission() in AUTO: the SITL goes on, the vehicle holds
            await mission.clear_mission()
            assert await until(lambda: not server.mission.items, 10.0)
            await asyncio.sleep(1.0)
            assert not server.faults and server.cmd.mode.name == "HOLD"
            assert not server.cmd.landed

            await action.return_to_launch()
            assert await until(lambda: mode(server) == "RTL", 10.0)
            assert await until(lambda: server.cmd.landed and not server.cmd.armed, 120.0)
