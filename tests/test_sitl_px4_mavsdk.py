"""MAVSDK 4 flies the SITL as its own examples fly PX4 SITL: health checks, take-off and land,
typed parameters, and a mission whose last leg crosses the wall.

Waiting is on the wall clock with generous time-outs (a loaded machine runs the real-time
SITL late); what is asserted is what the vehicle did, never how fast.
"""

from __future__ import annotations

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio", reason="MAVSDK 4 is in the test extra")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import (  # noqa: E402
    MissionAsync,
    MissionItem,
    MissionPlan,
)
from mavsdk.asyncio.plugins.offboard import (  # noqa: E402
    OffboardAsync,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from sitl.server import telemetry as tm  # noqa: E402
from tests.sitl_harness import first as harness_first  # noqa: E402
from tests.sitl_harness import running_sitl  # noqa: E402


def first(stream, cond=lambda _: True, timeout=30.0):
    """The harness's :func:`tests.sitl_harness.first`, waiting longer: these flights are PX4's
    own take-off and landing speeds."""
    return harness_first(stream, cond, timeout)


async def connect(sdk, url):
    await sdk.add_any_connection(f"udpin://127.0.0.1:{url.rsplit(':', 1)[1]}")
    drone = await sdk.first_autopilot(timeout_s=20.0)
    assert drone is not None, "MAVSDK did not discover the SITL autopilot"
    return drone


def sdk_config():
    return Configuration.create_with_component_type(ComponentType.GROUND_STATION)


def latlon(north: float, east: float) -> tuple[float, float]:
    """Degrees of a point north/east (m) of the SITL's local origin (flat earth, as it uses)."""
    lat = tm.HOME_LAT + math.degrees(north / tm.EARTH_RADIUS)
    lon = tm.HOME_LON + math.degrees(east / (tm.EARTH_RADIUS * math.cos(math.radians(tm.HOME_LAT))))
    return lat, lon


@pytest.mark.asyncio
async def test_mavsdk_health_checks_pass_then_take_off_and_land_with_the_disarm_delay():
    """MAVSDK's takeoff_and_land example: wait for global position and home, arm, take off,
    land; PX4 disarms COM_DISARM_LAND (2 s) after touching down, not at once."""
    with running_sitl("ground", duration=240.0) as (server, (url,)):
        async with Mavsdk(sdk_config()) as sdk:
            drone = await connect(sdk, url)
            telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
            health = await first(
                telemetry.subscribe_health(),
                lambda h: h.is_global_position_ok and h.is_home_position_ok,
            )
            assert health.is_gyrometer_calibration_ok and health.is_armable
            assert await first(telemetry.subscribe_health_all_ok(), bool)
            gps = await first(telemetry.subscribe_gps_info())
            assert gps.num_satellites >= 8 and gps.fix_type.name == "FIX_3D"
            home = await first(telemetry.subscribe_home())
            assert home.latitude_deg == pytest.approx(tm.HOME_LAT, abs=1e-6)
            assert home.absolute_altitude_m == pytest.approx(tm.HOME_ALT, abs=0.01)
            battery = await first(telemetry.subscribe_battery())
            assert battery.remaining_percent == pytest.approx(100.0)

            await action.set_takeoff_altitude(2.0)
            await action.arm()
            await action.takeoff()
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 60.0)
            altitude = await first(telemetry.subscribe_altitude())
            assert altitude.altitude_relative_m == pytest.approx(2.0, abs=0.2)
            pos = await first(telemetry.subscribe_position())
            assert pos.relative_altitude_m == pytest.approx(2.0, abs=0.2)

            await action.land()
            await first(telemetry.subscribe_in_air(), lambda air: not air, 60.0)
            await first(telemetry.subscribe_armed(), lambda armed: not armed, 60.0)
    # disarmed the 2 s of COM_DISARM_LAND after touching down, to the 5 ms sample
    assert server.cmd.auto_disarmed_at - server.cmd.landed_at == pytest.approx(2.0, abs=0.006)


