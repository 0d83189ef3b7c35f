"""Bad input and faults on the flight path: nothing crashes, nothing stale steers."""

from __future__ import annotations

import math
import os
import signal
import socket
import time

import numpy as np
import pytest

from bridge.companion import OnboardOptions
from bridge.dialect import load as load_dialect
from bridge.replay import replay
from bridge.tlog import TlogError, read_tlog
from crp_onboard.frames import G, from_euler, rotate_inv
from crp_onboard.messages import Phase, Sample
from crp_onboard.params import load_params
from crp_onboard.pipeline import Pipeline
from sitl.studies.flight import fly
from tests.sitl_harness import free_udp_port, onboard_process, running_sitl


def _sample(k, accel, gyro=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0)):
    return Sample(k * 5000, np.asarray(accel, float), np.asarray(gyro, float), np.asarray(q))


def test_samples_that_stop_mid_recovery_abort_it_and_hand_back():
    pipeline = Pipeline(load_params())
    rest = rotate_inv((1, 0, 0, 0), (0.0, 0.0, -G))
    hit = rotate_inv((1, 0, 0, 0), (-6.0 * G, 0.0, -G))
    q = from_euler(0.0, math.radians(-10.0), 0.0)
    for k in range(25):  # a collision, then recovery under way
        out = pipeline.step(_sample(k, hit if 20 <= k < 23 else rest, (0, -3.0, 0), q))
    assert pipeline.reorientation.phase in (Phase.REORIENT_THRUST, Phase.REORIENT_UPRIGHT)
    out = pipeline.step(_sample(25 + 20, rest, (0, -3.0, 0), q))  # 100 ms later
    assert [p.phase for p in out.phases] == [Phase.ABORTED]
    assert "no IMU for 105 ms" in out.phases[0].text
    assert [m.mode for m in out.modes] == ["hold"]
    assert out.setpoint is None or not out.setpoint.recovery  # no more recovery commands
    after = pipeline.step(_sample(25 + 21, rest, (0, 0, 0), q))
    assert not after.status.collision and after.status.phase == Phase.ABORTED  # flag cleared


def test_a_damaged_tlog_replays_up_to_the_damage_and_says_where(tmp_path):
    tlog = tmp_path / "flight.tlog"
    fly("fig3-5", 0.6, companion="inprocess", tlog=str(tlog), noise=False)
    data = tlog.read_bytes()
    dialect = load_dialect()
    records = list(read_tlog(tlog, dialect))
    # cut in the middle of a record two thirds of the way in
    cut = len(data) * 2 // 3
    (tmp_path / "cut.tlog").write_bytes(data[:cut])
    out = tmp_path / "cut-replay.tlog"
    with pytest.raises(TlogError, match=r"cut\.tlog: byte \d+: truncated record"):
        replay(tmp_path / "cut.tlog", out, load_params(), OnboardOptions(quiet=True))
    assert out.stat().st_size > 0  # everything before the damage was processed and written
    # a corrupt byte where a frame should start
    seen = 0
    for k in range(len(records)):
        seen += 8 + len(records[k][1].get_msgbuf())
        if seen > len(data) // 2:
            break
    bad = bytearray(data)
    bad[seen + 8] = 0x55
    (tmp_path / "bad.tlog").write_bytes(bytes(bad))
    with pytest.raises(TlogError, match=rf"bad\.tlog: byte {seen + 8}: not a MAVLink frame"):
        list(read_tlog(tmp_path / "bad.tlog", dialect))


