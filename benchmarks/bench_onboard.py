"""Per-sample cost of the onboard process path (not a test: it prints its figures).

A flight is recorded first: the §4.2.2 experiment preset (hover, 2 m/s into the wall, recovery)
flown by the SITL with the onboard core in-process, to a tlog. Then the autopilot's frames of that
log are grouped by IMU sample (the HIGHRES_IMU and the attitude frames that complete it, plus
whatever else arrived with them), and for each sample the whole process path is timed as
``crp onboard`` runs it: parse the frames, run the pipeline nodes (``OnboardCore.handle``), and
pack every reply (CRP_STATUS, NAMED_VALUE_FLOAT, setpoints, STATUSTEXT, commands). No I/O is
timed. Target: p99 under 200 µs per sample, so that an ODROID-class board (several times slower
than this machine) stays far inside the 5 ms sample period. The pipeline alone (``Pipeline.step``
on the same samples) and the fuzzy evaluation alone are reported beside it.

Usage: python benchmarks/bench_onboard.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from bridge.dialect import load as load_dialect
from bridge.framing import read_frames
from bridge.onboard import OnboardCore, OnboardOptions
from bridge.tlog import read_tlog
from crp_onboard.params import load_params
from sitl.studies.flight import fly


def record_flight(path: Path) -> None:
    fly("experiment", 5.0, companion="inprocess", tlog=str(path))


def sample_groups(path: Path, dialect) -> list[bytes]:
    """The autopilot's frames, one bytes object per HIGHRES_IMU sample (in log order)."""
    groups: list[bytearray] = []
    for _, msg in read_tlog(path, dialect):
        if msg.get_srcComponent() != 1:
            continue  # the companion's own frames
        if msg.get_type() == "HIGHRES_IMU" or not groups:
            groups.append(bytearray())
        groups[-1] += msg.get_msgbuf()
    return [bytes(g) for g in groups]


def time_path(groups: list[bytes], dialect) -> np.ndarray:
    core = OnboardCore(load_params(), OnboardOptions(quiet=True), dialect)
    parser = dialect.MAVLink(None)
    parser.robust_parsing = True
    out = np.empty(len(groups))
    for i, frames in enumerate(groups):
        t0 = time.perf_counter_ns()
        # as crp onboard's UDP link reads a datagram (bridge.links.Link.receive)
        for msg in read_frames(parser, dialect, frames, core.wanted_ids):
            for reply in core.handle(msg):
                reply.pack(core.mav)
        out[i] = time.perf_counter_ns() - t0
    return out * 1e-3  # µs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="passes over the flight [3]")
    args = ap.parse_args()
    dialect = load_dialect()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "flight.tlog"
        record_flight(path)
        groups = sample_groups(path, dialect)
    times = np.concatenate([time_path(groups, dialect) for _ in range(args.repeat)])
    p50, p99, worst = np.percentile(times, 50), np.percentile(times, 99), times.max()
    print(f"machine: {platform.machine()}, Python {platform.python_version()}")
    print(
        f"onboard process path (parse + nodes + publish), {len(groups)} samples x "
        f"{args.repeat} passes of the §4.2.2 flight (hover, 2 m/s wall hit, recovery):"
    )
    print(f"  per sample: p50 {p50:6.1f} µs, p99 {p99:6.1f} µs (target < 200), max {worst:7.1f} µs")
    from crp_onboard.fuzzy import from_dict

    fuzzy = from_dict(load_params().fuzzy)
    x = (12.0, 4.5, 150.0, 2.0)
    for _ in range(1000):
        fuzzy.evaluate(x)
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        fuzzy.evaluate(x)
    print(f"  fuzzy evaluation alone: {(time.perf_counter() - t0) / n * 1e6:.1f} µs mean "
          f"(target < 30; benchmarks/bench_fuzzy.py for its distribution)")  # fmt: skip


if __name__ == "__main__":
    main()
