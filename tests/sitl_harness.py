"""Running the SITL server in a background thread for tests, with a free loopback port."""

from __future__ import annotations

import asyncio
import threading
from contextlib import contextmanager

from bridge.links import free_udp_port
from bridge.onboard import spawn
from sitl.control.gains import load_controllers
from sitl.server.server import ServerOptions, SitlServer
from sitl.server.sitl_scenario import load_sitl_scenario
from sitl.vehicle import load_vehicle


@contextmanager
def running_sitl(scenario="ground", duration=30.0, links=1, **options):
    """Yield (server, client_urls): the server sends to each URL's port on loopback."""
    ports = [free_udp_port() for _ in range(links)]
    sc = load_sitl_scenario(scenario)
    endpoints = tuple(f"udpout:127.0.0.1:{p}" for p in ports)
    opts = ServerOptions(endpoints=endpoints, quiet=True, **options)
    server = SitlServer(load_vehicle(sc.vehicle), load_controllers(), sc, opts)
    stop = threading.Event()

    def serve():
        end = server.sim.t + duration
        try:
            while not stop.is_set() and server.sim.t < end:
                server.step()
        finally:
            server.close()

    server.start_clock()
    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield server, [f"udpin:127.0.0.1:{p}" for p in ports]
    finally:
        stop.set()
        thread.join(timeout=10.0)


def at_the_wall_params(folder, **changes) -> str:
    """params/pipeline.toml for a ``crp onboard`` process started with the vehicle already at
    the wall (a Chapter 3 preset): no rate window and no settling time, because such a process
    has no approach to follow (a vehicle's companion has flown it; an in-process companion is
    given its time stamps, sitl.studies.flight). ``changes``: other [vehicle] or
    [reorientation] keys to set (name = value, as TOML). Returns the file's path."""
    from crp_onboard.params import DEFAULT_FILE, load_params

    lines = DEFAULT_FILE.read_text().splitlines()
    changes = {"rate_window": 0.0, "detector_settle": 0.0, **changes}
    for key, value in changes.items():
        k = next(i for i, x in enumerate(lines) if x.startswith(f"{key} "))
        lines[k] = f"{key} = {value}"
    path = folder / "pipeline-at-the-wall.toml"
    path.write_text("\n".join(lines) + "\n")
    load_params(path)  # valid
    return str(path)


@contextmanager
def onboard_process(url: str, *args: str, timeout: float = 60.0):
    """Start ``crp onboard --connect url`` as a separate process; yield it once it listens."""
    import subprocess

    proc = spawn(url, *args, timeout=timeout)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


async def first(stream, cond=lambda _: True, timeout=10.0):
    """The first item of a MAVSDK telemetry stream that satisfies ``cond``."""

    async def scan():
        async for item in stream:
            if cond(item):
                return item

    return await asyncio.wait_for(scan(), timeout)
