"""``crp replay`` on real PX4 ULog, ArduPilot DataFlash and tlog flights, with its summary.

Every log of the real corpus (../shared/reallogs, ``reallogs`` fixture) replays to its end; the
summary's rates are checked against MANIFEST.md's (measured there with pyulog and pymavlink, not
with this code), its sample accounting adds up, the autopilot is the one the log's HEARTBEAT
names, and a log whose IMU is missing or below the rate detection needs says so. A synthetic tlog
with two collisions checks that each detection's events are timed from that detection.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from bridge.cli import main as crp
from bridge.companion import OnboardCore, OnboardOptions
from bridge.dialect import load as load_dialect
from bridge.flightlog import LogError
from bridge.replay import RECONSTRUCT_BELOW, replay_log
from bridge.tlog import TlogError, TlogWriter
from crp_onboard.params import load_params

CORPUS = [
    "px4_fmuv6c_quadx_stabilized_lowhover_takeoff_land.ulg",
    "px4_cubeorange_quadx_auto_takeoff_hold_land_highvibe.ulg",
    "px4_fmuv6xrt_x500v2_mission_manual_blindland_hard_touchdown_highvibe.ulg",
    "px4_fmuv3_quad_airborne_start_descent_landing_lowrate.ulg",
    "ardupilot_erlepxf_quad_crash_flip_lowalt.bin",
    "ardupilot_erlepxf_quad_hops_crash_flip.bin",
    "ardupilot_erlepxf_quad_gps_failsafe_crash.bin",
    "ardupilot_erlepxf_quad_crash_then_loiter_rtl_land.bin",
    "ardupilot_erlepxf_quad_auto_mission_normal_flight.bin",
    "ardupilot_erlepxf_quad_althold_issue_end_impact.bin",
    "ardupilot_erlepxf_quad_two_crashes_reflown_land.bin",
    "ardupilot_cuavv5nano_quadx_poshold_straightline_goodprops.bin",
    "ardupilot_cuavv5nano_quadx_poshold_hover_10mm_cut_prop.bin",
    "ardupilot_cuavv5nano_quadx_poshold_straightline_25mm_cut_prop.bin",
    "mavlink_arducopter_pixhawk1_quad_indoor_manual_hops_1.tlog",
    "mavlink_arducopter_pixhawk1_quad_indoor_manual_hops_2.tlog",
    "mavlink_arducopter_pixhawk1_quad_indoor_althold_hover.tlog",
]
# MANIFEST's IMU rate is the median of the logged stream, as the summary's: within 2 %. For the
# tlogs (irregular ~3 Hz telemetry, no HIGHRES_IMU) it gives ATTITUDE's count over the duration.
RATE_TOLERANCE = 0.02
TLOG_RATE_TOLERANCE = 0.10
MIN_RATE = 150.0


def _manifest(folder) -> dict[str, dict]:
    """The summary table of MANIFEST.md: file → fmt, autopilot, IMU Hz, attitude Hz."""
    rows = {}
    for line in (folder / "MANIFEST.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and cells[0] in CORPUS:
            imu, att = (float(x) for x in cells[3].split("/"))
            rows[cells[0]] = {"fmt": cells[1], "autopilot": cells[2], "imu": imu, "att": att}
    return rows


@pytest.fixture(scope="module")
def manifest(reallogs):
    return _manifest(reallogs)


def _core_gates_detection() -> bool:
    """Whether the onboard core arms detection only on good streams (and says why not)."""
    return hasattr(OnboardCore(load_params(), OnboardOptions(quiet=True)), "detection_off")


def _replay(path, params=None, **kw):
    if params is None:
        # the detector judged in every flight mode the logs fly (one flies STABILIZED): only the
        # armed and in-air gates come from the log (the mode gate: test_a_manual_mode_log...)
        params = load_params()
        params.vehicle.manual_takeover = True
    try:
        return replay_log(path, None, params, OnboardOptions(quiet=True), **kw).summary
    except (LogError, TlogError) as exc:
        return exc.summary


def test_a_manual_mode_log_is_not_evaluated_with_the_default_mode_gate(reallogs):
    """The companion takes over only in the modes of its allow-list: a PX4 flight in STABILIZED
    replays with detection off for that reason, in the air as on the ground."""
    path = reallogs / "px4_fmuv6c_quadx_stabilized_lowhover_takeoff_land.ulg"
    if not path.exists():
        pytest.skip(f"{path.name} is not in the real-log corpus here")
    s = _replay(path, params=load_params())
    assert s.evaluated == 0 and s.detections == []
    assert any("flight mode STABILIZED not taken over" in reason for reason in s.not_armed)


def test_the_corpus_is_the_manifests(reallogs, manifest):
    logs = sorted(p.name for p in reallogs.iterdir() if p.suffix in (".ulg", ".bin", ".tlog"))
    assert logs == sorted(CORPUS) and sorted(manifest) == sorted(CORPUS)


@pytest.mark.parametrize("name", CORPUS)
def test_every_real_log_replays_to_its_end_with_its_summary(name, reallogs, manifest):
    path = reallogs / name
    expected = manifest[name]
    s = _replay(path)
    text = s.text()
    # it read to the end: damage only where the file itself is cut inside its last message
    if s.damage is not None:
        offset = int(re.search(r"byte (\d+)", s.damage).group(1))
        assert path.stat().st_size - offset < 600, s.damage
    # the autopilot, from the log's HEARTBEAT
    assert s.autopilot == ("PX4" if expected["autopilot"].startswith("PX4") else "ArduPilot")
    assert s.autopilot_ids == (1, 1)
    if expected["fmt"] == "tlog":
        assert s.imu.count == 0 and "NO HIGHRES_IMU" in text  # RAW_IMU only, ~3 Hz
        assert s.attitude_kind == "ATTITUDE"
        mean = s.attitude.count / s.duration_s
        assert mean == pytest.approx(expected["att"], rel=TLOG_RATE_TOLERANCE)
    else:
        assert s.imu.rate_hz == pytest.approx(expected["imu"], rel=RATE_TOLERANCE)
        assert s.attitude.rate_hz == pytest.approx(expected["att"], rel=RATE_TOLERANCE)
        assert s.attitude_kind == "ATTITUDE_QUATERNION"
        slow = expected["imu"] < MIN_RATE
        assert ("IMU TOO SLOW" in text) == slow
        # real logs record the attitude at 10-50 Hz (PX4's default profile, ArduCopter's ATT):
        # slower than the IMU, it is reconstructed at the IMU's rate from the gyro, and said
        slower = expected["att"] < RECONSTRUCT_BELOW * expected["imu"]
        assert (s.reconstruction.mode == "reconstructed") == slower
        assert ("attitude used: RECONSTRUCTED at the IMU's rate" in text) == slower
        if slower:
            assert s.reconstruction.anchors == s.attitude.count
            assert s.reconstruction.made >= 0.95 * s.imu.count
        # so the attitude is too slow only where it is as logged, or the IMU itself is
        assert ("ATTITUDE TOO SLOW" in text) == (not slower and expected["att"] < MIN_RATE)
        too_slow = s.imu_too_slow or s.attitude_too_slow
        assert too_slow == (slow or (not slower and expected["att"] < MIN_RATE))
        if _core_gates_detection() and too_slow:  # no sample of it reached detection
            assert sum(s.not_armed.values()) == s.samples_used
        elif _core_gates_detection():  # the ≥ 188 Hz PX4 logs: evaluated in the air, no wall
            assert s.evaluated > 500 and s.detections == []
            assert (
                f"evaluated by the detector (detection armed: armed, in the air): "
                f"{s.evaluated}" in text
            )
    # every IMU sample is accounted for: used, or dropped with a reason (the last one may still
    # be waiting for its attitude when the log ends)
    accounted = s.samples_used + sum(s.dropped.values())
    assert s.imu.count - 1 <= accounted <= s.imu.count
    assert f"samples used: {s.samples_used}" in text
    # each detection's events are timed from it, never before it
    for d in s.detections:
        assert all(dt >= 0 for dt, _ in d.events)
    assert "t_D -" not in text


def test_below_rate_samples_are_said_not_used_for_detection(reallogs):
    s = _replay(reallogs / "ardupilot_cuavv5nano_quadx_poshold_straightline_goodprops.bin")
    assert s.imu.rate_hz < MIN_RATE and "IMU TOO SLOW: 25.0 Hz is below the 150 Hz" in s.text()
    # and with the threshold lowered below the log's rate, it is no longer too slow
    low = _replay(reallogs / "ardupilot_cuavv5nano_quadx_poshold_straightline_goodprops.bin",
                  min_rate_hz=20.0)  # fmt: skip
    assert "IMU TOO SLOW" not in low.text() and low.min_rate_hz == 20.0


# ----- several detections, each timed from itself -------------------------------------------
def _hover_tlog(path, hits_s, duration_s=9.0, record_clock_us=0, attitude_every=1,
                euler=False):  # fmt: skip
    """A PX4 vehicle hovering level (armed, in the air) at 200 Hz, with a horizontal 5 g, 30 ms
    push at each time of ``hits_s``: what a wall contact looks like to the IMU. Records are
    stamped ``record_clock_us`` after the autopilot's boot clock (a ground station or crp's
    SITL stamps them with the Unix time; the messages carry the autopilot's)."""
    d = load_dialect()
    mav = d.MAVLink(None, srcSystem=1, srcComponent=1)
    w = TlogWriter(path)
    g = 9.80665
    write = w.write
    w.write = lambda t, frame: write(t + record_clock_us, frame)
    for i in range(int(duration_s * 200)):
        t = 1_000_000 + i * 5000
        if i % 200 == 0:
            armed = d.MAV_MODE_FLAG_SAFETY_ARMED | d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            w.write(t, d.MAVLink_heartbeat_message(d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_PX4,
                                                   armed, 3 << 16, d.MAV_STATE_ACTIVE,
                                                   3).pack(mav))  # fmt: skip
            w.write(t, d.MAVLink_extended_sys_state_message(0, d.MAV_LANDED_STATE_IN_AIR).pack(mav))
        hit = any(0 <= (t - 1e6) / 1e6 - h < 0.03 for h in hits_s)
        ax = -5 * g if hit else 0.0
        w.write(t, d.MAVLink_highres_imu_message(t, ax, 0.0, -g, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0,
                                                 0, 0x3F, 0).pack(mav))  # fmt: skip
        if i % attitude_every:
            continue
        if euler:  # ArduPilot streams ATTITUDE only
            w.write(t, d.MAVLink_attitude_message(t // 1000, 0, 0, 0, 0, 0, 0).pack(mav))
        else:
            w.write(t, d.MAVLink_attitude_quaternion_message(t // 1000, 1, 0, 0, 0, 0, 0, 0,
                                                             [0, 0, 0, 0]).pack(mav))  # fmt: skip
    w.close()


def test_each_detection_is_timed_from_itself(tmp_path):
    path = tmp_path / "two-hits.tlog"
    hits = (3.0, 6.5)
    _hover_tlog(path, hits)
    s = _replay(path)
    assert len(s.detections) == 2
    for d, hit in zip(s.detections, hits, strict=True):
        assert (d.t_usec - 1_000_000) / 1e6 == pytest.approx(hit, abs=0.02)
        assert d.events and d.events[0][0] == 0  # the detection itself, at t_D +0
        assert all(0 <= dt < 3e6 for dt, _ in d.events)
    text = s.text()
    assert "detection 1 at" in text and "detection 2 at" in text and "t_D -" not in text


UNIX_2026_US = 1_767_225_600_000_000  # 2026-01-01 00:00 UTC, in µs


def test_a_tlog_stamped_by_the_wall_clock_times_detections_on_the_autopilots(tmp_path):
    """A tlog's record stamps are the recorder's Unix time, its samples the autopilot's boot
    clock: each detection is timed from the log's start on the autopilot's clock, not "start"."""
    path = tmp_path / "wall-clock.tlog"
    _hover_tlog(path, (3.0, 6.5), record_clock_us=UNIX_2026_US)
    s = _replay(path)
    assert [round(s.log_seconds(d.t_usec), 2) for d in s.detections] == [3.0, 6.5]
    text = s.text()
    assert re.search(r"detection 1 at +3\.00\d s \(t_D\)", text)
    assert re.search(r"detection 2 at +6\.50\d s \(t_D\)", text)
    assert s.duration_s == pytest.approx(9.0, abs=0.01)
    # a log on one clock (crp's SITL from 0, a ULog) gives the same times
    same = tmp_path / "boot-clock.tlog"
    _hover_tlog(same, (3.0, 6.5))
    boot = _replay(same)
    assert [round(boot.log_seconds(d.t_usec), 2) for d in boot.detections] == [3.0, 6.5]


def test_crp_replay_json_writes_the_summary(tmp_path, capsys):
    log = tmp_path / "hits.tlog"
    _hover_tlog(log, (3.0, 6.5), record_clock_us=UNIX_2026_US)
    out = tmp_path / "summary.json"
    assert crp(["replay", str(log), "--out", str(tmp_path / "o.tlog"), "--json", str(out)]) == 0
    j = json.loads(out.read_text())
    assert j["format"] == "tlog" and j["autopilot"] == "PX4"
    assert j["rates"]["imu"]["rate_hz"] == pytest.approx(200.0)
    assert j["rates"]["attitude_logged"]["rate_hz"] == pytest.approx(200.0)
    assert j["attitude_used"]["mode"] == "as logged"  # logged at the IMU's rate already
    assert j["samples_used"] == 1800 and sum(j["dropped"].values()) == 0
    assert j["evaluated_in_air"] == j["samples_used"] - sum(j["used_with_detection_off"].values())
    assert j["evaluated_in_air"] > 1000
    assert [round(d["t_s"], 2) for d in j["detections"]] == [3.0, 6.5]
    assert all(d["phase"].startswith("armed, in the air") for d in j["detections"])
    first = j["detections"][0]["events"][0]
    assert first["dt_ms"] == 0.0 and "collision" in first["text"]
    assert j["commands_sent"].get("MAV_CMD_SET_MESSAGE_INTERVAL", 0) > 0
    assert f"summary -> {out}" in capsys.readouterr().out


def test_crp_replay_json_path_is_checked_before_the_work(tmp_path, capsys):
    log = tmp_path / "hits.tlog"
    _hover_tlog(log, (3.0,), duration_s=4.0)
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    with pytest.raises(SystemExit) as exc:
        crp(["replay", str(log), "--out", str(tmp_path / "o.tlog"), "--json",
             f"{blocker}/s.json"])  # fmt: skip
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--json" in err[0] and str(blocker) in err[0]
    assert not (tmp_path / "o.tlog").exists()  # refused before any work


@pytest.mark.parametrize("euler", [False, True])
def test_a_tlog_with_a_20hz_attitude_is_reconstructed_and_detects(tmp_path, euler):
    """HIGHRES_IMU at 200 Hz, the attitude at 20 Hz (ATTITUDE_QUATERNION, or ATTITUDE as
    ArduPilot streams it): every IMU sample gets an attitude and the push is detected; paired as
    logged, half the samples are dropped as stale (older than max_attitude_age, 20 ms) and
    detection never arms (the attitude is too slow)."""
    path = tmp_path / "slow-attitude.tlog"
    _hover_tlog(path, (3.0,), duration_s=5.0, attitude_every=10, euler=euler)
    s = _replay(path)
    assert s.reconstruction.mode == "reconstructed" and s.attitude.rate_hz == pytest.approx(20)
    # (the log's first IMU sample comes before its first attitude: it has none)
    assert s.reconstruction.anchors == 100 and s.reconstruction.made == 999
    assert s.samples_used == 999 and dict(s.dropped) == {"before first attitude": 1}
    assert [round(s.log_seconds(d.t_usec), 2) for d in s.detections] == [3.0]
    off = replay_log(path, None, load_params(), OnboardOptions(quiet=True),
                     reconstruct=False).summary  # fmt: skip
    assert off.dropped["stale attitude"] >= 450 and off.detections == []
    assert "ATTITUDE TOO SLOW" in off.text()


def test_reconstruction_can_be_turned_off(reallogs):
    pytest.importorskip("pyulog", reason="PX4 ULog needs pyulog (pip install 'crp[logs]')")
    path = reallogs / "px4_cubeorange_quadx_auto_takeoff_hold_land_highvibe.ulg"
    off = replay_log(path, None, load_params(), OnboardOptions(quiet=True),
                     reconstruct=False).summary  # fmt: skip
    assert off.reconstruction.mode == "as logged" and off.reconstruction.made == 0
    assert "attitude used: as logged (--no-reconstruct)" in off.text()
    assert "ATTITUDE TOO SLOW" in off.text() and off.evaluated == 0


# ----- the command ------------------------------------------------------------------------------
def test_crp_replay_of_a_truncated_bin_prints_its_summary_then_the_damage(reallogs, tmp_path,
                                                                          capsys):  # fmt: skip
    data = (reallogs / "ardupilot_erlepxf_quad_gps_failsafe_crash.bin").read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: len(data) // 2 + 7])
    rc = crp(["replay", str(cut), "--out", str(tmp_path / "out.tlog")])
    out, err = capsys.readouterr()
    assert rc == 1
    assert "autopilot: ArduPilot" in out and "samples used:" in out and "STOPPED at damage" in out
    assert re.fullmatch(r"crp replay: error: .*cut\.bin: byte \d+: message cut off "
                        r"\(\d+ of \d+ bytes\)\n", err)  # fmt: skip
    assert (tmp_path / "out.tlog").stat().st_size > 0  # what precedes was processed


def test_crp_replay_of_a_non_log_is_one_line(tmp_path, capsys):
    junk = tmp_path / "flight.ulg"
    junk.write_bytes(np.random.default_rng(3).integers(0, 256, 999, dtype=np.uint8).tobytes())
    rc = crp(["replay", str(junk)])
    _, err = capsys.readouterr()
    assert rc == 2 and err.count("\n") == 1 and "not a flight log" in err
