"""The port layout of PX4 SITL (MAVSDK 14540, ground station 14550, the companion its own
port), and a second program on a taken port refused loudly instead of silently starved."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from bridge.dialect import load as load_dialect
from bridge.links import COMPANION_PORT, COMPANION_URL, GCS_PORT, MAVSDK_PORT, open_link
from tests.sitl_harness import free_udp_port, onboard_process

CRP = str(Path(sys.executable).with_name("crp"))


def test_crp_sitl_sends_to_each_program_its_own_port_and_crp_onboard_listens_on_its_own():
    from bridge.cli import build_parser
    from sitl.server.cli import DEFAULT_ENDPOINTS

    sent_to = [url.rsplit(":", 1)[1] for url in DEFAULT_ENDPOINTS]
    assert sent_to == [str(p) for p in (MAVSDK_PORT, GCS_PORT, COMPANION_PORT)]
    assert (MAVSDK_PORT, GCS_PORT) == (14540, 14550)  # PX4 SITL's, as its users know them
    assert len({MAVSDK_PORT, GCS_PORT, COMPANION_PORT}) == 3
    args = build_parser().parse_args(["onboard"])
    assert args.connect == COMPANION_URL == f"udpin:127.0.0.1:{COMPANION_PORT}"


def test_a_second_link_on_a_taken_port_is_refused_naming_the_port():
    port = free_udp_port()
    dialect = load_dialect()
    first = open_link(f"udpin:127.0.0.1:{port}", dialect, 1, 191)
    try:
        with pytest.raises(ValueError, match=f"UDP port {port} is already in use"):
            open_link(f"udpin:127.0.0.1:{port}", dialect, 1, 191)
        with pytest.raises(ValueError, match=f"UDP port {port} is already in use"):
            open_link(f"udpin:0.0.0.0:{port}", dialect, 1, 191)
        # and a program that binds as pymavlink does (SO_REUSEADDR) is refused by the system
        with pytest.raises(OSError):
            mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    finally:
        first.close()
    open_link(f"udpin:127.0.0.1:{port}", dialect, 1, 191).close()  # free again: it opens


def _second_onboard(port: int) -> subprocess.CompletedProcess:
    return subprocess.run([CRP, "onboard", "--connect", f"udpin:127.0.0.1:{port}",
                           "--duration", "5"], capture_output=True, text=True,
                          timeout=120)  # fmt: skip


def test_a_second_crp_onboard_on_the_same_port_exits_with_one_line_naming_it():
    port = free_udp_port()
    with onboard_process(f"udpin:127.0.0.1:{port}"):
        second = _second_onboard(port)
    assert second.returncode == 2
    errors = [line for line in second.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and f"UDP port {port} is already in use" in errors[0], second.stderr
    assert "Traceback" not in second.stderr


def test_crp_onboard_refuses_a_port_another_program_listens_on():
    """A pymavlink listener (as MAVProxy or a script) holds the port first."""
    port = free_udp_port()
    other = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    try:
        second = _second_onboard(port)
    finally:
        other.close()
    assert second.returncode == 2 and f"UDP port {port} is already in use" in second.stderr
