"""The MAVLink SITL seen by a plain pymavlink client (a client no one here wrote)."""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest
from pymavlink import mavutil

from bridge.echo import EchoCompanion
from tests.sitl_harness import running_sitl

G = 9.80665
PX4_POSCTL = 3 << 16
PX4_OFFBOARD = 6 << 16


def client(url):
    return mavutil.mavlink_connection(url, source_system=255, source_component=190)


def wait(conn, kind, timeout=5.0, cond=lambda m: True):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None and cond(m):
            return m
    raise AssertionError(f"no {kind} within {timeout} s")


def command(conn, cmd, *params, timeout=3.0):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    return wait(conn, "COMMAND_ACK", timeout, lambda m: m.command == cmd).result


def test_identity_telemetry_and_clock():
    with running_sitl("ground", duration=30.0) as (_server, (url,)):
        c = client(url)
        hb = wait(c, "HEARTBEAT")
        assert (hb.type, hb.autopilot) == (2, 12)  # MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4
        assert hb.base_mode & 1 and not hb.base_mode & 128 and hb.custom_mode == PX4_POSCTL
        stamps = [wait(c, "HIGHRES_IMU").time_usec for _ in range(50)]
        steps = np.diff(stamps)
        assert np.all(steps % 5000 == 0) and np.median(steps) == 5000  # 200 Hz, simulated clock
        # on the ground: −g on body z; z noise σ is 1.13 m/s² (Q_acc), so average 40 samples
        # (σ of the mean 0.18 m/s²: the 1 m/s² tolerance is over 5σ)
        zacc = np.mean([wait(c, "HIGHRES_IMU").zacc for _ in range(40)])
        assert zacc == pytest.approx(-G, abs=1.0)
        for kind in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SYS_STATUS",
                     "EXTENDED_SYS_STATE", "SERVO_OUTPUT_RAW", "SYSTEM_TIME"):  # fmt: skip
            wait(c, kind)
        assert wait(c, "EXTENDED_SYS_STATE").landed_state == 1  # on ground


def test_commands_are_all_acknowledged():
    with running_sitl("ground", duration=20.0) as (_server, (url,)):
        c = client(url)
        wait(c, "HEARTBEAT")
        assert command(c, 31337) == 3  # unknown: MAV_RESULT_UNSUPPORTED, never silence
        assert command(c, 22) == 2  # take-off while disarmed: denied
        assert command(c, 400, 1) == 0  # arm
        wait(c, "HEARTBEAT", cond=lambda m: m.base_mode & 128)
        assert command(c, 512, 148) == 0  # REQUEST_MESSAGE AUTOPILOT_VERSION
        version = wait(c, "AUTOPILOT_VERSION")
        assert version.capabilities & 8192  # MAVLink 2
        assert command(c, 511, 32, 10_000) == 0  # LOCAL_POSITION_NED at 100 Hz
        t = [wait(c, "LOCAL_POSITION_NED").time_boot_ms for _ in range(20)]
        assert np.median(np.diff(t)) == 10
        assert command(c, 511, 99999, 10_000) == 2  # not a stream of ours: denied
        # COMMAND_INT is answered as COMMAND_LONG is (frame, x, y unused by these commands)
        c.mav.command_int_send(1, 1, 0, 512, 0, 0, 242, 0, 0, 0, 0, 0, 0)  # HOME_POSITION
        ack = wait(c, "COMMAND_ACK", cond=lambda m: m.command == 512)
        assert ack.result == 0 and wait(c, "HOME_POSITION").latitude != 0
        c.mav.command_int_send(1, 1, 0, 31337, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert wait(c, "COMMAND_ACK", cond=lambda m: m.command == 31337).result == 3
        c.mav.timesync_send(0, 123456789)
        assert wait(c, "TIMESYNC", cond=lambda m: m.ts1 == 123456789).tc1 > 0
        assert command(c, 400, 0) == 0  # disarm on the ground
        wait(c, "HEARTBEAT", cond=lambda m: not m.base_mode & 128)


def test_parameter_protocol():
    with running_sitl("ground", duration=30.0) as (server, (url,)):
        c = client(url)
        wait(c, "HEARTBEAT")
        c.mav.param_request_list_send(1, 1)
        first = wait(c, "PARAM_VALUE")
        names = {first.param_id}
        while len(names) < first.param_count:
            names.add(wait(c, "PARAM_VALUE").param_id)
        assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "ATT_ROLL_P", "MK_XY_P"} <= names
        c.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, 9)
        assert (
            wait(c, "PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T").param_value == 0.5
        )
        assert server.cmd.params["COM_OF_LOSS_T"] == 0.5
        c.mav.param_set_send(1, 1, b"ATT_ROLL_P", -3.0, 9)  # out of range: unchanged, said so
        assert "rejected" in wait(c, "STATUSTEXT").text  # said first, then the value in force
        value = wait(c, "PARAM_VALUE", cond=lambda m: m.param_id == "ATT_ROLL_P").param_value
        assert value == server.cmd.attitude.roll.kp == 25.0
        # INT32 parameters are encoded byte-wise, as PX4 does
        c.mav.param_request_read_send(1, 1, b"COM_OBL_RC_ACT", -1)
        raw = wait(c, "PARAM_VALUE", cond=lambda m: m.param_id == "COM_OBL_RC_ACT")
        assert (
            struct.unpack("<i", struct.pack("<f", raw.param_value))[0] == 0 and raw.param_type == 6
        )


