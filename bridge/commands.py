"""The links package's ``crp`` subcommands: ``onboard`` (the companion process) and ``replay``.

Only argument definitions live here (see :mod:`bridge.cli`); the implementations are imported
when their subcommand runs.
"""

from __future__ import annotations

from bridge.cli import (
    add_signing,
    command,
    in_file,
    mavlink_id,
    mavlink_url,
    number,
    out_file,
    out_file_or_dir,
)


def _add_onboard(sub) -> None:
    p = command(
        sub,
        "onboard",
        "bridge.onboard:run",
        help="run the Collision Recovery Pipeline as a companion process over MAVLink",
        description="The companion-computer process: reads HIGHRES_IMU and ATTITUDE(_QUATERNION) "
        "at 200 Hz, runs the pipeline on every sample, publishes CRP_STATUS, STATUSTEXT events, "
        "SET_ATTITUDE_TARGET and the mode switches (PX4 Offboard, ArduCopter GUIDED_NOGPS; "
        "monitor only for any other autopilot). Detection is armed only while the autopilot "
        "reports armed and in the air, on 150 Hz+ streams.",
    )
    p.add_argument(
        "--connect",
        default="udpin:127.0.0.1:14030",
        metavar="URL",
        type=mavlink_url,
        help="MAVLink connection string: udpin:127.0.0.1:14030 (crp sitl's and PX4 SITL's "
        "onboard link; MAVSDK has 14540, a ground station 14550), /dev/ttySAC0:921600 "
        "(serial to a Pixhawk), tcp:HOST:PORT ... [udpin:127.0.0.1:14030]",
    )
    p.add_argument("--params", type=in_file,
                   help="pipeline parameter file [params/pipeline.toml]")  # fmt: skip
    p.add_argument("--tlog", type=out_file_or_dir,
                   help="flight recorder: a tlog file, or a folder for a dated one")  # fmt: skip
    p.add_argument(
        "--no-characterization",
        action="store_true",
        help="the thesis's pipeline without characterization: upright at once",
    )
    p.add_argument("--lever-arm", action="store_true", help="wall normal by (5.4) instead of (5.1)")
    p.add_argument("--no-named-value-float", action="store_true",
                   help="do not mirror the status as NAMED_VALUE_FLOAT")  # fmt: skip
    add_signing(p, default_link=1)
    p.add_argument("--system-id", type=mavlink_id, default=1, metavar="1-255",
                   help="the vehicle's system id [1]")  # fmt: skip
    p.add_argument("--component-id", type=mavlink_id, default=191,
                   metavar="1-255", help="this component's id [191]")  # fmt: skip
    p.add_argument("--target-system", type=mavlink_id, metavar="1-255",
                   help="the autopilot's system id; everything from any other system is "
                   "dropped and counted [--system-id]")  # fmt: skip
    p.add_argument("--target-component", type=mavlink_id, metavar="1-255",
                   help="the autopilot's component id; a HEARTBEAT from any other component "
                   "is ignored [1, MAV_COMP_ID_AUTOPILOT1]")  # fmt: skip
    p.add_argument("--duration", type=number(0.0, 1e7, "s", low_open=True),
                   help="stop after this many seconds of wall time")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no console messages")


def _add_replay(sub) -> None:
    p = command(
        sub,
        "replay",
        "bridge.replay:run",
        help="feed a logged flight (PX4 .ulg, ArduPilot .bin, .tlog) through the onboard process",
        description="Replay a flight log (PX4 ULog, ArduPilot DataFlash or MAVLink tlog, told "
        'apart by content; ULog needs pip install "crp[logs]") through the same onboard '
        "process, write its outputs to a new tlog (the same log gives the same output frames, "
        "byte for byte) and print a summary: rates, samples used and dropped, detections.",
    )
    p.add_argument("log", type=in_file,
                   help="input log: .ulg, .bin or .tlog (PX4, ArduPilot, QGC, crp)")  # fmt: skip
    p.add_argument("--out", type=out_file, help="output tlog [<input>-replay.tlog]")
    p.add_argument("--params", type=in_file,
                   help="pipeline parameter file [params/pipeline.toml]")  # fmt: skip
    p.add_argument("--no-characterization", action="store_true")
    p.add_argument("--realtime", action="store_true", help="pace the input at the log's times")
    p.add_argument("--min-rate", type=number(1.0, 1000.0, "Hz"), metavar="HZ",
                   help="slowest IMU/attitude rate detection accepts [pipeline's]")  # fmt: skip
    p.add_argument("--no-reconstruct", action="store_true",
                   help="pair each IMU sample with the attitude as logged, not with the logged "
                   "attitude carried to its stamp by the gyro (docs/logs.md)")  # fmt: skip
    p.add_argument("--json", type=out_file, metavar="PATH",
                   help="also write the summary as JSON to PATH")  # fmt: skip


def register(sub) -> None:
    """The ``crp.commands`` entry point of the links package."""
    _add_onboard(sub)
    _add_replay(sub)
