"""MAVSDK 4 (its native ``mavsdk.asyncio`` API) flies the SITL as it would fly PX4 SITL."""

from __future__ import annotations

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio", reason="MAVSDK 4 is in the test extra")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from tests.sitl_harness import first, running_sitl  # noqa: E402

MAVSDK_PX4, MAVSDK_MULTICOPTER = 1, 3  # mavsdk.Autopilot.PX4, mavsdk.Vehicle.MULTICOPTER


@pytest.mark.asyncio
async def test_mavsdk_discovers_arms_takes_off_and_holds_offboard_attitude():
    with running_sitl("ground", duration=120.0) as (_server, (url,)):
        port = url.rsplit(":", 1)[1]
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as sdk:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            drone = await sdk.first_autopilot(timeout_s=10.0)
            assert drone is not None, "MAVSDK did not discover the SITL autopilot"
            assert await drone.autopilot_type() == MAVSDK_PX4
            assert await drone.vehicle_type() == MAVSDK_MULTICOPTER
            telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
            offboard, params = OffboardAsync(drone), ParamAsync(drone)

            # Telemetry on the ground: level, at home, disarmed.
            euler = await first(telemetry.subscribe_attitude_euler())
            assert abs(euler.roll_deg) < 0.5 and abs(euler.pitch_deg) < 0.5
            pv = await first(telemetry.subscribe_position_velocity_ned())
            assert abs(pv.position.down_m) < 0.05
            assert not await first(telemetry.subscribe_armed())

            await action.set_takeoff_altitude(2.0)
            await action.arm()
            assert await first(telemetry.subscribe_armed(), bool)
            await action.takeoff()
            # PX4 goes to Hold when the take-off altitude is reached.
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 20.0)
            assert await first(telemetry.subscribe_in_air(), bool)
            climbed = await first(telemetry.subscribe_position_velocity_ned())
            assert climbed.position.down_m == pytest.approx(-2.0, abs=0.15)

            # Offboard attitude hold at the hover thrust PX4 calls MPC_THR_HOVER.
            hover = await params.get_param_float("MPC_THR_HOVER")
            assert 0.2 < hover < 0.8
            target = Attitude(3.0, -2.0, 30.0, hover)  # roll, pitch, yaw (deg), thrust 0..1
            await offboard.set_attitude(target)
            await offboard.start()
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD)
            start = await first(telemetry.subscribe_position_velocity_ned())
            await asyncio.sleep(2.0)
            euler = await first(telemetry.subscribe_attitude_euler())
            assert euler.roll_deg == pytest.approx(3.0, abs=0.5)
            assert euler.pitch_deg == pytest.approx(-2.0, abs=0.5)
            yaw_error = (euler.yaw_deg - 30.0 + 180.0) % 360.0 - 180.0
            assert abs(yaw_error) < 1.0
            end = await first(telemetry.subscribe_position_velocity_ned())
            # Tilted 3.6°, hover thrust holds height to within the lost cos-tilt share.
            assert abs(end.position.down_m - start.position.down_m) < 0.3
            drift = math.hypot(
                end.position.north_m - start.position.north_m,
                end.position.east_m - start.position.east_m,
            )
            assert drift > 0.2  # a held tilt accelerates the vehicle sideways, as it must

            await offboard.stop()  # MAVSDK switches to Hold
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD)
