"""No client sequence ends the SITL: the stateful protocol fuzzer (tests.protocol_fuzz) against
the real server, PX4 and ArduCopter, three clients at once. CI runs a few seeded sequences; the
``slow`` version and ``benchmarks/bench_sitl_fuzz.py`` run many."""

from __future__ import annotations

import pytest

from sitl.server import telemetry
from tests.protocol_fuzz import Fuzzer, M


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_random_client_sequences_are_answered_and_never_end_the_sitl(autopilot):
    fuzzer = Fuzzer(seed=2025, autopilot=autopilot, clients=3)
    stats = fuzzer.run(sequences=2, length=25)
    assert stats.exits == 0 and not fuzzer.server.faults
    assert stats.messages > 100 and len(stats.kinds) >= 12  # every kind of transaction ran


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
@pytest.mark.parametrize("seed", range(10))
def test_many_random_client_sequences(autopilot, seed):
    fuzzer = Fuzzer(seed=seed, autopilot=autopilot, clients=4)
    stats = fuzzer.run(sequences=5, length=60)
    assert stats.exits == 0 and not fuzzer.server.faults


def test_clear_mission_in_mission_mode_holds_as_px4():
    """The issue's MAVSDK clear_mission() in Mission mode (MISSION_CURRENT packed item −1 and
    the SITL ended): the plan empties, the vehicle holds, telemetry goes on."""
    fuzzer = Fuzzer(seed=7, autopilot="px4", clients=1)
    server = fuzzer.server
    (client,) = fuzzer.clients

    def command(cmd, *p):
        p = list(p) + [0.0] * (7 - len(p))
        fuzzer._tick([(client, M.MAVLink_command_long_message(1, 1, cmd, 0, *p))])

    command(400, 1)
    fuzzer._tick([(client, M.MAVLink_mission_count_message(1, 1, 2, 0))])
    for seq in range(2):
        fuzzer._tick([(client, fuzzer._item(seq))])
    assert len(server.mission.items) == 2
    command(300, 0, 1)
    fuzzer._fly(600)
    assert server.cmd.mode.name == "MISSION" and not server.cmd.landed
    fuzzer._tick([(client, M.MAVLink_mission_clear_all_message(1, 1, 0))])
    assert server.cmd.mode.name == "HOLD" and not server.mission.items
    current = telemetry.build(server.mav, "MISSION_CURRENT", server)
    assert (current.seq, current.total, current.mission_state) == (0, 0, 1)  # NO_MISSION
    fuzzer._fly(400)  # (the fuzzer checks HEARTBEAT keeps coming and nothing faults)
    assert not server.faults and server.cmd.mode.name == "HOLD"
