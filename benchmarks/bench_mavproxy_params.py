"""Seconds from MAVProxy's start to its full parameter list, against `crp sitl` (real time),
with the SITL's MAVLink FTP answer (sitl.server.ftp) and without it (MAVProxy's FTP attempt
then times out before it falls back to the parameter protocol), for both personalities.

    nice -n 5 .venv/bin/python benchmarks/bench_mavproxy_params.py [--runs 2]

MAVProxy 1.8.75 is run as a user runs it: its param, ftp and mode modules, over UDP.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl.server.server import personality
from tests.sitl_harness import running_sitl
from tests.test_sitl_px4_mavproxy import Console

RESULTS = Path(__file__).resolve().parent / "results" / "mavproxy_params.txt"


def one(autopilot: str, ftp: bool) -> float:
    with (
        TemporaryDirectory() as tmp,
        running_sitl("ground", duration=120.0, personality=personality(autopilot)) as (
            server,
            (url,),
        ),
    ):
        if not ftp:  # as before: FTP requests go unanswered
            server._targeted.pop("FILE_TRANSFER_PROTOCOL")
        start = time.monotonic()
        mp = Console(url, Path(tmp), "param,ftp,mode")
        try:
            mp.wait_for("Received ", 60.0)
            return time.monotonic() - start
        finally:
            mp.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2, help="runs per case (at least 1)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    lines = [f"{'autopilot':10} {'FTP answered':>12} {'s to all parameters (median)':>30}"]
    for autopilot in ("px4", "ardupilot"):
        for ftp in (True, False):
            times = [one(autopilot, ftp) for _ in range(args.runs)]
            lines.append(f"{autopilot:10} {'yes' if ftp else 'no':>12} "
                         f"{statistics.median(times):30.1f}")  # fmt: skip
            print(lines[-1], flush=True)
    given = " ".join(argv if argv is not None else sys.argv[1:])
    RESULTS.write_text(f"# nice -n 5 .venv/bin/python benchmarks/bench_mavproxy_params.py {given}\n"
                       + "\n".join(lines) + "\n")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
