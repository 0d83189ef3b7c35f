"""The SITL server's observer hooks (on_receive, on_send, after_step): what studies and tests
watch the server through instead of replacing its methods."""

from __future__ import annotations

from bridge.dialect import load as load_dialect
from bridge.tlog import read_tlog
from sitl.studies.flight import fly


def test_the_recorded_messages_are_the_tlogs_in_order(tmp_path):
    """fly(messages=...) records through on_send and on_receive: every message sent and
    received, in the tlog's order, including the parameter protocol's answers (which keep
    the server's send from construction on, so a replaced ``server.send`` never saw them)."""
    tlog = tmp_path / "flight.tlog"
    messages: list = []
    fly("fig3-5", 0.1, companion="inprocess", noise=False, tlog=str(tlog), messages=messages)
    logged = [bytes(m.get_msgbuf()) for _, m in read_tlog(tlog, load_dialect())]
    assert [bytes(m.get_msgbuf()) for m in messages] == logged
    kinds = {m.get_type() for m in messages}
    assert {"HIGHRES_IMU", "CRP_STATUS", "PARAM_VALUE"} <= kinds


def test_hooks_see_a_message_before_it_is_handled_and_every_step_after_it_ends():
    seen: list[tuple[int, int]] = []  # (CRP_STATUS time stamp, the server's answered time then)
    steps: list[int] = []

    def hook(flight_server):
        def on_receive(link, msg):
            if msg.get_type() == "CRP_STATUS":
                seen.append((msg.time_usec, flight_server.answered_usec))

        flight_server.on_receive.append(on_receive)
        flight_server.after_step.append(lambda s: steps.append(s.sample))

    f = fly("fig3-5", 0.05, companion="inprocess", noise=False,
            companion_hook=lambda core, server: hook(server))  # fmt: skip
    assert seen and all(answered < stamp for stamp, answered in seen)  # not yet handled
    assert f.server.answered_usec == max(stamp for stamp, _ in seen)  # then handled
    n = len(f.t) - 1  # samples stepped (sample 0 is the starting state)
    assert steps == list(range(steps[0], steps[0] + n))  # each step once, after its count
