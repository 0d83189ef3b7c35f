"""Shared fixtures. The numba kernel compiles on first use (cached in ~/.cache/crp/numba).

The tests' own MAVLink clients (pymavlink's mavutil, as a ground station would use it) speak
MAVLink 2 from the first byte. pymavlink picks its wire version from MAVLINK20 when mavutil is
first imported, so it is set here, once, before any test module imports pymavlink: whichever
file pytest collects first, every client is the same. crp's own links do not depend on it (they
frame and parse with crp's MAVLink 2 dialect themselves).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MPLBACKEND", "Agg")

from pathlib import Path

import pytest

from sitl.control.gains import load_controllers
from sitl.vehicle import load_vehicle


@pytest.fixture(scope="session")
def navi():
    return load_vehicle("navi")


@pytest.fixture(scope="session")
def spiri():
    return load_vehicle("spiri")


@pytest.fixture(scope="session")
def controllers():
    return load_controllers()


# The corpus of real flight logs (public PX4 and ArduPilot flights) lives beside the checkout in
# ../shared/reallogs, never in the repository; CRP_REALLOGS points elsewhere.
REALLOGS = Path(
    os.environ.get("CRP_REALLOGS", Path(__file__).resolve().parents[2] / "shared" / "reallogs")
)


@pytest.fixture(scope="session")
def reallogs() -> Path:
    """The real-log folder, or a skip that says where it was looked for."""
    if not (REALLOGS / "MANIFEST.md").is_file():
        pytest.skip(f"real flight logs not found at {REALLOGS} (set CRP_REALLOGS)")
    return REALLOGS
