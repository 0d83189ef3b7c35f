"""Links from connection strings: serial devices as the ODROID–Pixhawk case names them."""

from __future__ import annotations

import os
import time
from collections import Counter

import pytest

from bridge.dialect import load as load_dialect
from bridge.links import Link, serial_device


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("/dev/ttySAC0:921600", ("/dev/ttySAC0", 921600)),
        ("/dev/ttyUSB0,57600", ("/dev/ttyUSB0", 57600)),  # MAVProxy's form
        ("/dev/ttyS1", ("/dev/ttyS1", 921600)),
        ("udpin:127.0.0.1:14540", (None, 0)),
        ("tcp:192.168.1.5:5760", (None, 0)),
    ],
)
def test_serial_connection_strings(url, expected):
    assert serial_device(url) == expected


def test_bad_baud_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="baud rate 7 out of range"):
        serial_device("/dev/ttyUSB0:7")


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_a_serial_link_reads_and_writes_frames_through_a_pty():
    """A pseudo-terminal stands in for the Pixhawk's TELEM2: frames cross it both ways."""
    pytest.importorskip("serial", reason="pyserial is a dependency of the serial link")
    master, slave = os.openpty()
    dialect = load_dialect()
    link = Link(f"{os.ttyname(slave)}:921600", dialect, 1, 191)
    try:
        autopilot = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
        frames = b"".join(
            autopilot.highres_imu_encode(5000 * k, 0, 0, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                         0xFFFF).pack(autopilot)
            for k in range(50)
        )  # fmt: skip
        os.write(master, frames)
        got: list = []
        dropped: Counter = Counter()
        end = time.monotonic() + 5.0
        while len(got) < 50 and time.monotonic() < end:
            got += list(link.receive(dropped))
            time.sleep(0.01)
        assert [m.time_usec for m in got] == [5000 * k for k in range(50)] and not dropped
        reply = dialect.MAVLink(None, srcSystem=1, srcComponent=191)
        link.write(reply.crp_status_encode(5000, 0.5, [1, 0, 0], 1, 2).pack(reply))
        time.sleep(0.05)
        parser = dialect.MAVLink(None)
        back = parser.parse_buffer(os.read(master, 4096))
        assert back[0].get_type() == "CRP_STATUS" and back[0].cri == 0.5
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_a_port_that_cannot_be_opened_is_a_clear_error(capsys):
    from bridge.cli import main

    assert main(["onboard", "--connect", "/dev/ttyNOPE:921600", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "/dev/ttyNOPE:921600: cannot open the link" in err