def _garbage(rng, n):
    """Random bytes, truncated and CRC-damaged frames, unknown ids, NaN fields."""
    dialect = load_dialect()
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    good = mav.highres_imu_encode(1, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xFFFF).pack(mav)
    nan_imu = mav.highres_imu_encode(2, math.nan, 0, math.inf, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                     0xFFFF).pack(mav)  # fmt: skip
    kinds = []
    for i in range(n):
        k = i % 5
        if k == 0:
            kinds.append(rng.integers(0, 256, rng.integers(1, 280), dtype=np.uint8).tobytes())
        elif k == 1:
            kinds.append(good[: rng.integers(1, len(good))])  # truncated
        elif k == 2:
            b = bytearray(good)
            b[-1] ^= 0xFF  # bad CRC
            kinds.append(bytes(b))
        elif k == 3:
            b = bytearray(good)
            b[7:10] = (60000).to_bytes(3, "little")  # an id no dialect has
            kinds.append(bytes(b))
        else:
            kinds.append(nan_imu)
    return kinds


def test_onboard_process_survives_100k_bad_frames_and_answers_the_next_sample():
    port = free_udp_port()
    rng = np.random.default_rng(7)
    with onboard_process(f"udpin:127.0.0.1:{port}", "--no-named-value-float") as proc:
        dialect = load_dialect()
        mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            s.settimeout(5.0)
            for frame in _garbage(rng, 100_000):
                s.sendto(frame, ("127.0.0.1", port))
            t_us = 10_000_000
            imu = mav.highres_imu_encode(t_us, 0, 0, -9.80665, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                         0xFFFF).pack(mav)  # fmt: skip
            att = mav.attitude_quaternion_encode(t_us // 1000, 1, 0, 0, 0, 0, 0, 0).pack(mav)
            parser = dialect.MAVLink(None)
            answered = None
            end = time.monotonic() + 60.0
            while answered is None and time.monotonic() < end:
                s.sendto(imu + att, ("127.0.0.1", port))
                try:
                    data = s.recv(65536)
                except TimeoutError:
                    continue
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "CRP_STATUS" and m.time_usec == t_us:
                        answered = m
            assert answered is not None, "crp onboard no longer answers"
            assert answered.collision == 0 and answered.phase == 0  # bad input did not trip it
        # SIGTERM, systemd's stop (crp onboard stops on it as on Ctrl-C): a SIGINT is ignored by
        # a process that a non-interactive shell started in the background, as CI may
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0
    assert "dropped or repeated input" in err and "bad CRC" in err and "non-finite" in err


def test_sitl_survives_100k_bad_frames_and_answers_the_next_command():
    from pymavlink import mavutil

    rng = np.random.default_rng(8)
    with running_sitl("ground", duration=300.0) as (server, (url,)):
        client = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        assert client.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
        for i, frame in enumerate(_garbage(rng, 100_000)):
            client.write(frame)
            if i % 2000 == 1999:
                time.sleep(0.01)  # let the server read: the kernel drops what overflows
        ack = None
        for _ in range(5):  # the command protocol's retransmission, as clients do
            client.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm
            end = time.monotonic() + 2.0
            while ack is None and time.monotonic() < end:
                m = client.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
                if m is not None and m.command == 400:
                    ack = m
            if ack is not None:
                break
        assert ack is not None and ack.result == 0  # still answering, correctly
        assert server.sim.t > 0 and np.all(np.isfinite(server.sim.y))
        # What the SITL did with what it received (how much the kernel delivered varies with
        # the machine's load): every datagram it read was parsed or dropped with a reason, and
        # nothing it accepted was a bad frame.
        link = server.links[0]
        dropped = dict(server.dropped)
        assert link.reads > 0
        assert sum(dropped.values()) + link.messages >= link.reads, (dropped, link.reads)
        assert dropped.get("bad CRC", 0) > 0 and dropped.get("malformed frame", 0) > 0, dropped


def test_detection_survives_packet_loss_jitter_and_reordering():
    """The SITL and the onboard core behind a faulty link (seeded), over a fixed set of
    Table 5–2 collisions: the pipeline still detects within Δt_R,MAX = 50 ms."""
    from sitl.studies.link_faults import study

    res = study(trials=10, seed=3)
    assert res["clean"]["detection_rate"] == 1.0
    assert res["20% loss"]["detection_rate"] == 1.0
    assert res["50% loss"]["detection_rate"] >= 0.8
    assert res["0-20 ms jitter"]["detection_rate"] == 1.0
    assert res["reordering bursts (20%)"]["detection_rate"] == 1.0
    # loss and jitter cost time, not correctness
    assert res["50% loss"]["median_delay_ms"] >= res["clean"]["median_delay_ms"]
    assert all(r["recovery_rate"] >= 0.7 for r in res.values())


def test_faulty_link_is_reproducible_and_checks_its_settings():
    from bridge.links import FaultyLink, InProcessLink

    with pytest.raises(ValueError, match=r"drop 1.5 must be in \[0, 1\)"):
        FaultyLink(InProcessLink(None, load_dialect()), lambda: 0, drop=1.5)
    a = fly("fig3-5", 0.3, companion="inprocess", noise=False, faults={"drop": 0.3, "seed": 4})
    b = fly("fig3-5", 0.3, companion="inprocess", noise=False, faults={"drop": 0.3, "seed": 4})
    assert [m.get_msgbuf() for m in a.status] == [m.get_msgbuf() for m in b.status]
    assert 0 < len(a.status) < 0.9 * len(a.t)  # replies were really lost


def test_companion_killed_mid_recovery_falls_back_and_a_restart_resumes_cleanly(tmp_path):
    """SIGKILL the companion during a recovery: the SITL's offboard timeout (COM_OF_LOSS_T)
    takes the vehicle to position control, the flight recorder is readable up to about the
    last 100 ms, and a new companion picks up without a spurious detection."""
    from sitl.control.gains import load_controllers
    from sitl.server.server import ServerOptions, SitlServer
    from sitl.server.sitl_scenario import load_sitl_scenario
    from sitl.vehicle import load_vehicle

    port = free_udp_port()
    tlog = tmp_path / "onboard.tlog"
    sc = load_sitl_scenario("experiment")  # 2.8 s of flight before the wall: a real recording
    opts = ServerOptions(endpoints=(f"udpout:127.0.0.1:{port}",), clock="lockstep",
                         lockstep_timeout=0.02, quiet=True, noise=False)  # fmt: skip
    server = SitlServer(load_vehicle(sc.vehicle), load_controllers(), sc, opts)
    status: list = []

    def record(link, msg):
        if msg.get_type() == "CRP_STATUS":
            status.append(msg)

    server.on_receive.append(record)
    with onboard_process(f"udpin:127.0.0.1:{port}", "--tlog", str(tlog)) as first:
        while not (status and status[-1].phase in (3, 4)) and server.sim.t < 5.0:
            server.step()
        assert status and status[-1].phase in (3, 4), "no recovery under way"
        assert server.cmd.mode.name == "OFFBOARD"
        first.kill()
        killed_at = time.time()
        first.wait(timeout=10)
    t_kill = server.sim.t
    while server.sim.t < t_kill + 1.5:
        server.step()
    assert server.cmd.mode.name == "POSCTL"  # COM_OBL_RC_ACT 0: Position
    late = server.cmd.offboard_lost_at - server.cmd.offboard.t
    assert 1.0 < late <= 1.0 + 0.005 + 1e-9  # COM_OF_LOSS_T after the last setpoint
    # the recorder: every complete record readable, at most the unflushed last ~100 ms missing
    stamps = []
    try:
        for usec, _ in read_tlog(tlog, load_dialect()):
            stamps.append(usec)
    except TlogError:
        pass  # a record cut by the kill, at the very end
    assert stamps and killed_at - stamps[-1] * 1e-6 < 0.3
    # a new companion: the vehicle is flying in Position mode, and it must not see a collision
    before = len(status)
    with onboard_process(f"udpin:127.0.0.1:{port}"):
        t_restart = server.sim.t
        while server.sim.t < t_restart + 2.0:
            server.step()
    server.close()
    fresh = status[before:]
    assert len(fresh) > 300 and all(m.collision == 0 and m.phase == 0 for m in fresh)


def eventually(cond, timeout: float = 5.0) -> bool:
    """Poll ``cond`` until it holds (the server runs in another thread)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def _signed_client(url, key: bytes, link_id: int, system=1, component=191):
    from pymavlink import mavutil

    from bridge.signing import Signing, apply

    c = mavutil.mavlink_connection(url, source_system=system, source_component=component,
                                   dialect="common")  # fmt: skip
    apply(c.mav, Signing(key, link_id))
    return c


def test_signing_key_files_must_be_private(tmp_path):
    from bridge.signing import load_key, write_key

    key = write_key(tmp_path / "key", "correct horse battery staple")
    assert len(load_key(key)) == 32
    os.chmod(key, 0o644)
    with pytest.raises(ValueError, match=r"readable by others \(mode 644\).*chmod 600"):
        load_key(key)
    hexkey = tmp_path / "hex"
    hexkey.write_text("ab" * 32)
    os.chmod(hexkey, 0o600)
    assert load_key(hexkey) == bytes([0xAB] * 32)


def test_with_signing_the_sitl_takes_commands_only_signed_from_the_companion(tmp_path):
    from bridge.signing import Signing, load_key, write_key

    key = load_key(write_key(tmp_path / "key", "crp test key"))
    with running_sitl("ground", duration=60.0, signing=Signing(key, 0)) as (server, (url,)):
        companion = _signed_client(url, key, link_id=1)
        hb = companion.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        assert hb is not None  # the SITL's own frames are signed and verify

        def arm(conn, frames=None):
            msg = conn.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            buf = msg.pack(conn.mav)
            conn.write(buf)
            end = time.monotonic() + 1.5
            while time.monotonic() < end:
                m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
                if m is not None and m.command == 400:
                    return buf, m.result
            return buf, None

        # unsigned: rejected and counted, the vehicle stays disarmed (one socket for every
        # case: a second client on the same UDP port would not be heard)
        companion.mav.signing.sign_outgoing = False
        _, result = arm(companion)
        assert result is None and not server.cmd.armed
        assert server.dropped["bad or missing signature"] >= 1
        companion.mav.signing.sign_outgoing = True
        # signed by the companion: accepted
        buf, result = arm(companion)
        assert result == 0 and server.cmd.armed
        # the same signed frame replayed: its time stamp is not newer, rejected
        before = server.dropped["bad or missing signature"]
        companion.write(buf)
        assert eventually(lambda: server.dropped["bad or missing signature"] == before + 1)
        # a forged signature: rejected
        forged = bytearray(buf)
        forged[-1] ^= 0x5A
        companion.write(bytes(forged))
        assert eventually(lambda: server.dropped["bad or missing signature"] == before + 2)
        # correctly signed, but from a ground station's ids: not allowed to command
        companion.mav.srcSystem, companion.mav.srcComponent = 255, 190
        companion.mav.command_long_send(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)  # disarm
        assert eventually(lambda: server.dropped["command not from the companion"] >= 1)
        assert server.cmd.armed


def test_with_signing_the_companion_accepts_nothing_unsigned(tmp_path):
    from bridge.signing import Signing, apply, load_key, write_key

    key_file = write_key(tmp_path / "key", "crp test key")
    key = load_key(key_file)
    port = free_udp_port()
    dialect = load_dialect()
    autopilot = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    apply(autopilot, Signing(key, 0))
    args = ("--signing-key", str(key_file), "--no-named-value-float")
    with (
        onboard_process(f"udpin:127.0.0.1:{port}", *args),
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s,
    ):
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.3)
        checker = dialect.MAVLink(None)
        apply(checker, Signing(key, 9), sign_outgoing=False)  # verifies what comes back

        def sample(t_us, signed):
            autopilot.signing.sign_outgoing = signed
            imu = autopilot.highres_imu_encode(t_us, 0, 0, -9.80665, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                               0, 0xFFFF)  # fmt: skip
            att = autopilot.attitude_quaternion_encode(t_us // 1000, 1, 0, 0, 0, 0, 0, 0)
            s.sendto(imu.pack(autopilot) + att.pack(autopilot), ("127.0.0.1", port))
            answers = []
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                try:
                    data = s.recv(65536)
                except TimeoutError:
                    continue
                answers += [m for m in checker.parse_buffer(data) or []
                            if m.get_type() == "CRP_STATUS"]  # fmt: skip
            return answers

        assert sample(1_000_000, signed=False) == []  # unsigned: ignored
        got = sample(1_005_000, signed=True)
        assert [m.time_usec for m in got] == [1_005_000]  # signed: answered, and signed back


def _udp_samples(mav, s, port, k0, n, spike=False, replies=None):
    """Send n paired IMU + attitude samples (from sample index k0) to crp onboard; what it
    answers meanwhile goes to ``replies`` (read as it comes: a second of answers left unread
    would overflow the socket's buffer)."""
    for k in range(k0, k0 + n):
        t_us = 1_000_000 + 5000 * k
        accel = (-6.0 * G, 0.0, -G) if spike and k < k0 + 3 else (0.0, 0.0, -G)
        gyro_y = -3.0 if spike else 0.0
        imu = mav.highres_imu_encode(t_us, *accel, 0.0, gyro_y, 0.0, 0, 0, 0, 0, 0, 0, 0,
                                     0xFFFF)  # fmt: skip
        att = mav.attitude_quaternion_encode(t_us // 1000, 1, 0, 0, 0, 0, 0, 0)
        s.sendto(imu.pack(mav) + att.pack(mav), ("127.0.0.1", port))
        time.sleep(0.002)
        while replies is not None:
            try:
                replies.append(s.recv(65536, socket.MSG_DONTWAIT))
            except (BlockingIOError, TimeoutError):
                break


def test_samples_stopping_mid_recovery_are_said_at_once_by_the_live_process():
    port = free_udp_port()
    dialect = load_dialect()
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    with (
        onboard_process(f"udpin:127.0.0.1:{port}", "--no-named-value-float"),
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s,
    ):
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.1)
        # a PX4 autopilot, armed and in the air: the only state detection is armed in
        armed = dialect.MAV_MODE_FLAG_SAFETY_ARMED | dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        state = mav.heartbeat_encode(2, dialect.MAV_AUTOPILOT_PX4, armed, 3 << 16, 4).pack(
            mav
        ) + mav.extended_sys_state_encode(0, dialect.MAV_LANDED_STATE_IN_AIR).pack(mav)
        s.sendto(state, ("127.0.0.1", port))
        data: list[bytes] = []
        _udp_samples(mav, s, port, 0, 200, replies=data)  # hover: 1 s, the detector settles
        _udp_samples(mav, s, port, 200, 6, spike=True, replies=data)  # the wall, then nothing
        parser = dialect.MAVLink(None)
        texts = [m.text for d in data for m in parser.parse_buffer(d) or []
                 if m.get_type() == "STATUSTEXT"]  # fmt: skip
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not any("IMU stopped" in t for t in texts):
            try:
                data = s.recv(65536)
            except TimeoutError:
                continue
            texts += [m.text for m in parser.parse_buffer(data) or []
                      if m.get_type() == "STATUSTEXT"]  # fmt: skip
    assert any("collision" in t for t in texts), texts
    assert any("IMU stopped" in t and "not commanding" in t for t in texts), texts


def test_a_signed_collision_end_to_end(tmp_path):
    """SITL and crp onboard both signing, in lockstep over UDP: the pipeline works unchanged."""
    from bridge.signing import Signing, load_key, write_key

    key_file = write_key(tmp_path / "key", "crp end to end")
    port = free_udp_port()
    with onboard_process(f"udpin:127.0.0.1:{port}", "--signing-key", str(key_file)):
        flight = fly("fig3-5", 1.0, companion=str(port), noise=False,
                     signing=Signing(load_key(key_file), 0))  # fmt: skip
    server = flight.server
    assert server.lockstep_timeouts == 0 and not server.dropped
    assert flight.detection_time() - flight.first_contact <= 0.010 + 1e-9
    assert flight.cri() > 0 and "OFFBOARD" in flight.mode
