"""Per-sample cost of the onboard process path (not a test: it prints its figures).

A flight is recorded first: the §4.2.2 experiment preset (hover, 2 m/s into the wall, recovery)
flown by the SITL with the onboard core in-process, to a tlog. Then the autopilot's frames of that
log are grouped by IMU sample (the HIGHRES_IMU and the attitude frames that complete it, plus
whatever else arrived with them), and for each sample the whole process path is timed as
``crp onboard`` runs it: parse the frames, run the pipeline nodes (``OnboardCore.handle``), and
pack every reply (CRP_STATUS, NAMED_VALUE_FLOAT, setpoints, STATUSTEXT, commands). No I/O is
timed. Target: p99 under 150 µs per sample, so that an ODROID-class board (several times slower
than this machine) stays far inside the 5 ms sample period. Beside the wall time of the path,
its thread CPU time (``time.thread_time_ns``: the same path without the time the process was
descheduled) and the load average are printed, and the figures again over the samples during
which the thread kept the core (``getrusage``: no context switch). On a shared, loaded machine
the scheduler hands the core to another process every few milliseconds, and the sample under
way then pays for it, in CPU time too (the caches are cold after the switch): that, not the
code, is most of a loaded machine's p99 (a companion computer runs this process alone). The
fuzzy evaluation alone is reported too, and how often the machine itself takes the core away
for a moment (:func:`machine_interruptions`: on a VM, timer ticks and the hypervisor's exits,
hundreds a second of 10–100 µs each, which hit a sample in proportion to its length).

The link budget of the same flight follows: bytes per second each way (MAVLink 2 frames as
sent), the 200 Hz inputs the pipeline reads, everything the SITL streams, and what the companion
sends (on average, and in the busiest second: the recovery), against a 921600-baud TELEM2 port
(8N1: 92 160 B/s) and PX4's MAV_1_RATE = 0 default (half the port's theoretical maximum).

Usage: python benchmarks/bench_onboard.py [--repeat 3] [--link udp|serial]
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from bridge.companion import OnboardCore, OnboardOptions
from bridge.dialect import load as load_dialect
from bridge.framing import FrameStream, encode, read_frames
from bridge.onboard import settle_heap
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


def serial_reads(groups: list[bytes], seed: int = 0) -> list[list[bytes]]:
    """Each sample's bytes as a serial port's reads deliver them: cut at random points into
    reads of 16 to 128 bytes (a read ends anywhere in a frame)."""
    rng = np.random.default_rng(seed)
    out = []
    for data in groups:
        cuts, i = [], 0
        while i < len(data):
            n = int(rng.integers(16, 129))
            cuts.append(data[i : i + n])
            i += n
        out.append(cuts)
    return out


def time_path(groups: list, dialect, replies: list | None = None, link: str = "udp"):
    """Wall and thread-CPU µs per sample; ``replies`` collects (sample, bytes sent) if given.
    ``link`` "udp": each sample one datagram; "serial": its reads (:func:`serial_reads`)."""
    core = OnboardCore(load_params(), OnboardOptions(quiet=True), dialect)
    settle_heap()  # as crp onboard does before its loop
    parser = dialect.MAVLink(None)
    parser.robust_parsing = True
    stream = FrameStream(parser, dialect)
    wall, cpu = np.empty(len(groups)), np.empty(len(groups))
    switched = np.zeros(len(groups), dtype=bool)
    for i, frames in enumerate(groups):
        switches = _context_switches()
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        sent = 0
        # as crp onboard's link reads a datagram or a serial port (bridge.links.Link.receive)
        if link == "udp":
            msgs = read_frames(parser, dialect, frames, core.wanted_ids)
        else:
            msgs = [m for chunk in frames for m in stream.read(chunk, core.wanted_ids)]
        for msg in msgs:
            for reply in core.handle(msg):
                sent += len(encode(reply, core.mav))
        wall[i], cpu[i] = time.perf_counter_ns() - t0, time.thread_time_ns() - c0
        switched[i] = _context_switches() != switches
        if replies is not None:
            replies.append(sent)
    return wall * 1e-3, cpu * 1e-3, switched  # µs, µs, whether the thread lost the core


def _full_gc_pass_ms(dialect) -> tuple[float, float]:
    """A full cyclic-GC pass (ms) with the onboard core built, before and after
    :func:`bridge.onboard.settle_heap`."""
    core = OnboardCore(load_params(), OnboardOptions(quiet=True), dialect)
    out = []
    for freeze in (False, True):
        if freeze:
            settle_heap()
        t0 = time.perf_counter()
        gc.collect()
        out.append((time.perf_counter() - t0) * 1e3)
    del core
    return out[0], out[1]


def machine_interruptions(
    seconds: float = 1.0, threshold_ns: int = 5000
) -> tuple[float, float, float]:
    """How often the machine takes this thread's core away for a moment, and for how long:
    a loop that only reads the clock for ``seconds`` counts the steps longer than
    ``threshold_ns`` (timer ticks, the hypervisor's exits and steal). A sample path of T µs is
    hit with probability about rate × T: the tail the code itself cannot remove. Returns
    (per second, median µs, p90 µs)."""
    clock = time.perf_counter_ns
    gaps = []
    last = start = clock()
    end = start + int(seconds * 1e9)
    while last < end:
        now = clock()
        if now - last > threshold_ns:
            gaps.append(now - last)
        last = now
    if not gaps:
        return 0.0, 0.0, 0.0
    g = np.array(gaps) * 1e-3
    return len(g) / seconds, float(np.median(g)), float(np.percentile(g, 90))


def _context_switches() -> int:
    """This thread's context switches so far (voluntary and involuntary; Linux)."""
    r = resource.getrusage(resource.RUSAGE_THREAD)
    return r.ru_nvcsw + r.ru_nivcsw


PORT_BPS = 921600 / 10  # B/s: 8N1, 10 bits a byte
MAV_1_RATE = PORT_BPS / 2  # PX4's MAV_1_RATE = 0: half the theoretical maximum


def link_budget(path: Path, dialect, replies: list[int]) -> None:
    """Bytes per second each way over the recorded flight (see module docstring)."""
    sent: dict[str, int] = {}
    seconds = 0.0
    first = last = None
    for _, msg in read_tlog(path, dialect):
        if msg.get_srcComponent() != 1:
            continue
        name = msg.get_type()
        sent[name] = sent.get(name, 0) + len(msg.get_msgbuf())
        if name == "HIGHRES_IMU":
            t = msg.time_usec * 1e-6
            first = t if first is None else first
            last = t
    seconds = last - first + 0.005
    inputs = sent["HIGHRES_IMU"] + sent["ATTITUDE_QUATERNION"]
    per_s = np.convolve(replies, np.ones(200), mode="valid")  # bytes in each 1 s window

    def row(label, bps):
        print(f"    {label:<52}{bps:>8.0f} B/s  {bps / PORT_BPS:5.1%} of the port, "
              f"{bps / MAV_1_RATE:5.1%} of MAV_1_RATE")  # fmt: skip

    print(f"link budget over the {seconds:.1f} s flight (MAVLink 2 frames, 200 Hz samples):")
    print("  autopilot -> companion")
    row("HIGHRES_IMU + ATTITUDE_QUATERNION (what is read)", inputs / seconds)
    row("+ ATTITUDE (streamed by the SITL, not needed)", (inputs + sent["ATTITUDE"]) / seconds)
    row("everything the SITL streams", sum(sent.values()) / seconds)
    print("  companion -> autopilot")
    row("mean (CRP_STATUS, mirrors, setpoints, heartbeat)", sum(replies) / seconds)
    row("busiest second (the recovery)", float(per_s.max()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="passes over the flight [3]")
    ap.add_argument("--link", choices=("udp", "serial"), default="udp",
                    help="how the frames arrive: a datagram per sample, or a serial port's "
                         "reads of 16-128 bytes [udp]")  # fmt: skip
    args = ap.parse_args()
    dialect = load_dialect()
    replies: list[int] = []
    full_pass_ms = _full_gc_pass_ms(dialect)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "flight.tlog"
        record_flight(path)
        groups = sample_groups(path, dialect)
        time_path(groups, dialect, replies)  # a warm-up pass, which also counts the replies
        if args.link == "serial":
            groups = serial_reads(groups)
        load = os.getloadavg()
        runs = [time_path(groups, dialect, link=args.link) for _ in range(args.repeat)]
        load_after = os.getloadavg()
        wall = np.concatenate([w for w, _, _ in runs])
        cpu = np.concatenate([c for _, c, _ in runs])
        switched = np.concatenate([s for _, _, s in runs])
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
              f"{platform.python_version()}; load average {load[0]:.1f} before, "
              f"{load_after[0]:.1f} after")  # fmt: skip
        print(
            f"onboard process path (parse + nodes + publish), {len(groups)} samples x "
            f"{args.repeat} passes of the §4.2.2 flight (hover, 2 m/s wall hit, recovery), "
            f"{args.link} link:"
        )
        kept = ~switched
        for label, t in (("wall", wall), ("thread CPU", cpu), ("wall, kept", wall[kept])):
            p50, p99, worst = np.percentile(t, 50), np.percentile(t, 99), t.max()
            print(f"  per sample, {label:<10}: p50 {p50:6.1f} µs, p99 {p99:6.1f} µs "
                  f"(target < 150), max {worst:7.1f} µs")  # fmt: skip
        print(f"  kept: the {kept.sum()} samples of {kept.size} during which the process kept the "
              f"core (no context switch: {switched.sum()} had one, the scheduler giving the "
              "core to another process, and the caches cold after it)")  # fmt: skip
        per_pass = []
        for w, _, s in runs:
            per_pass.append(f"{np.percentile(w, 99):.0f}/{np.percentile(w[~s], 99):.0f}")
        print(f"  p99 per pass, all/kept (µs): {', '.join(per_pass)}")
        rate, median, p90 = machine_interruptions()
        print(f"  the machine: a clock-reading loop lost the core {rate:.0f} times a second "
              f"(median {median:.0f} µs, p90 {p90:.0f} µs): a {np.percentile(wall, 50):.0f} µs "
              f"sample is hit {rate * np.percentile(wall, 50) * 1e-6:.1%} of the time")  # fmt: skip
        before, after = full_pass_ms
        print(f"  cyclic GC, a full pass in the process: {before:.1f} ms as started, "
              f"{after:.3f} ms with start-up frozen (bridge.onboard.settle_heap)")  # fmt: skip
        link_budget(path, dialect, replies)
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
