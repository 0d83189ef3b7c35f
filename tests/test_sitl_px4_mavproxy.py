"""MAVProxy at its console, typed to as a user types: `param fetch`, `param set` of an integer
parameter, a rejected set whose long STATUSTEXT arrives whole, arm, take-off, Return (PX4's RTL
with MAVProxy's `long NAV_RETURN_TO_LAUNCH`: its `mode RTL` cannot encode a PX4 mode), landing
and PX4's auto-disarm."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from sitl.server import telemetry as tm
from tests.sitl_harness import running_sitl

pytest.importorskip("MAVProxy", reason="MAVProxy is in the test extra")


class Console:
    """MAVProxy with its console on pipes; every line it prints is kept."""

    def __init__(self, url, tmp_path, modules="param,arm,cmdlong"):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={url}",
             f"--state-basedir={tmp_path}", f"--logfile={tmp_path / 'mavproxy.tlog'}",
             f"--default-modules={modules}", "--streamrate=-1"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=tmp_path,
        )  # fmt: skip
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def type(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def wait_for(self, text: str, timeout: float = 30.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for line in list(self.lines):
                if text in line:
                    return line
            time.sleep(0.1)
        raise AssertionError(
            f"MAVProxy never printed {text!r}; it printed:\n" + "\n".join(self.lines)
        )

    def close(self) -> str:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        return "\n".join(self.lines)


def wait_until(cond, timeout=60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_mavproxy_params_long_text_takeoff_return_and_auto_disarm(tmp_path):
    with running_sitl("ground", duration=300.0) as (server, (url,)):
        # fewer 200 Hz streams: MAVProxy's console is not what this test measures
        for name in ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "SERVO_OUTPUT_RAW"):
            server.rates.every[name] = 0
        server.rates.every["ATTITUDE"] = 20  # 10 Hz
        mp = Console(url, tmp_path)
        try:
            mp.wait_for("Detected vehicle 1:1")
            mp.type("param fetch")
            got = mp.wait_for("Received ")
            assert f"Received {len(server.params)} parameters" in got
            mp.type("param set COM_OBL_RC_ACT 4")  # an INT32: MAVProxy sends it byte-wise
            assert wait_until(lambda: server.cmd.params["COM_OBL_RC_ACT"] == 4)
            mp.type("param set MPC_TILTMAX_AIR 150")
            whole = mp.wait_for("Out of range, MPC_TILTMAX_AIR")
            assert whole.endswith("allowed [20, 89] deg")  # the chunks joined, reason first
            # lower than the defaults (2.5 m, 3 m): a shorter flight, and a float set
            mp.type("param set MIS_TAKEOFF_ALT 1.2")
            mp.type("param set RTL_RETURN_ALT 1.5")
            assert wait_until(lambda: server.cmd.params["RTL_RETURN_ALT"] == 1.5)
            assert server.cmd.params["MIS_TAKEOFF_ALT"] == pytest.approx(1.2)
            mp.type("arm throttle")
            assert wait_until(lambda: server.cmd.armed)
            mp.type("takeoff 2")
            assert wait_until(lambda: server.cmd.mode.name == "HOLD")
            mp.type("long NAV_RETURN_TO_LAUNCH")
            mp.wait_for("NAV_RETURN_TO_LAUNCH: ACCEPTED")
            assert wait_until(lambda: server.cmd.landed, 90.0)
            assert wait_until(lambda: not server.cmd.armed)
            gap = server.cmd.auto_disarmed_at - server.cmd.landed_at
            assert gap == pytest.approx(2.0, abs=0.006)  # COM_DISARM_LAND, to the sample
            mp.wait_for("Disarmed by auto disarm on land")
        finally:
            console = mp.close()
    assert "Landing detected" in console


def test_mavproxy_wp_load_then_mission_start_flies_the_px4_mission(tmp_path):
    """MAVProxy's `wp load` of a QGC WPL 110 file against PX4: every row is a mission item
    (PX4 keeps home apart, so item 0 is the first waypoint), uploaded whole; MISSION_START
    (MAVProxy's `mode` cannot encode PX4's Mission mode) takes Mission and flies the items in
    order to the last, where PX4 holds."""
    with running_sitl("ground", duration=300.0) as (server, (url,)):
        for name in ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "SERVO_OUTPUT_RAW"):
            server.rates.every[name] = 0  # MAVProxy's console is not what is measured
        server.rates.every["ATTITUDE"] = 20
        mp = Console(url, tmp_path, "param,arm,cmdlong,wp")
        try:
            mp.wait_for("Detected vehicle 1:1")
            legs = ((-1.0, 0.0), (-2.0, 1.0), (-1.0, 1.5))  # N, E (m), 2.5 m above home
            plan = tmp_path / "plan.txt"
            rows = ["QGC WPL 110"]
            for seq, (n, e) in enumerate(legs):
                la, lo, _ = tm.ned_to_geodetic((n, e, 0.0))
                rows.append(f"{seq}\t{int(seq == 0)}\t3\t16\t0\t0\t0\t0\t"
                            f"{la * 1e-7:.8f}\t{lo * 1e-7:.8f}\t2.5\t1")  # fmt: skip
            plan.write_text("\n".join(rows) + "\n")
            mp.type(f"wp load {plan}")
            mp.wait_for("Sent all 3 waypoints", 30.0)
            assert len(server.mission.items) == 3
            for item, (n, e) in zip(server.mission.items, legs, strict=True):
                la, lo, _ = tm.ned_to_geodetic((n, e, 0.0))
                assert (item.x, item.y, item.z) == (pytest.approx(la, abs=2),
                                                    pytest.approx(lo, abs=2), 2.5)  # fmt: skip
            mp.type("arm throttle")
            assert wait_until(lambda: server.cmd.armed)
            mp.type("long MISSION_START 0 0")
            mp.wait_for("MISSION_START: ACCEPTED")
            assert wait_until(lambda: server.cmd.mode.name == "MISSION", 20.0)
            # every leg flown in order: the current item walks 0, 1, 2
            seen = []
            assert wait_until(lambda: (seen.append(server.mission.current)
                                       or server.cmd.nav.finished), 120.0)  # fmt: skip
            assert sorted(set(seen)) == [0, 1, 2] and seen == sorted(seen)
            n, e = legs[-1]
            assert wait_until(lambda: abs(server.cmd.position_now[0] - n) < 0.2
                              and abs(server.cmd.position_now[1] - e) < 0.2, 30.0)  # fmt: skip
            assert server.cmd.position_now[2] == pytest.approx(-2.5, abs=0.2)
            assert not server.cmd.landed and not server.faults
        finally:
            console = mp.close()
    assert "Sent all 3 waypoints" in console
