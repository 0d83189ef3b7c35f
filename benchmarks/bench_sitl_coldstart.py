"""The first real-time take-off after install (not a test: it prints its figures).

``crp sitl --realtime`` is started with an empty numba cache (a temporary ``NUMBA_CACHE_DIR``,
never the shared ``~/.cache/crp/numba``), so the physics kernel compiles from scratch, as on a
fresh install. A pymavlink client on UDP loopback waits for the first HEARTBEAT, arms, takes off
to MIS_TAKEOFF_ALT and waits for Hold, timestamping every HIGHRES_IMU on arrival. Printed: the
time to the first HEARTBEAT (it includes the compilation), the largest and the 99th-percentile
gap between HIGHRES_IMU arrivals from the first HEARTBEAT to two seconds into Hold (target: no
gap over 20 ms), and every "behind real time" STATUSTEXT the SITL sent.

Usage: python benchmarks/bench_sitl_coldstart.py [--warm]   (--warm: keep the normal cache)
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from bridge.links import free_udp_port

PX4_HOLD = (4 << 16) | (3 << 24)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm", action="store_true", help="use the normal numba cache")
    args = ap.parse_args()
    port = free_udp_port()
    env = dict(os.environ)
    cache = None
    if not args.warm:
        cache = tempfile.TemporaryDirectory(prefix="crp-numba-cold-")
        env["NUMBA_CACHE_DIR"] = cache.name
    crp = Path(sys.executable).with_name("crp")
    t0 = time.monotonic()
    proc = subprocess.Popen([str(crp), "sitl", "--out", f"udpout:127.0.0.1:{port}",
                             "--duration", "120"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=120)
        if hb is None:
            sys.exit("bench_sitl_coldstart: no HEARTBEAT within 120 s")
        first_heartbeat = time.monotonic() - t0
        arrivals: list[float] = []
        texts: list[str] = []
        c.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm
        c.mav.command_long_send(1, 1, 22, 0, 0, 0, 0, 0, 0, 0, float("nan"))  # take off
        hold_at = None
        end = time.monotonic() + 90.0
        while time.monotonic() < end:
            m = c.recv_match(blocking=True, timeout=0.5)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "HIGHRES_IMU":
                arrivals.append(time.monotonic())
            elif kind == "STATUSTEXT":
                texts.append(m.text)
            elif kind == "HEARTBEAT" and m.custom_mode == PX4_HOLD and hold_at is None:
                hold_at = time.monotonic()
            if hold_at is not None and time.monotonic() - hold_at > 2.0:
                break
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
        if cache is not None:
            cache.cleanup()
    gaps = np.diff(arrivals) * 1e3
    load = os.getloadavg()[0]
    print(f"bench_sitl_coldstart ({'warm' if args.warm else 'cold'} numba cache; "
          f"{platform.machine()}, {os.cpu_count()} cores, load {load:.1f})")  # fmt: skip
    print(f"  first HEARTBEAT {first_heartbeat:.1f} s after start (includes compiling the kernel)")
    print(f"  take-off to Hold: {'reached' if hold_at else 'NOT reached'}; HIGHRES_IMU "
          f"{len(arrivals)} samples, largest gap {gaps.max():.1f} ms, "
          f"p99 {np.percentile(gaps, 99):.1f} ms (target: no gap over 20 ms)")  # fmt: skip
    behind = [t for t in texts if "behind real time" in t]
    print(
        f"  'behind real time' reports: {len(behind)}" + (f" ({behind[0]!r} …)" if behind else "")
    )
    for line in err.splitlines():
        if "kernel ready" in line or "behind" in line or "stopped" in line:
            print(f"  sitl: {line}")


if __name__ == "__main__":
    main()
