"""Shared fixtures. The numba kernel compiles on first use (cached in __pycache__ afterwards)."""

from __future__ import annotations

import os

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