@pytest.mark.asyncio
async def test_mavsdk_reads_and_sets_int_and_float_parameters():
    with running_sitl("ground", duration=120.0) as (server, (url,)):
        async with Mavsdk(sdk_config()) as sdk:
            drone = await connect(sdk, url)
            params = ParamAsync(drone)
            assert await params.get_param_int("COM_OBL_RC_ACT") == 0
            await params.set_param_int("COM_OBL_RC_ACT", 4)  # land on offboard loss
            assert server.cmd.params["COM_OBL_RC_ACT"] == 4
            assert await params.get_param_int("COM_OBL_RC_ACT") == 4
            await params.set_param_float("MIS_TAKEOFF_ALT", 3.5)
            assert server.cmd.params["MIS_TAKEOFF_ALT"] == pytest.approx(3.5)
            assert await params.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.5)
            everything = await params.get_all_params()
            ints = {p.name for p in everything.int_params}
            floats = {p.name for p in everything.float_params}
            assert "COM_OBL_RC_ACT" in ints and {"MIS_TAKEOFF_ALT", "MPC_THR_HOVER"} <= floats
            assert len(ints) + len(floats) == len(server.params)
            # what MAVSDK's examples read (each timed out after 3 s before): the speed limit,
            # the link-loss settings, and the Return altitude through the action plugin
            assert await params.get_param_float("MPC_XY_VEL_MAX") == pytest.approx(12.0)
            await params.set_param_float("MPC_XY_VEL_MAX", 3.0)
            assert server.cmd.params["MPC_XY_VEL_MAX"] == pytest.approx(3.0)
            assert await params.get_param_float("COM_RC_LOSS_T") == pytest.approx(0.5)
            assert await params.get_param_int("NAV_DLL_ACT") == 0
            action = ActionAsync(drone)
            assert await action.get_return_to_launch_altitude() == pytest.approx(3.0)
            assert await action.get_takeoff_altitude() == pytest.approx(3.5)


@pytest.mark.asyncio
async def test_mavsdk_clear_mission_in_mission_mode_holds_and_the_sitl_goes_on():
    """The issue's clear_mission() in Mission mode (the SITL ended packing MISSION_CURRENT
    item −1): PX4 drops to Hold, telemetry goes on."""
    with running_sitl("ground", duration=240.0) as (server, (url,)):
        async with Mavsdk(sdk_config()) as sdk:
            drone = await connect(sdk, url)
            telemetry, action, mission = (
                TelemetryAsync(drone),
                ActionAsync(drone),
                MissionAsync(drone),
            )
            await first(telemetry.subscribe_health_all_ok(), bool)
            items = []
            for north, east in ((-1.0, 0.0), (-3.0, 1.0)):
                lat, lon = latlon(north, east)
                items.append(MissionItem(lat, lon, 2.0, 1.0, True, math.nan, math.nan,
                                         MissionItem.CameraAction.NONE, math.nan, math.nan,
                                         0.2, math.nan, math.nan,
                                         MissionItem.VehicleAction.NONE))  # fmt: skip
            await mission.set_return_to_launch_after_mission(False)
            await mission.upload_mission(MissionPlan(items))
            await action.arm()
            await mission.start_mission()
            await first(mission.subscribe_mission_progress(), lambda p: p.current >= 1, 60.0)
            await mission.clear_mission()  # mid-leg
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD)
            assert not server.mission.items and not server.faults
            await first(telemetry.subscribe_in_air(), bool)  # still served, still flying
            assert (await mission.download_mission()).mission_items == []