def _attitude_sp(c, thrust=0.5, q=(1.0, 0.0, 0.0, 0.0)):
    c.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0.0, 0.0, 0.0, thrust)


def _arm_and_take_off(c, server, altitude=2.0):
    wait(c, "HEARTBEAT")
    c.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", altitude, 9)
    wait(c, "PARAM_VALUE", cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
    assert command(c, 400, 1) == 0
    assert command(c, 22) == 0
    wait(c, "LOCAL_POSITION_NED", timeout=10.0, cond=lambda m: m.z < -(altitude - 0.1))


def test_offboard_rules_follow_px4():
    with running_sitl("ground", duration=60.0) as (server, (url,)):
        c = client(url)
        _arm_and_take_off(c, server)
        assert command(c, 176, 1, 6) == 1  # no setpoint stream yet: temporarily rejected
        for _ in range(20):  # a stream before the switch, as PX4 needs
            _attitude_sp(c, thrust=0.45)
            time.sleep(0.02)
        assert command(c, 176, 1, 6) == 0
        wait(c, "HEARTBEAT", cond=lambda m: m.custom_mode == PX4_OFFBOARD)
        text = wait(c, "STATUSTEXT", timeout=5.0, cond=lambda m: "lost" in m.text)
        assert "Position" in text.text
        # COM_OF_LOSS_T = 1 s (PX4's default) after the last setpoint, to the sample
        late = server.cmd.offboard_lost_at - server.cmd.offboard.t
        assert 1.0 < late <= 1.0 + 0.005 + 1e-9
        wait(c, "HEARTBEAT", cond=lambda m: m.custom_mode == PX4_POSCTL)


def test_pymavlink_script_flies_the_experiment_into_the_wall():
    """§4.2.2 by a plain pymavlink script: take off, hover at a start point, then a position
    target inside the wall; the collision shows in HIGHRES_IMU as a spike above 1 g. Noise off:
    Q_acc's y noise (σ 2.4 m/s²) alone passes 1 g now and then, and the spike must be the wall's."""
    with running_sitl("ground", duration=60.0, noise=False) as (server, (url,)):
        c = client(url)
        _arm_and_take_off(c, server)
        start, target = (0.2, 0.0, -2.0), (1.8, 0.0, -2.0)  # the wall is the plane X = 1.5
        mask = 0b110111111000  # position only

        def stream(p, seconds):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                c.mav.set_position_target_local_ned_send(
                    0, 1, 1, 1, mask, *p, 0, 0, 0, 0, 0, 0, 0, 0
                )
                time.sleep(0.05)

        stream(start, 0.3)
        assert command(c, 176, 1, 6) == 0
        stream(start, 2.0)
        peak, peak_usec = 0.0, 0
        end = time.monotonic() + 4.0
        while time.monotonic() < end and peak <= G:
            c.mav.set_position_target_local_ned_send(
                0, 1, 1, 1, mask, *target, 0, 0, 0, 0, 0, 0, 0, 0
            )
            for _ in range(10):
                m = c.recv_match(type="HIGHRES_IMU", blocking=True, timeout=0.1)
                if m is not None and math.hypot(m.xacc, m.yacc) > peak:
                    peak, peak_usec = math.hypot(m.xacc, m.yacc), m.time_usec
        assert peak > G
        assert server.sim.contacts and server.sim.contacts[0].bumper in (0, 3)  # fore bumpers
        # The spike is the wall's: its sample lies within a contact (one 5 ms sample of slack
        # at the end, as the IMU samples the contact force of the step before). Which sample
        # the client saw first depends on what UDP delivered in real time, not on the physics.
        t_peak = peak_usec * 1e-6
        assert any(
            c.t_start <= t_peak <= (c.t_end if math.isfinite(c.t_end) else server.sim.t) + 0.005
            for c in server.sim.contacts
        ), (t_peak, server.sim.contacts)


def test_lockstep_is_deterministic_and_waits_for_the_companion():
    def flight():
        with running_sitl("experiment", duration=3.0, clock="lockstep", seed=5) as (server, (url,)):
            values = {}  # by time stamp: a re-sent sample counts once

            def record(echo, msg):
                if msg.get_type() == "HIGHRES_IMU":
                    values[msg.time_usec] = (msg.xacc, msg.yacc, msg.zacc, msg.xgyro)

            echo = EchoCompanion(url, on_message=record).start()
            t0 = time.monotonic()
            while server.sim.t < 2.999 and time.monotonic() - t0 < 30.0:
                time.sleep(0.05)
            echo.stop()
            return values, server

    a, server = flight()
    b, _ = flight()
    assert len(a) >= 600 and a == b  # same scenario and seed: the same telemetry values
    assert server.lockstep_timeouts == 0
    assert server.sim.contacts  # the scheduled target inside the wall was reached


def test_bad_input_is_dropped_and_counted():
    with running_sitl("ground", duration=20.0) as (server, (url,)):
        c = client(url)
        wait(c, "HEARTBEAT")
        rng = np.random.default_rng(0)
        for _ in range(200):
            c.write(rng.integers(0, 256, rng.integers(1, 300), dtype=np.uint8).tobytes())
        good = c.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(c.mav)
        c.write(good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]))  # bad CRC
        c.mav.set_attitude_target_send(0, 1, 1, 0b111, (1, 0, 0, 0), 0, 0, 0, math.nan)
        c.mav.set_attitude_target_send(0, 1, 1, 0b111, (1, 0, 0, 0), 0, 0, 0, 1.5)
        c.mav.set_attitude_target_send(0, 1, 1, 0b111, (2.0, 0, 0, 0), 0, 0, 0, 0.5)
        time.sleep(0.3)
        assert command(c, 400, 1) == 0  # still answering
        d = server.dropped
        assert d["bad CRC"] >= 1
        assert d["invalid setpoint (thrust)"] == 2 and d["invalid setpoint (quaternion)"] == 1
        assert server.cmd.offboard is None  # nothing invalid reached the commander
        assert np.all(np.isfinite(server.sim.y))
        # and the client is told, within a simulated second
        said = wait(c, "STATUSTEXT", 3.0, lambda m: m.text.startswith("dropped input"))
        assert (
            said.severity == 4 and said.text.split(": ")[1][0].isdigit()
        )  # "dropped input: 200 …"


