"""Timing benchmark of the MAVLink SITL (not a test: it prints its figures).

1. Real time: ``crp sitl --realtime`` in its own process; a pymavlink client on UDP loopback
   timestamps every HIGHRES_IMU and ATTITUDE on arrival for ``--window`` s (10 s) after a
   1 s settling period. Printed: each message's rate (target 200 ± 2 Hz) and the p50/p99/max
   gap between consecutive arrivals (target p99 < 7 ms).
2. Lockstep: ``crp sitl --lockstep`` in its own process, flying the §4.2.2 experiment preset,
   with the minimal echo companion (``bridge.echo``, one CRP_STATUS per HIGHRES_IMU) in this
   process over UDP loopback. Printed: simulated seconds per wall-clock second (target ≥ 30×),
   the CPU time per sample of the server and of the companion (a shared machine's load disturbs
   it far less than wall-clock time) and the server's lockstep time-outs (should be 0).

3. With ``--profile``: where a lockstep sample's time goes. The server runs in this process
   (cProfile in CPU time, 2000 samples after 200 of settling), the echo companion in another;
   printed: CPU and wall time per sample (the profiler's own cost included) and own time by part.

The load average is printed beside each figure.

Usage: python benchmarks/bench_sitl.py [--window 10] [--lockstep-duration 30] [--profile]
       [--out FILE]
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from bridge.echo import EchoCompanion
from bridge.links import free_udp_port


def crp_command() -> list[str]:
    """The ``crp`` console script of this interpreter's environment."""
    script = Path(sys.executable).with_name("crp")
    if script.exists():
        return [str(script)]
    found = shutil.which("crp")
    if found is None:
        sys.exit("bench_sitl: no `crp` script found; install the project (pip install -e .)")
    return [found]


def start_sitl(port: int, *args: str) -> subprocess.Popen:
    cmd = [*crp_command(), "sitl", "--out", f"udpout:127.0.0.1:{port}", *args]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def gap_stats(arrivals: list[float]) -> tuple[float, float, float, float]:
    """(rate Hz, p50 gap ms, p99 gap ms, max gap ms) of arrival times (s)."""
    t = np.asarray(arrivals)
    gaps = np.diff(t) * 1e3
    rate = (len(t) - 1) / (t[-1] - t[0])
    return rate, float(np.percentile(gaps, 50)), float(np.percentile(gaps, 99)), float(gaps.max())


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def bench_realtime(window: float, say) -> None:
    port = free_udp_port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    proc = start_sitl(port, "--realtime", "--scenario", "experiment", "--quiet",
                      "--duration", str(window + 5.0))  # fmt: skip
    try:
        if client.recv_match(type="HEARTBEAT", blocking=True, timeout=60.0) is None:
            sys.exit(f"bench_sitl: the SITL did not start: {proc.stderr.read()}")
        settle_end = time.perf_counter() + 1.0
        while time.perf_counter() < settle_end:
            client.recv_match(blocking=True, timeout=0.1)
        arrivals: dict[str, list[float]] = {"HIGHRES_IMU": [], "ATTITUDE": []}
        stamps: list[int] = []
        end = time.perf_counter() + window
        while time.perf_counter() < end:
            m = client.recv_match(type=["HIGHRES_IMU", "ATTITUDE"], blocking=True, timeout=0.1)
            if m is None:
                continue
            arrivals[m.get_type()].append(time.perf_counter())
            if m.get_type() == "HIGHRES_IMU":
                stamps.append(m.time_usec)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        client.close()
    say(f"real time, {window:g} s window, SITL in its own process, client on UDP loopback "
        f"({_load()}):")  # fmt: skip
    for name, t in arrivals.items():
        rate, p50, p99, worst = gap_stats(t)
        say(f"  {name:<12} {rate:7.2f} Hz (target 200 ± 2)   gap p50 {p50:5.2f} ms, "
            f"p99 {p99:5.2f} ms (target < 7), max {worst:6.2f} ms")  # fmt: skip
    steps = np.diff(stamps)
    say(f"  HIGHRES_IMU time_usec steps: {np.unique(steps).tolist()} µs "
        f"(simulated clock; a missing sample would show as 10000)")  # fmt: skip