@pytest.mark.asyncio
async def test_mavsdk_mission_of_three_waypoints_flies_into_the_wall():
    """Upload and fly 3 waypoints whose last leg crosses the wall plane X = 1.5 m; the
    position controller, unaware of the wall, flies the vehicle into it."""
    with running_sitl("ground", duration=240.0, noise=False) as (server, (url,)):
        async with Mavsdk(sdk_config()) as sdk:
            drone = await connect(sdk, url)
            telemetry, action, mission = (
                TelemetryAsync(drone),
                ActionAsync(drone),
                MissionAsync(drone),
            )
            await first(telemetry.subscribe_health_all_ok(), bool)
            legs = [
                (0.0, 0.0, 2.0, 1.0),
                (0.5, 0.5, 2.0, 1.0),
                (2.5, 0.5, 2.0, 1.0),
            ]  # N, E, up, m/s
            items = []
            for north, east, up, speed in legs:
                lat, lon = latlon(north, east)
                items.append(MissionItem(lat, lon, up, speed, True, math.nan, math.nan,
                                         MissionItem.CameraAction.NONE, math.nan, math.nan,
                                         0.2, math.nan, math.nan,
                                         MissionItem.VehicleAction.NONE))  # fmt: skip
            await mission.set_return_to_launch_after_mission(False)
            await mission.upload_mission(MissionPlan(items))
            downloaded = await mission.download_mission()
            assert len(downloaded.mission_items) == 3
            for sent, got in zip(items, downloaded.mission_items, strict=True):
                assert got.latitude_deg == pytest.approx(sent.latitude_deg, abs=1e-7)
                assert got.relative_altitude_m == pytest.approx(sent.relative_altitude_m)
            await action.arm()
            await mission.start_mission()
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.MISSION)
            progress = await first(
                mission.subscribe_mission_progress(), lambda p: p.current >= 2, 90.0
            )
            assert progress.total == 3
            for _ in range(600):  # until the wall is hit (wall clock: at most 60 s)
                if server.sim.contacts:
                    break
                await asyncio.sleep(0.1)
            assert server.sim.contacts, "the last leg did not reach the wall"
            contact = server.sim.contacts[0]
            assert contact.bumper in (0, 3) and contact.v_i > 0.3  # fore bumpers, at speed
            assert not await mission.is_mission_finished()  # the wall stops it short


@pytest.mark.asyncio
async def test_mavsdk_offboard_velocity_and_position_then_goto_and_return():
    """MAVSDK's offboard_velocity_ned / offboard_velocity_body / offboard_position_ned and goto
    examples: each setpoint kind moves the vehicle the way it says; then Return lands it at
    home and it disarms."""
    with running_sitl("ground", duration=240.0, noise=False) as (server, (url,)):
        async with Mavsdk(sdk_config()) as sdk:
            drone = await connect(sdk, url)
            telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
            offboard = OffboardAsync(drone)
            await first(telemetry.subscribe_health_all_ok(), bool)
            await action.arm()
            await action.takeoff()
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 60.0)

            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
            await offboard.start()
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD)
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.5, 0.0, 90.0))  # east, face east
            await asyncio.sleep(2.0)
            v = (await first(telemetry.subscribe_position_velocity_ned())).velocity
            assert v.east_m_s == pytest.approx(0.5, abs=0.1) and abs(v.north_m_s) < 0.1
            yaw = (await first(telemetry.subscribe_attitude_euler())).yaw_deg
            assert yaw == pytest.approx(90.0, abs=3.0)
            # body frame: forward is east now
            await offboard.set_velocity_body(VelocityBodyYawspeed(0.4, 0.0, 0.0, 0.0))
            await asyncio.sleep(2.0)
            v = (await first(telemetry.subscribe_position_velocity_ned())).velocity
            assert v.east_m_s == pytest.approx(0.4, abs=0.1) and abs(v.north_m_s) < 0.1
            # position: back over home, 1 m lower
            await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -1.5, 0.0))
            for _ in range(300):
                p = server.sim.y[0:3]
                if abs(p[0]) < 0.05 and abs(p[1]) < 0.05 and abs(p[2] + 1.5) < 0.05:
                    break
                await asyncio.sleep(0.1)
            pv = await first(telemetry.subscribe_position_velocity_ned())
            assert abs(pv.position.north_m) < 0.1 and abs(pv.position.east_m) < 0.1
            assert pv.position.down_m == pytest.approx(-1.5, abs=0.1)
            await offboard.stop()

            # MAVSDK's goto example (DO_REPOSITION), then Return: home is where it armed
            lat, lon = latlon(1.0, -0.5)
            await action.goto_location(lat, lon, tm.HOME_ALT + 2.0, 0.0)
            for _ in range(300):
                if math.dist(server.sim.y[0:3], (1.0, -0.5, -2.0)) < 0.1:
                    break
                await asyncio.sleep(0.1)
            assert math.dist(server.sim.y[0:3], (1.0, -0.5, -2.0)) < 0.1
            await action.return_to_launch()
            await first(
                telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH
            )
            await first(telemetry.subscribe_armed(), lambda armed: not armed, 90.0)
            assert math.hypot(*server.sim.y[0:2]) < 0.15  # landed at home