def test_tlog_records_both_directions(tmp_path):
    path = tmp_path / "sitl.tlog"
    with running_sitl("ground", duration=20.0, tlog=str(path)) as (_server, (url,)):
        c = client(url)
        wait(c, "HEARTBEAT")
        command(c, 400, 1)
        time.sleep(0.2)
    log = mavutil.mavlink_connection(str(path))
    kinds, stamps = set(), []
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
        stamps.append(m._timestamp)
    assert {"HEARTBEAT", "HIGHRES_IMU", "COMMAND_LONG", "COMMAND_ACK"} <= kinds
    assert np.all(np.diff(stamps) >= 0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--wall-distance", "0.2"], "within the vehicle's bumper reach"),
        (["--wall-distance", "-1"], "--wall-distance: must be a number in [0.1, 1000] m"),
        (["--lockstep", "--lockstep-timeout", "0"], "--lockstep-timeout: must be a number in (0,"),
    ],
)
def test_crp_sitl_rejects_bad_options_with_a_reason(argv, message, capsys):
    from bridge.cli import main

    try:
        code = main(["sitl", "--quiet", "--duration", "0.1", *argv])
    except SystemExit as exc:  # refused as the arguments are parsed
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err


def test_chapter3_presets_keep_their_friction():
    """fig3-6 and fig3-7 are §3.5's runs without friction: the SITL must fly them so."""
    from sitl.control.gains import load_controllers
    from sitl.server.server import ServerOptions, SitlServer
    from sitl.server.sitl_scenario import load_sitl_scenario
    from sitl.vehicle import load_vehicle

    for name, mu in (("fig3-5", 0.3), ("fig3-7", 0.0)):
        sc = load_sitl_scenario(name)
        server = SitlServer(load_vehicle(sc.vehicle), load_controllers(), sc,
                            ServerOptions(endpoints=(), clock="free", quiet=True))  # fmt: skip
        assert server.sim.vehicle.mu_c == pytest.approx(mu)
