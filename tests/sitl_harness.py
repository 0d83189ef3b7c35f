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
    # the compiled kernel before the first HEARTBEAT, even on a cold cache: these tests time the
    # real-time loop (sitl.kernel's interpreted start is tested in tests/test_kernel.py)
    options.setdefault("compile_in_background", False)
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
