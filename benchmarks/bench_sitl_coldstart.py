"""The first real-time take-off after install (not a test: it prints its figures).

``crp sitl --realtime`` is started with an empty numba cache (a temporary ``NUMBA_CACHE_DIR``,
never the shared ``~/.cache/crp/numba``), as on a fresh install: it serves at once on the
interpreted physics kernel while another process compiles the kernel, then changes over to the
compiled one (``sitl.kernel``), and says so in a STATUSTEXT. A pymavlink client on UDP loopback
waits for the first HEARTBEAT, arms, takes off to MIS_TAKEOFF_ALT and waits for Hold, then
listens on until the change-over (or ``--wait`` s), timestamping every HIGHRES_IMU on arrival.
Printed: the time to the first HEARTBEAT (target ≤ 5 s), the largest and 99th-percentile gap
between HIGHRES_IMU arrivals in the first 10 s and over the whole run, the time of the
change-over and the largest gap around it (± 1 s), every "behind real time" STATUSTEXT, the
load average and the SITL's CPU time (with its compiling process).

Usage: python benchmarks/bench_sitl_coldstart.py [--warm] [--wait 180] [--out FILE]
  (--warm: keep the normal numba cache)
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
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
CHANGE_OVER = "Physics kernel compiled"


def _gaps(arrivals: list[float], lo: float, hi: float) -> tuple[float, float, int]:
    """(largest, p99 gap ms, samples) of the arrivals within [lo, hi] (s)."""
    t = np.array([a for a in arrivals if lo <= a <= hi])
    if len(t) < 2:
        return float("nan"), float("nan"), len(t)
    g = np.diff(t) * 1e3
    return float(g.max()), float(np.percentile(g, 99)), len(t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm", action="store_true", help="use the normal numba cache")
    ap.add_argument("--wait", type=float, default=180.0, help="s to wait for the change-over")
    ap.add_argument("--out", help="also write the figures to this file")
    args = ap.parse_args()
    port = free_udp_port()
    env = dict(os.environ)
    cache = None
    if not args.warm:
        cache = tempfile.TemporaryDirectory(prefix="crp-numba-cold-")
        env["NUMBA_CACHE_DIR"] = cache.name
    crp = Path(sys.executable).with_name("crp")
    load_start = os.getloadavg()
    t0 = time.monotonic()
    cmd = [str(crp), "sitl", "--out", f"udpout:127.0.0.1:{port}", "--duration", str(args.wait + 60)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    changed_at = None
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
        end = time.monotonic() + args.wait
        while time.monotonic() < end:
            m = c.recv_match(blocking=True, timeout=0.5)
            if m is None:
                continue
            now = time.monotonic() - t0
            kind = m.get_type()
            if kind == "HIGHRES_IMU":
                arrivals.append(now)
            elif kind == "STATUSTEXT":
                texts.append(m.text)
                if m.text.startswith(CHANGE_OVER[:40]) and changed_at is None:
                    changed_at = now
            elif kind == "HEARTBEAT" and m.custom_mode == PX4_HOLD and hold_at is None:
                hold_at = now
            settled = args.warm or (changed_at is not None and now - changed_at > 2.0)
            if hold_at is not None and now - hold_at > 2.0 and now > 10.0 and settled:
                break
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=30)
        if cache is not None:
            cache.cleanup()
    cpu = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_end = os.getloadavg()
    lines = [
        f"bench_sitl_coldstart ({'warm' if args.warm else 'cold'} numba cache; "
        f"{platform.machine()}, {os.cpu_count()} cores; load average {load_start[0]:.2f} at the "
        f"start, {load_end[0]:.2f} at the end)",
        f"  first HEARTBEAT {first_heartbeat:.1f} s after start (target <= 5 s)",
    ]
    big, p99, n = _gaps(arrivals, 0.0, 10.0)
    lines.append(f"  first 10 s: {n} HIGHRES_IMU, largest gap {big:.1f} ms, p99 {p99:.1f} ms")
    big, p99, n = _gaps(arrivals, 0.0, float("inf"))
    lines.append(f"  whole run: {n} HIGHRES_IMU, largest gap {big:.1f} ms, p99 {p99:.1f} ms; "
                 f"take-off to Hold {'reached' if hold_at else 'NOT reached'}"
                 + (f" at {hold_at:.1f} s" if hold_at else ""))  # fmt: skip
    if changed_at is not None:
        big, _, _ = _gaps(arrivals, changed_at - 1.0, changed_at + 1.0)
        lines.append(f"  changed over to the compiled kernel at {changed_at:.1f} s; largest gap "
                     f"within 1 s of it {big:.1f} ms")  # fmt: skip
    elif not args.warm:
        lines.append(f"  no change-over to the compiled kernel within {args.wait:g} s")
    behind = [t for t in texts if "behind real time" in t]
    lines.append(
        f"  'behind real time' reports: {len(behind)}" + (f" ({behind[0]!r} …)" if behind else "")
    )
    lines.append(
        f"  CPU time of the SITL and its compiling process: {cpu.ru_utime + cpu.ru_stime:.1f} s"
    )
    for line in err.splitlines():
        if "kernel" in line or "stopped" in line:
            lines.append(f"  sitl: {line}")
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
