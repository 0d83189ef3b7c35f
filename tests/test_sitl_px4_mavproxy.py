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
