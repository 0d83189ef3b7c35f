"""``crp replay``: feed a logged flight through the onboard process, offline.

Reads every message of a tlog, keeps the ones the autopilot sent (not the companion's own, so a
tlog recorded by ``crp onboard`` or by the SITL replays as well as a ground station's), passes
them to :class:`bridge.onboard.OnboardCore` in log order, and writes its outputs to a new tlog,
each stamped with the time stamp of the input record that caused it. Nothing depends on the wall
clock: the same input log gives the same output frames, byte for byte. ``--realtime`` paces the
input at the log's own time stamps (for watching a ground station), otherwise it runs as fast
as it can.
"""

from __future__ import annotations

import time
from pathlib import Path

from bridge.dialect import load as load_dialect
from bridge.onboard import OnboardCore, OnboardOptions, Timeline, describe
from bridge.tlog import TlogWriter, read_tlog
from crp_onboard.params import PipelineParams, load_params


def replay(path_in: str | Path, path_out: str | Path | None, params: PipelineParams,
           options: OnboardOptions | None = None, realtime: bool = False) -> Timeline:  # fmt: skip
    """Replay ``path_in`` through a fresh onboard core; outputs to ``path_out`` if given."""
    options = options or OnboardOptions(quiet=True)
    dialect = load_dialect()
    core = OnboardCore(params, options, dialect)
    writer = TlogWriter(path_out) if path_out else None
    own = (options.system_id, options.component_id)
    start_wall = start_log = None
    try:
        for usec, msg in read_tlog(path_in, dialect):
            if (msg.get_srcSystem(), msg.get_srcComponent()) == own:
                continue  # the recording companion's own output
            if realtime:
                if start_wall is None:
                    start_wall, start_log = time.monotonic(), usec
                delay = (usec - start_log) * 1e-6 - (time.monotonic() - start_wall)
                if delay > 0:
                    time.sleep(delay)
            for reply in core.handle(msg):
                buf = reply.pack(core.mav)
                if writer:
                    writer.write(usec, buf)
    finally:
        if writer:
            writer.close()
    return core.timeline


def run(args) -> int:
    params = load_params(args.params)
    if args.no_characterization:
        params.characterization.enabled = False
    if not Path(args.tlog).is_file():
        raise ValueError(f"{args.tlog}: no such tlog")
    out = args.out or str(Path(args.tlog).with_suffix("")) + "-replay.tlog"
    t0 = time.perf_counter()
    timeline = replay(args.tlog, out, params, OnboardOptions(quiet=True), args.realtime)
    wall = time.perf_counter() - t0
    print(f"crp replay: {timeline.samples} samples in {wall:.2f} s -> {out}")
    text = describe(timeline)
    print(text if text else "  no collision detected")
    return 0
