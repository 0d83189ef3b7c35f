"""MAVProxy, started non-interactively, connects to the SITL as to PX4 SITL and forwards it."""

from __future__ import annotations

import subprocess
import sys
import time
from collections import Counter

import pytest
from pymavlink import mavutil

from tests.sitl_harness import free_udp_port, running_sitl

pytest.importorskip("MAVProxy", reason="MAVProxy is in the test extra")


def test_mavproxy_connects_decodes_px4_mode_and_forwards_telemetry(tmp_path):
    with running_sitl("ground", duration=60.0) as (_server, (url,)):
        forward = free_udp_port()
        proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={url}",
             f"--out=udpout:127.0.0.1:{forward}", "--non-interactive", "--daemon",
             f"--state-basedir={tmp_path}", f"--logfile={tmp_path / 'mavproxy.tlog'}",
             "--default-modules=", "--streamrate=-1"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
        )  # fmt: skip
        try:
            ground_station = mavutil.mavlink_connection(f"udpin:127.0.0.1:{forward}")
            seen: Counter[str] = Counter()
            end = time.monotonic() + 20.0
            while (
                time.monotonic() < end
                and min(seen["HEARTBEAT"], seen["ATTITUDE"] // 100, seen["HIGHRES_IMU"] // 100) < 2
            ):
                m = ground_station.recv_match(blocking=True, timeout=0.5)
                if m is not None:
                    seen[m.get_type()] += 1
            ground_station.close()
        finally:
            proc.terminate()
            console, _ = proc.communicate(timeout=20)
    assert seen["HEARTBEAT"] >= 2 and seen["ATTITUDE"] >= 200 and seen["HIGHRES_IMU"] >= 200, (
        f"forwarded by MAVProxy: {dict(seen)}; its console:\n{console}"
    )
    assert "Detected vehicle 1:1" in console, console
    assert "Mode POSCTL" in console, console  # our custom_mode decodes as PX4's Position mode

    # MAVProxy's own tlog of the master link holds what it received.
    log = mavutil.mavlink_connection(str(tmp_path / "mavproxy.tlog"))
    kinds: Counter[str] = Counter()
    while (m := log.recv_match()) is not None:
        kinds[m.get_type()] += 1
        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1:
            assert m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
    assert kinds["HEARTBEAT"] >= 2 and kinds["ATTITUDE"] >= 200 and kinds["HIGHRES_IMU"] >= 200
