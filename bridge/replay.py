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

import struct
import time
from pathlib import Path

from bridge.dialect import load as load_dialect
from bridge.onboard import OnboardCore, OnboardOptions, Timeline, describe
from bridge.tlog import TlogWriter
from crp_onboard.params import PipelineParams, load_params


class TlogError(ValueError):
    """A tlog that is truncated or corrupt; says where."""


def read_tlog(path: str | Path, dialect):
    """(time stamp µs, parsed message) for every record of a tlog, in order.

    Every record before a damaged one is yielded; then :class:`TlogError` names the file and
    the byte offset of the damage (a truncated last record, as a process killed mid-write
    leaves, included), so that nothing readable is lost and nothing damaged passes silently.
    """
    data = Path(path).read_bytes()
    parser = dialect.MAVLink(None)
    parser.robust_parsing = True
    i = 0
    while i < len(data):
        start = i
        if i + 8 > len(data):
            raise TlogError(f"{path}: byte {start}: truncated record (time stamp cut off)")
        (usec,) = struct.unpack(">Q", data[i : i + 8])
        i += 8
        # A record is one frame: MAVLink 2 (0xFD) or 1 (0xFE) header gives its length.
        magic = data[i] if i < len(data) else None
        if magic == 0xFD and i + 3 <= len(data):
            n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        elif magic == 0xFE and i + 2 <= len(data):
            n = 8 + data[i + 1]
        elif magic is None:
            raise TlogError(f"{path}: byte {start}: truncated record (no frame after its time)")
        else:
            raise TlogError(
                f"{path}: byte {i}: not a MAVLink frame (0x{magic:02x}); corrupt, or not a tlog"
            )
        if i + n > len(data):
            raise TlogError(f"{path}: byte {start}: truncated record ({len(data) - i} of {n} "
                            "frame bytes)")  # fmt: skip
        frame = data[i : i + n]
        i += n
        parsed = parser.parse_buffer(frame) or []
        msgs = [m for m in parsed if m.get_type() != "BAD_DATA"]
        bad = [str(getattr(m, "reason", "")) for m in parsed if m.get_type() == "BAD_DATA"]
        if not msgs and not all("unknown" in r.lower() for r in bad):
            # (a message of another dialect is skipped: other tools' tlogs hold them)
            raise TlogError(f"{path}: byte {start}: a record whose frame does not parse "
                            f"({'; '.join(bad) or 'nothing decoded'})")  # fmt: skip
        for msg in msgs:
            yield usec, msg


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
