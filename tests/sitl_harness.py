"""Running the SITL server in a background thread for tests, with a free loopback port."""

from __future__ import annotations

import socket
import threading
from contextlib import contextmanager

from sitl.control.gains import load_controllers
from sitl.server.server import ServerOptions, SitlServer
from sitl.server.sitl_scenario import load_sitl_scenario
from sitl.vehicle import load_vehicle


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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


@contextmanager
def onboard_process(url: str, *args: str, timeout: float = 60.0):
    """Start ``crp onboard --connect url`` as a separate process; yield it once it listens."""
    import subprocess
    import sys
    import time
    from pathlib import Path

    crp = Path(sys.executable).with_name("crp")
    cmd = [str(crp), "onboard", "--connect", url, *args]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    lines = []
    end = time.monotonic() + timeout
    try:
        while time.monotonic() < end:
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                raise RuntimeError(f"crp onboard exited: {''.join(lines)}")
            lines.append(line)
            if "listening on" in line:
                break
        else:
            raise RuntimeError(f"crp onboard did not start: {''.join(lines)}")
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
