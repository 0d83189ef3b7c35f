"""Shared fixtures. The numba kernel compiles on first use (cached in ~/.cache/crp/numba)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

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
