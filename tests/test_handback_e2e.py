"""End to end, as a user flies it: MAVSDK on the SITL's offboard-API link, ``crp onboard`` as a
separate process on its own port, and a mission whose last leg crosses the wall. After the
collision the companion recovers, hands back at a hold point off the wall and the vehicle stays
there in Hold: the mission is not resumed into the wall, and the ground station is told.

Waiting is on the simulated clock and on the vehicle's state, with generous wall-clock
time-outs (a loaded machine runs the real-time SITL late).
"""

from __future__ import annotations

import asyncio

import pytest

pytest.importorskip("mavsdk.asyncio", reason="MAVSDK 4 is in the test extra")
from mavsdk.asyncio import Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from sitl.server.px4 import Mode
from sitl.server.server import personality
from tests.sitl_harness import onboard_process, running_sitl
from tests.test_onboard_e2e import _patient_params
from tests.test_sitl_px4_mavsdk import connect, first, latlon, sdk_config

NAN = float("nan")
WALL_LEG = [(0.0, 0.0, 2.0, 1.0), (0.5, 0.5, 2.0, 1.0), (2.5, 0.5, 2.0, 1.0)]  # N, E, up, m/s


def _clearance(server) -> float:
    """The nearest bumper's distance from the wall (m)."""
    return -float(server.sim.contact_state()[:, :, 0].max())


async def _until(cond, timeout: float, what: str) -> None:
    """Poll ``cond()`` every 50 ms of wall time until it holds (fails after ``timeout`` s)."""
    for _ in range(int(timeout / 0.05)):
        if cond():
            return
        await asyncio.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


# the mode the vehicle is held in after the hand-back: PX4 Hold; ArduCopter LOITER (the policy
# "hold" does not go back to AUTO, which would fly the leg into the wall again)
HELD_IN = {"px4": (Mode.HOLD, "Hold"), "ardupilot": (Mode.POSCTL, "LOITER")}


@pytest.mark.asyncio
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_mavsdk_mission_into_the_wall_ends_held_off_it_not_resumed_and_reported(
    tmp_path, autopilot
):
    params = _patient_params(tmp_path)
    held_in, name = HELD_IN[autopilot]
    with running_sitl("ground", duration=300.0, noise=False, links=2,
                      personality=personality(autopilot)) as (server, urls):  # fmt: skip
        api, companion = urls
        with onboard_process(companion, "--params", params):
            async with Mavsdk(sdk_config()) as sdk:
                drone = await connect(sdk, api)
                telemetry, action = TelemetryAsync(drone), ActionAsync(drone)
                mission = MissionAsync(drone)
                texts: list[str] = []

                async def collect():
                    async for status in telemetry.subscribe_status_text():
                        texts.append(status.text)

                collector = asyncio.create_task(collect())
                await first(telemetry.subscribe_health_all_ok(), bool)
                items = []
                for north, east, up, speed in WALL_LEG:
                    lat, lon = latlon(north, east)
                    items.append(MissionItem(lat, lon, up, speed, True, NAN, NAN,
                                             MissionItem.CameraAction.NONE, NAN, NAN, 0.2, NAN,
                                             NAN, MissionItem.VehicleAction.NONE))  # fmt: skip
                await mission.set_return_to_launch_after_mission(False)
                await mission.upload_mission(MissionPlan(items))
                await action.arm()
                if autopilot == "ardupilot":  # AUTO from the ground needs a take-off item
                    await action.set_takeoff_altitude(2.0)
                    await action.takeoff()
                    await _until(lambda: server.cmd.position_now[2] < -1.8, 60.0, "the take-off")
                await mission.start_mission()
                await _until(lambda: server.cmd.mode == Mode.MISSION, 30.0, "the mission")
                await _until(lambda: server.sim.contacts, 120.0, "the wall leg's contact")
                hit = server.sim.contacts[0]
                # the companion takes over (PX4 Offboard, ArduCopter GUIDED_NOGPS), recovers,
                # flies the hold point (Offboard; GUIDED) and hands back
                await _until(lambda: server.cmd.mode == Mode.OFFBOARD, 30.0, "the takeover")
                await _until(lambda: server.cmd.mode == held_in, 60.0, f"{name} after it")
                t_held = server.sim.t
                await _until(lambda: server.sim.t >= t_held + 3.0, 60.0, "3 s held")
                await _until(lambda: any("CRP: collision at" in t for t in texts), 10.0,
                             "the collision's report")  # fmt: skip
                collector.cancel()
                # not resumed: the mission's wall leg is not flown again
                assert server.cmd.mode == held_in
                assert server.personality.mode_name(server.cmd.mode) == name
                assert _clearance(server) >= 0.10
                again = [c for c in server.sim.contacts if c.t_start > hit.t_start + 0.5]
                assert not again, "the wall was hit again after the recovery"
    report = next(t for t in texts if "CRP: collision at" in t)
    assert "wall e_N -1.00" in report and "then hold" in report
