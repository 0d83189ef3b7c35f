"""Reading and replaying the real-log corpus (not a test: it prints its figures).

For every log of ../shared/reallogs (or CRP_REALLOGS): the CPU time to read it into messages
(``bridge.flightlog.open_flight_log``: PX4 ULog through pyulog, ArduPilot DataFlash through
pymavlink's DFReader index, tlogs), in µs per message, and the CPU time to replay it through the
onboard core without writing an output tlog (``bridge.replay.replay_log``), in µs per IMU
sample. Target: the whole corpus (16 logs, ~20 MB) replayed in well under 40 s of CPU, so that
the corpus tests stay inside the test-suite budget.

Usage: python benchmarks/bench_logs.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

from bridge.companion import OnboardOptions
from bridge.dialect import load as load_dialect
from bridge.flightlog import LogError, open_flight_log
from bridge.replay import replay_log
from bridge.tlog import TlogError
from crp_onboard.params import load_params

REALLOGS = Path(os.environ.get("CRP_REALLOGS", Path(__file__).resolve().parents[2] / "shared"
                               / "reallogs"))  # fmt: skip


def read_all(path: Path, dialect) -> int:
    n = 0
    try:
        for _ in open_flight_log(path, dialect):
            n += 1
    except (LogError, TlogError):
        pass  # a log cut inside its last message: read to there, as replay does
    return n


def replay(path: Path):
    try:
        return replay_log(path, None, load_params(), OnboardOptions(quiet=True)).summary
    except (LogError, TlogError) as exc:
        return exc.summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N [3]")
    args = ap.parse_args()
    logs = sorted(p for p in REALLOGS.glob("*") if p.suffix in (".ulg", ".bin", ".tlog"))
    if not logs:
        raise SystemExit(f"no logs in {REALLOGS} (set CRP_REALLOGS)")
    dialect = load_dialect()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; {len(logs)} logs, "
          f"{sum(p.stat().st_size for p in logs) / 1e6:.1f} MB, best of {args.repeat}")  # fmt: skip
    print(f"{'log':66s} {'msgs':>7s} {'read µs/msg':>11s} {'IMU':>6s} {'replay µs/IMU':>13s}")
    total_read = total_replay = 0.0
    for path in logs:
        best_read = best_replay = float("inf")
        for _ in range(args.repeat):
            t0 = time.process_time()
            n = read_all(path, dialect)
            best_read = min(best_read, time.process_time() - t0)
            t0 = time.process_time()
            s = replay(path)
            best_replay = min(best_replay, time.process_time() - t0)
        total_read += best_read
        total_replay += best_replay
        per_imu = f"{1e6 * best_replay / s.imu.count:13.1f}" if s.imu.count else f"{'-':>13s}"
        print(f"{path.name:66s} {n:7d} {1e6 * best_read / n:11.1f} {s.imu.count:6d} {per_imu}")
    print(f"whole corpus: read {total_read:.2f} s CPU, replay (read + onboard core) "
          f"{total_replay:.2f} s CPU (target well under 40 s)")  # fmt: skip


if __name__ == "__main__":
    main()
