"""MAVProxy 1.8.75 flies the ArduCopter personality as a user flies ArduCopter SITL with it:
the parameter download (its FTP try answered at once, then the parameter protocol, with
ArduCopter's names and C-cast integers), `mode`, `arm throttle`, `takeoff`, `position`,
`guided`, `wp load` with item 0 as home, AUTO and RTL to the auto-disarm."""

from __future__ import annotations

import pytest

from sitl.server import telemetry as tm
from sitl.server.server import personality
from tests.sitl_harness import running_sitl
from tests.test_sitl_px4_mavproxy import Console, wait_until

pytest.importorskip("MAVProxy", reason="MAVProxy is in the test extra")

MODULES = "param,ftp,arm,cmdlong,mode,wp"


def _mode(server) -> str:
    return server.personality.mode_name(server.cmd.mode)


def test_mavproxy_guided_position_wp_load_auto_and_rtl(tmp_path):
    with running_sitl("ground", duration=400.0, personality=personality("ardupilot")) as (
        server,
        (url,),
    ):
        for name in ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "SERVO_OUTPUT_RAW"):
            server.rates.every[name] = 0  # MAVProxy's console is not what is measured
        server.rates.every["ATTITUDE"] = 20
        mp = Console(url, tmp_path, MODULES)
        try:
            mp.wait_for("Detected vehicle 1:1")
            # its FTP parameter download is refused at once, and it falls back
            got = mp.wait_for("Received ", 60.0)
            assert f"Received {len(server.params)} parameters" in got
            assert server.received["FILE_TRANSFER_PROTOCOL"] >= 1
            mp.type("param show DISARM_DELAY")
            assert mp.wait_for("DISARM_DELAY ").split()[-1] in ("2", "2.0", "2.000000")
            mp.type("param set RTL_ALT 250")
            assert wait_until(lambda: server.cmd.params["RTL_RETURN_ALT"] == 2.5)
            for name in ("GUIDED",):
                mp.type(f"mode {name}")
                assert wait_until(lambda n=name: _mode(server) == n, 20.0)
            mp.type("arm throttle")
            assert wait_until(lambda: server.cmd.armed, 20.0)
            mp.type("takeoff 2")
            assert wait_until(lambda: server.cmd.mode.name == "TAKEOFF", 20.0)
            assert wait_until(lambda: server.cmd.mode.name == "HOLD", 60.0)  # take-off complete
            assert server.cmd.position_now[2] == pytest.approx(-2.0, abs=0.15)
            # `position` is BODY_NED 3576: 1.5 m backwards (south), from where it is
            mp.type("position -1.5 0 0")
            assert wait_until(lambda: abs(server.cmd.position_now[0] + 1.5) < 0.15, 30.0)
            # `guided LAT LON ALT`: fly to here (MISSION_ITEM_INT current 2)
            lat, lon, _ = tm.ned_to_geodetic((-1.0, 1.5, 0.0))
            mp.type(f"guided {lat * 1e-7:.8f} {lon * 1e-7:.8f} 2.5")
            assert wait_until(lambda: abs(server.cmd.position_now[1] - 1.5) < 0.15
                              and abs(server.cmd.position_now[2] + 2.5) < 0.15, 30.0)  # fmt: skip
            # `wp load`: QGC WPL 110, item 0 home, then two waypoints 2.5 m above home
            plan = tmp_path / "plan.txt"
            rows = ["QGC WPL 110",
                    f"0\t1\t0\t16\t0\t0\t0\t0\t{tm.HOME_LAT:.8f}\t{tm.HOME_LON:.8f}\t"
                    f"{tm.HOME_ALT:.2f}\t1"]  # fmt: skip
            for seq, (n, e) in enumerate(((-2.0, -1.0), (-2.5, 1.0)), start=1):
                la, lo, _ = tm.ned_to_geodetic((n, e, 0.0))
                rows.append(
                    f"{seq}\t0\t3\t16\t0\t0\t0\t0\t{la * 1e-7:.8f}\t{lo * 1e-7:.8f}\t2.5\t1"
                )
            plan.write_text("\n".join(rows) + "\n")
            mp.type(f"wp load {plan}")
            assert wait_until(lambda: len(server.mission.items) == 3, 30.0)
            mp.type("mode AUTO")
            assert wait_until(lambda: _mode(server) == "AUTO", 20.0)
            assert wait_until(lambda: server.cmd.nav.finished, 60.0)
            assert server.cmd.position_now[0] == pytest.approx(-2.5, abs=0.3)
            mp.type("mode RTL")
            assert wait_until(lambda: _mode(server) == "RTL", 20.0)
            assert wait_until(lambda: server.cmd.landed and not server.cmd.armed, 120.0)
            assert _mode(server) == "RTL"  # ArduCopter stays in RTL, disarmed
            mp.type("mode LOITER")
            assert wait_until(lambda: _mode(server) == "LOITER", 20.0)
        finally:
            console = mp.close()
    assert "AUTO" in console and "RTL" in console, console
