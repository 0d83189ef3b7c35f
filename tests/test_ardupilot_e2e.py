"""The ArduCopter path end to end: ``crp sitl --autopilot ardupilot`` in lockstep with
``crp onboard`` as a separate process over UDP, and MAVProxy's ``mode`` command with
ArduCopter's mode names.

The §4.2.2 experiment (hover in LOITER, a position target inside the wall, 2 m/s at contact):
the companion must read ArduCopter's parameters, detect the collision within 2 samples, take
GUIDED_NOGPS (not a PX4 mode number), bring the vehicle upright, fly it to a hold point off the
wall in GUIDED and restore LOITER.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink import mavutil

from sitl.server.server import personality
from sitl.studies.flight import fly
from tests.sitl_harness import free_udp_port, onboard_process, running_sitl

SAMPLE = 0.005  # s


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    port = free_udp_port()
    folder = tmp_path_factory.mktemp("ardupilot")
    with onboard_process(f"udpin:127.0.0.1:{port}", "--tlog", str(folder / "onboard.tlog")):
        return fly("experiment", 7.0, companion=str(port), tlog=str(folder / "sitl.tlog"),
                   noise=False, autopilot="ardupilot")  # fmt: skip


def test_ardupilot_collision_is_detected_guided_nogps_taken_and_loiter_restored(flight):
    server = flight.server
    assert server.lockstep_timeouts == 0 and not server.dropped
    t_d, t_c = flight.detection_time(), flight.first_contact
    assert 0.0 <= t_d - t_c <= 2 * SAMPLE + 1e-9
    # the companion asked for ArduCopter's parameters, not PX4's
    assert server.received["PARAM_REQUEST_READ"] == 2
    # GUIDED_NOGPS at detection, GUIDED to the hold point off the wall after recovery
    # (crp_onboard.handback), then LOITER (the mode it flew in)
    modes = [m for i, m in enumerate(flight.mode) if i == 0 or m != flight.mode[i - 1]]
    assert modes == ["POSCTL", "OFFBOARD", "HOLD", "POSCTL"]  # LOITER, GUIDED_NOGPS, GUIDED, LOITER
    assert server.received["SET_POSITION_TARGET_LOCAL_NED"] >= 1
    assert -float(server.sim.contact_state()[:, :, 0].max()) >= 0.10  # held off the wall
    assert server.personality.mode_name(server.cmd.mode) == "LOITER"
    t_rec = next(m.time_usec * 1e-6 for m in flight.status if m.phase == 5)  # RECOVERED
    tilt = flight.tilt()
    k_rec = int(np.searchsorted(flight.t, t_rec))
    assert np.max(tilt[:k_rec]) > 0.3 and tilt[k_rec] < 0.3  # knocked over, then upright
    assert np.max(flight.positions[:, 2]) < 0.0  # never touched the ground
    # the recovery setpoints were flown in GUIDED_NOGPS; none were sent before the collision
    first_sp = min(m.time_boot_ms for m in flight.setpoints) * 1e-3
    assert first_sp >= t_d - 1e-3


pytest.importorskip("MAVProxy", reason="MAVProxy is in the test extra")


def test_mavproxy_mode_command_with_arducopter_names(tmp_path):
    """MAVProxy decodes the HEARTBEAT as ArduCopter and its ``mode`` command, by name, changes
    the SITL's mode (DO_SET_MODE with ArduCopter's numbers)."""
    arducopter = personality("ardupilot")
    with running_sitl("ground", duration=120.0, personality=arducopter) as (server, (url,)):
        proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={url}",
             f"--state-basedir={tmp_path}", "--default-modules=mode", "--streamrate=-1",
             f"--logfile={tmp_path / 'mavproxy.tlog'}"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=tmp_path,
        )  # fmt: skip
        try:
            names = []
            end = time.monotonic() + 30.0
            for name in ("ALT_HOLD", "GUIDED_NOGPS", "LOITER"):
                # MAVProxy knows the mode names once it has seen an ArduCopter HEARTBEAT
                while time.monotonic() < end:
                    proc.stdin.write(f"mode {name}\n")
                    proc.stdin.flush()
                    time.sleep(0.5)
                    if server.personality.mode_name(server.cmd.mode) == name:
                        names.append(name)
                        break
        finally:
            proc.terminate()
            console, _ = proc.communicate(timeout=20)
    assert names == ["ALT_HOLD", "GUIDED_NOGPS", "LOITER"], console
    assert "ALT_HOLD" in console and "LOITER" in console, console  # MAVProxy's mode display
    log = mavutil.mavlink_connection(str(tmp_path / "mavproxy.tlog"))
    while (m := log.recv_match(type="HEARTBEAT")) is not None:
        if m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
            assert m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA


def test_set_mode_message_parameters_and_refused_modes_as_arducopter():
    """pymavlink as a ground station: SET_MODE (ArduPilot answers with a COMMAND_ACK naming
    message 11), ArduCopter's parameter names, and a mode this vehicle cannot fly refused."""
    arducopter = personality("ardupilot")
    with running_sitl("ground", duration=60.0, personality=arducopter) as (_server, (url,)):
        gcs = mavutil.mavlink_connection(url, source_system=255)
        try:
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
            assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            assert gcs.flightmode == "LOITER"  # pymavlink's own ArduCopter mode table
            flag = mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            gcs.mav.set_mode_send(1, flag, 2)  # ALT_HOLD
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            assert (ack.command, ack.result) == (mavutil.mavlink.MAVLINK_MSG_ID_SET_MODE, 0)
            gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, flag, 1,
                                      0, 0, 0, 0, 0)  # ACRO: not flown by this SITL  # fmt: skip
            ack = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            assert ack.result == mavutil.mavlink.MAV_RESULT_FAILED  # as ArduCopter's set_mode()
            values = {}
            for name in ("MOT_THST_HOVER", "GUID_OPTIONS", "MPC_THR_HOVER"):
                gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
                m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
                if m is not None:
                    values[m.param_id] = m.param_value
            deadline = time.monotonic() + 5
            while gcs.flightmode != "ALT_HOLD" and time.monotonic() < deadline:
                gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        finally:
            gcs.close()
    assert gcs.flightmode == "ALT_HOLD"
    assert set(values) == {"MOT_THST_HOVER", "GUID_OPTIONS"}  # no PX4 MPC_THR_HOVER
    assert 0.125 <= values["MOT_THST_HOVER"] <= 0.6875 and values["GUID_OPTIONS"] == 8.0
