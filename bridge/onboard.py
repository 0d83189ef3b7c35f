"""``crp onboard``: the companion-computer process, :class:`bridge.companion.OnboardCore` on a
live MAVLink link (UDP, serial), with its tlog, console and watchdog.

What the process reads and sends, and whom it serves, is in ``bridge.companion``.
"""

from __future__ import annotations

import gc
import math
import select
import sys
import time
from collections import Counter
from pathlib import Path

from bridge.companion import OnboardCore, OnboardOptions, Timeline
from bridge.framing import encode
from bridge.links import open_link
from bridge.signing import signing_from_args
from bridge.tlog import TlogWriter
from crp_onboard.params import PipelineParams, load_params


def describe(timeline: Timeline) -> str:
    """The console timeline: events relative to detection, CRI and response time."""
    lines = []
    t0 = timeline.detect_usec
    for t, text in timeline.events:
        rel = f"t_D{(t - t0) / 1000:+7.1f} ms" if t0 is not None else f"{t / 1e6:9.3f} s"
        lines.append(f"  {rel}  {text}")
    if t0 is not None and timeline.first_recovery_setpoint_usec is not None:
        dt = (timeline.first_recovery_setpoint_usec - t0) / 1000
        lines.append(f"  first recovery setpoint {dt:.1f} ms after detection")
    return "\n".join(lines)


def settle_heap() -> None:
    """Take what start-up built (modules, the dialect, the pipeline: ~40 000 objects that live as
    long as the process) out of the cyclic garbage collector's passes. A full pass over them
    takes ~14 ms, three 200 Hz samples, and Python starts one on its own now and then; frozen,
    a pass sees only the loop's young objects and takes microseconds
    (``benchmarks/bench_onboard.py`` prints both). The loop's own garbage is freed by reference
    counting as before."""
    gc.collect()
    gc.freeze()


def run_live(url: str, params: PipelineParams, options: OnboardOptions,
             tlog: str | None = None, duration: float | None = None) -> Timeline:  # fmt: skip
    """Serve the pipeline on ``url`` until interrupted (or ``duration`` s of wall time)."""
    core = OnboardCore(params, options)
    link = open_link(url, core.dialect, options.system_id, options.component_id, options.quiet)
    link.wanted = core.wanted_ids  # decode only what the core reads (bridge.framing)
    if options.signing is not None:
        from bridge.signing import apply

        apply(link.parser, options.signing, sign_outgoing=False)  # nothing unsigned gets in
    if not options.quiet:
        signed = ", MAVLink 2 signing on" if options.signing is not None else ""
        print(f"crp onboard: listening on {url}{signed}", file=sys.stderr, flush=True)
    writer = TlogWriter(_tlog_path(tlog)) if tlog else None
    settle_heap()
    dropped: Counter = Counter()
    end = math.inf if duration is None else time.monotonic() + duration
    printed = 0
    last_sample = time.monotonic()
    samples_seen = 0
    warned = False
    stale_after = params.reorientation.stale_after
    try:
        while time.monotonic() < end:
            fd = link.fileno()
            if fd is not None:
                select.select([fd], [], [], 0.05)
            for msg in link.receive(dropped):
                now_us = int(time.time() * 1e6)
                if writer:
                    writer.write(now_us, msg.get_msgbuf())
                replies = core.handle(msg)
                if (
                    link.peer is None
                    and core.vehicle.known
                    and core.vehicle.is_autopilot(msg.get_srcSystem(), msg.get_srcComponent())
                ):
                    link.pin(link.sender)  # from now on, answer the autopilot's address only
                for reply in replies:
                    buf = encode(reply, core.mav)
                    link.write(buf)
                    if writer:
                        writer.write(now_us, buf)
            # The watchdog of the live link: samples that stop mid-recovery are said at once
            # (the core aborts when they resume, from their time stamps).
            now = time.monotonic()
            if core.timeline.samples != samples_seen:
                samples_seen, last_sample, warned = core.timeline.samples, now, False
            elif core.recovering and not warned and now - last_sample > stale_after:
                warned = True
                text = f"CRP: IMU stopped {1e3 * (now - last_sample):.0f} ms, not commanding"
                for m in core.texts.messages(2, text):
                    buf = encode(m, core.mav)
                    link.write(buf)
                    if writer:
                        writer.write(int(time.time() * 1e6), buf)
                core.timeline.events.append((core.pipeline.status.time_usec, text))
            if not options.quiet and len(core.timeline.events) > printed:
                for t, text in core.timeline.events[printed:]:
                    print(f"[onboard {t / 1e6:9.3f} s] {text}", file=sys.stderr)
                printed = len(core.timeline.events)
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
        if writer:
            writer.close()
    core.timeline.counts.update(dropped)
    if not options.quiet:
        st = core.stream
        print(f"crp onboard: HIGHRES_IMU {st.imu_received} at {st.imu_rate_hz:.0f} Hz, attitude "
              f"{st.attitude_received} at {st.attitude_rate_hz:.0f} Hz; {st.samples_used} samples "
              "used", file=sys.stderr)  # fmt: skip
        drops = {**dict(st.dropped), **dict(core.timeline.counts)}
        if drops:
            print(f"crp onboard: dropped or repeated input, and requests: {drops}",
                  file=sys.stderr)  # fmt: skip
    return core.timeline


def _tlog_path(tlog: str) -> Path:
    """A directory (or a path ending in /) gets a file named by the start time."""
    p = Path(tlog)
    if tlog.endswith("/") or p.is_dir():
        p.mkdir(parents=True, exist_ok=True)
        return p / time.strftime("crp-onboard-%Y%m%d-%H%M%S.tlog")
    return p


def spawn(url: str, *args: str, timeout: float = 60.0):
    """Start ``crp onboard --connect url ARGS`` (the one next to this interpreter) as a separate
    process and return it once it listens; its stderr stays a pipe."""
    import subprocess

    crp = Path(sys.executable).with_name("crp")
    cmd = [str(crp), "onboard", "--connect", url, *args]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    lines: list[str] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            raise RuntimeError(f"crp onboard exited: {''.join(lines)}")
        lines.append(line)
        if "listening on" in line:
            return proc
    proc.kill()
    raise RuntimeError(f"crp onboard did not start: {''.join(lines)}")


def _stop_on_sigterm() -> None:
    """SIGTERM (systemd's stop, ``kill``) ends the process as Ctrl-C does: tlog closed."""
    import signal

    def stop(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)


def run(args) -> int:
    """``crp onboard`` from parsed arguments."""
    _stop_on_sigterm()
    params = load_params(args.params)
    if args.no_characterization:
        params.characterization.enabled = False
    if args.lever_arm:
        params.identification.lever_arm = True
    options = OnboardOptions(
        system_id=args.system_id,
        component_id=args.component_id,
        named_value_float=not args.no_named_value_float,
        quiet=args.quiet,
        signing=signing_from_args(args.signing_key, args.signing_link_id),
        target_system=args.target_system,
        target_component=args.target_component,
    )
    if not args.quiet:
        print(f"crp onboard: pipeline {params.source}; MAVLink on {args.connect} as "
              f"{options.system_id}:{options.component_id}", file=sys.stderr)  # fmt: skip
    timeline = run_live(args.connect, params, options, args.tlog, args.duration)
    if not args.quiet:
        print(f"crp onboard: {timeline.samples} samples; {describe(timeline) or 'no collision'}",
              file=sys.stderr)  # fmt: skip
    return 0