def bench_lockstep(duration: float, say) -> None:
    port = free_udp_port()
    times: list[tuple[float, int]] = []

    def record(_echo, msg):
        if msg.get_type() == "HIGHRES_IMU":
            times.append((time.perf_counter(), msg.time_usec))

    echo = EchoCompanion(f"udpin:127.0.0.1:{port}", on_message=record).start()
    cpu0, own0 = _children_cpu(), time.process_time()
    proc = start_sitl(port, "--lockstep", "--scenario", "experiment",
                      "--duration", str(duration))  # fmt: skip
    try:
        proc.wait(timeout=600)
    finally:
        echo.stop()
    server_cpu, echo_cpu = _children_cpu() - cpu0, time.process_time() - own0
    if len(times) < 2:
        sys.exit(f"bench_sitl: no lockstep samples arrived: {proc.stderr.read()}")
    wall = times[-1][0] - times[0][0]
    simulated = (times[-1][1] - times[0][1]) * 1e-6
    say(f"lockstep, §4.2.2 experiment preset, echo companion in another process, UDP loopback "
        f"({_load()}):")  # fmt: skip
    say(f"  {simulated:.2f} simulated s in {wall:.2f} wall s: {simulated / wall:.1f}x real time "
        f"(target >= 30x); {echo.answered} samples answered")  # fmt: skip
    n = max(1, echo.answered)
    per_server, per_echo = 1e6 * server_cpu / n, 1e6 * echo_cpu / n
    say(f"  CPU time: server {server_cpu:.2f} s with its start-up ({per_server:.0f} µs a "
        f"sample), echo companion {echo_cpu:.2f} s ({per_echo:.0f} µs a sample)")  # fmt: skip
    for line in proc.stderr.read().strip().splitlines()[1:]:  # after the start-up banner
        say(f"  server: {line}")


PARTS = (
    ("server (sitl/server)", ("sitl/server/",)),
    ("MAVLink decode (generated dialect)", ("bridge/dialect/",)),
    ("MAVLink framing and links", ("bridge/framing.py", "bridge/links.py", "pymavlink/")),
    ("estimator and IMU (sitl/sensors)", ("sitl/sensors/",)),
    ("controllers (sitl/control)", ("sitl/control/",)),
    ("physics kernel and simulator", ("sitl/physics/", "sitl/simulator.py")),
    ("rotations (sitl/rotations.py)", ("sitl/rotations.py",)),
    ("numpy", ("numpy/",)),
)


def profile_lockstep(say) -> None:
    import cProfile
    import pstats

    from sitl.control.gains import load_controllers
    from sitl.server.server import ServerOptions, SitlServer
    from sitl.server.sitl_scenario import load_sitl_scenario
    from sitl.vehicle import load_vehicle

    port = free_udp_port()
    code = (
        "import sys; from bridge.echo import EchoCompanion; "
        f"e = EchoCompanion('udpin:127.0.0.1:{port}').start(); sys.stdin.read(); e.stop()"
    )
    echo = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE)
    try:
        sc = load_sitl_scenario("experiment")
        opts = ServerOptions(endpoints=(f"udpout:127.0.0.1:{port}",), clock="lockstep",
                             quiet=True, estimate=True)  # fmt: skip
        server = SitlServer(load_vehicle(sc.vehicle), load_controllers(), sc, opts)
        for _ in range(200):  # the echo starting up; the kernel loaded
            server.step()
        prof = cProfile.Profile(time.process_time)
        c0, w0 = time.process_time(), time.perf_counter()
        prof.enable()
        for _ in range(2000):
            server.step()
        prof.disable()
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        server.close()
    finally:
        echo.communicate(b"", timeout=10)
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())
    by_part = dict.fromkeys([p for p, _ in PARTS] + ["sockets (sendto, recvfrom, select)",
                                                     "other (builtins, Python)"], 0.0)  # fmt: skip
    for (path, _line, name), v in st.stats.items():
        if any(k in name for k in ("sendto", "recvfrom", "select.select")):
            part = "sockets (sendto, recvfrom, select)"
        else:
            part = next((p for p, keys in PARTS if any(k in path for k in keys)),
                        "other (builtins, Python)")  # fmt: skip
        by_part[part] += v[2]
    say(f"where a lockstep sample's time goes, server in this process, echo in another "
        f"({_load()}): {1e6 * cpu / 2000:.0f} µs CPU and {1e6 * wall / 2000:.0f} µs wall a "
        "sample, profiled (cProfile in CPU time)")  # fmt: skip
    for part, t in by_part.items():
        say(f"    {part:<38} {100 * t / total:5.1f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", type=float, default=10.0, help="real-time window, s [10]")
    ap.add_argument("--lockstep-duration", type=float, default=30.0, help="simulated s [30]")
    ap.add_argument("--profile", action="store_true", help="also profile a lockstep sample")
    ap.add_argument("--out", help="also write the output to this file")
    args = ap.parse_args()
    lines: list[str] = []

    def say(text: str) -> None:
        print(text, flush=True)
        lines.append(text)

    say(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    bench_realtime(args.window, say)
    bench_lockstep(args.lockstep_duration, say)
    if args.profile:
        profile_lockstep(say)
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
