"""Speed of a Monte Carlo campaign as a user runs it (not a test: it prints its figures).

Runs ``crp montecarlo --campaign full --trials N --noise --jobs J`` (§5.6.2's full-pipeline
recovery campaign with our IMU noise: N trials with characterization and N without, so 2N SITL
flights, on J local worker processes) in its own process, tables only, into a temporary
folder. Printed: wall-clock time (target for N = 1000 on 2 cores: ≤ 60 s), the CPU time of the
command and its workers and per flight (a shared machine's load disturbs CPU time far less than
wall-clock time), and the load average at the start and the end.

Usage: python benchmarks/bench_campaign.py [--trials 1000] [--jobs 2] [--seed 1] [--out FILE]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=1000, help="trials per campaign [1000]")
    ap.add_argument("--jobs", type=int, default=2, help="local worker processes [2]")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", help="also write the figures to this file")
    args = ap.parse_args()
    crp = Path(sys.executable).with_name("crp")
    with tempfile.TemporaryDirectory(prefix="crp-bench-campaign-") as out:
        cmd = [str(crp), "montecarlo", "--campaign", "full", "--trials", str(args.trials),
               "--seed", str(args.seed), "--noise", "--jobs", str(args.jobs), "--out", out,
               "--no-plots", "--quiet"]  # fmt: skip
        load_start = os.getloadavg()
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        load_end = os.getloadavg()
        if proc.returncode != 0:
            sys.exit(
                f"bench_campaign: {' '.join(cmd)} failed (exit code {proc.returncode}):\n"
                f"{proc.stderr}{proc.stdout[-2000:]}"
            )
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = ru.ru_utime + ru.ru_stime
    flights = 2 * args.trials
    shown = " ".join([*cmd[1:-4], "--no-plots"])
    lines = [
        f"bench_campaign: crp {shown} ({platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()})",
        f"  wall clock {wall:.1f} s for {flights} flights (target for 1000 trials on 2 cores: "
        f"<= 60 s); load average {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end",
        f"  CPU time {cpu:.1f} s in all, {1e3 * cpu / flights:.1f} ms a flight "
        f"(on {args.jobs} cores: {cpu / args.jobs:.1f} s of wall clock if they were free)",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
