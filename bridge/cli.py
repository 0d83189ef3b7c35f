"""The ``crp`` command: one entry point, one subcommand per job.

Subcommands import their implementation lazily, so that ``crp`` starts on a companion computer
that has only the onboard dependencies (numpy, pymavlink) installed.
"""

from __future__ import annotations

import argparse
import sys


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.replace(",", " ").split())
    except ValueError:
        msg = f"expected numbers separated by commas, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None


def _add_simulate(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run one collision and plot its time series",
        description="Simulate one collision of a quadrotor with a wall (thesis Chapter 3) and "
        "write its time-series plot (and optionally a GIF); prints the response summary.",
    )
    p.add_argument(
        "--preset",
        help="scenario preset from params/scenarios or a TOML file "
        "(fig3-4, fig3-5, fig3-6, fig3-7, navi-direct); flags below override it",
    )
    p.add_argument("--vehicle", help="vehicle preset (navi, spiri) or TOML file [navi]")
    p.add_argument("--zeta", type=float, help="inclination ζ, degrees (+ into the wall)")
    p.add_argument("--speed", type=float, help="incoming speed Ẋ_C, m/s")
    p.add_argument("--psi", type=float, help="heading relative to the wall normal, degrees")
    p.add_argument("--friction", type=float, help="Coulomb coefficient μ_C (0: no friction)")
    p.add_argument("--duration", type=float, help="simulated time, s")
    p.add_argument(
        "--after-contact",
        choices=("attitude", "position"),
        help="controller after first contact: keep the attitude hold (Chapter 3) "
        "or switch to Mellinger-Kumar position control into the wall (§4.2.3)",
    )
    p.add_argument(
        "--rotor-shutoff",
        type=float,
        metavar="TAU",
        help="rotors decay to zero after first contact with this time constant, s "
        "(Spiri's ESC power-off, §4.1.4)",
    )
    p.add_argument("--record-dt", type=float, default=0.001, help="recording step, s [0.001]")
    p.add_argument("--out", default="out", help="output folder [out]")
    p.add_argument("--animate", action="store_true", help="also write a GIF animation")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def _add_batch_options(p) -> None:
    """Options shared by the commands that run many trials."""
    p.add_argument("--vehicle", default="navi", help="vehicle preset or TOML file [navi]")
    p.add_argument("--jobs", type=int, help="worker processes [all cores]")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_sweep(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="the Chapter 3 study over ζ, speed, heading and friction",
        description="Run the grid of collisions of thesis Chapter 3 in parallel and write "
        "sweep.csv, plots like Figures 3-1 to 3-3, and with --json sweep.json.",
    )
    _add_batch_options(p)
    p.add_argument("--psi", type=_floats, default=(0.0, 45.0), help="headings, deg [0,45]")
    p.add_argument("--speeds", type=_floats, help="speeds, m/s [0.5,1,1.5,1.75,2,2.25,2.5]")
    p.add_argument("--zeta-min", type=float, default=-30.0, help="ζ grid start, deg [-30]")
    p.add_argument("--zeta-max", type=float, default=30.0, help="ζ grid end, deg [30]")
    p.add_argument("--zeta-step", type=float, default=2.5, help="ζ grid step, deg [2.5]")
    p.add_argument(
        "--friction",
        choices=("both", "on", "off"),
        default="both",
        help="with the vehicle's μ_C, without (μ_C = 0), or both [both]",
    )
    p.add_argument("--duration", type=float, default=1.5, help="simulated time per trial, s")
    p.add_argument("--out", default="out/sweep", help="output folder [out/sweep]")
    p.add_argument("--json", action="store_true", help="also write sweep.json")
    p.add_argument("--no-plots", action="store_true", help="do not write the PNGs")


def _add_chapter3(sub) -> None:
    p = sub.add_parser(
        "chapter3",
        help="compare our model with thesis Chapter 3 (prints a Markdown table)",
        description="Run the Chapter 3 sweep, the four §3.5 examples and the §3.2 geometry "
        "check, and print the thesis's figures beside ours as a Markdown table.",
    )
    _add_batch_options(p)


def _add_sitl(sub) -> None:
    p = sub.add_parser(
        "sitl",
        help="serve the simulator as a PX4-like autopilot over MAVLink",
        description="Start the MAVLink SITL: a PX4-like quadrotor (system 1, component 1) "
        "streaming HIGHRES_IMU and ATTITUDE at 200 Hz, flown by any MAVLink client. "
        "Endpoints are pymavlink/MAVProxy connection strings; all default to loopback.",
    )
    p.add_argument(
        "--scenario",
        default="ground",
        help="params/sitl preset (ground, experiment), a Chapter 3 preset "
        "(fig3-4 ...) or a TOML file [ground]",
    )
    p.add_argument("--vehicle", help="vehicle preset or TOML file [the scenario's]")
    p.add_argument(
        "--wall-distance",
        type=float,
        metavar="M",
        help="put the wall (the thesis's YZ plane, facing the vehicle) at X = M metres "
        "north of home [the scenario's, 1.5]",
    )
    p.add_argument(
        "--out",
        dest="endpoints",
        action="append",
        metavar="URL",
        help="MAVLink endpoint, repeatable [udpout:127.0.0.1:14540 "
        "(MAVSDK/offboard) and udpout:127.0.0.1:14550 (ground station)]",
    )
    clock = p.add_mutually_exclusive_group()
    clock.add_argument(
        "--realtime",
        dest="clock",
        action="store_const",
        const="realtime",
        help="pace the simulation to the wall clock (default)",
    )
    clock.add_argument(
        "--lockstep",
        dest="clock",
        action="store_const",
        const="lockstep",
        help="advance each 200 Hz sample only when the companion's CRP_STATUS "
        "for it has arrived (or after --lockstep-timeout)",
    )
    p.add_argument("--lockstep-timeout", type=float, default=1.0, help="s of wall time [1.0]")
    p.add_argument("--seed", type=int, default=0, help="noise seed [0]")
    p.add_argument("--no-noise", action="store_true", help="perfect sensing")
    p.add_argument("--tlog", help="record every message sent and received to this tlog")
    _add_signing(p, default_link=0)
    p.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    p.add_argument("--quiet", action="store_true", help="no console messages")


def _add_signing(p, default_link: int) -> None:
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing: a key file readable only by its owner (64 hex "
                   "digits, or a passphrase as MAVProxy takes it); then nothing unsigned is "
                   "accepted")  # fmt: skip
    p.add_argument("--signing-link-id", type=int, default=default_link,
                   help=f"this end's signing link id [{default_link}]")  # fmt: skip


def _add_onboard(sub) -> None:
    p = sub.add_parser(
        "onboard",
        help="run the Collision Recovery Pipeline as a companion process over MAVLink",
        description="The companion-computer process: reads HIGHRES_IMU and ATTITUDE(_QUATERNION) "
        "at 200 Hz, runs the pipeline on every sample, publishes CRP_STATUS, STATUSTEXT events, "
        "SET_ATTITUDE_TARGET and the offboard mode switches.",
    )
    p.add_argument(
        "--connect",
        required=True,
        metavar="URL",
        help="MAVLink connection string: udpin:127.0.0.1:14540 (SITL), /dev/ttySAC0:921600 "
        "(serial to a Pixhawk), tcp:HOST:PORT ...",
    )
    p.add_argument("--params", help="pipeline parameter file [params/pipeline.toml]")
    p.add_argument("--tlog", help="flight recorder: a tlog file, or a directory for a dated one")
    p.add_argument(
        "--no-characterization",
        action="store_true",
        help="the thesis's pipeline without characterization: upright at once",
    )
    p.add_argument("--lever-arm", action="store_true", help="wall normal by (5.4) instead of (5.1)")
    p.add_argument("--no-named-value-float", action="store_true",
                   help="do not mirror the status as NAMED_VALUE_FLOAT")  # fmt: skip
    _add_signing(p, default_link=1)
    p.add_argument("--system-id", type=int, default=1, help="the vehicle's system id [1]")
    p.add_argument("--component-id", type=int, default=191, help="this component's id [191]")
    p.add_argument("--duration", type=float, help="stop after this many seconds of wall time")
    p.add_argument("--quiet", action="store_true", help="no console messages")


def _add_replay(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="feed a logged flight (PX4 .ulg, ArduPilot .bin, .tlog) through the onboard process",
        description="Replay a flight log (PX4 ULog, ArduPilot DataFlash or MAVLink tlog, told "
        'apart by content; ULog needs pip install "crp[logs]") through the same onboard '
        "process, write its outputs to a new tlog (the same log gives the same output frames, "
        "byte for byte) and print a summary: rates, samples used and dropped, detections.",
    )
    p.add_argument("log", help="input log: .ulg, .bin or .tlog (crp sitl, crp onboard, QGC, ...)")
    p.add_argument("--out", help="output tlog [<input>-replay.tlog]")
    p.add_argument("--params", help="pipeline parameter file [params/pipeline.toml]")
    p.add_argument("--no-characterization", action="store_true")
    p.add_argument("--realtime", action="store_true", help="pace the input at the log's times")
    p.add_argument("--min-rate", type=float, metavar="HZ",
                   help="slowest IMU/attitude rate detection accepts [pipeline's]")  # fmt: skip


def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="the whole stack: the SITL and crp onboard over UDP, a wall hit and its recovery",
        description="Serve the SITL in lockstep and run `crp onboard` as a second process "
        "against it over UDP; print the collision timeline, and write a plot and both tlogs.",
    )
    p.add_argument(
        "--scenario",
        default="experiment",
        help="params/sitl or Chapter 3 preset, or a file [experiment: §4.2.2]",
    )
    p.add_argument("--duration", type=float, default=5.0, help="simulated seconds [5]")
    p.add_argument("--seed", type=int, default=0, help="IMU noise seed [0]")
    p.add_argument("--out", default="out/demo", help="output folder [out/demo]")


def _add_montecarlo(sub) -> None:
    p = sub.add_parser(
        "montecarlo",
        help="the Monte Carlo campaigns of thesis §5.5 and §5.6 (Table 5-2)",
        description="Phase verification (no recovery: detection, wall normal, fuzzy inputs, CRI) "
        "and full-pipeline recovery (with and without characterization) over Table 5-2's initial "
        "conditions; per-trial CSV, JSON summary, plots and an HTML report.",
    )
    p.add_argument("--campaign", choices=("phase", "full", "all"), default="all")
    p.add_argument("--trials", type=int, default=1000, help="trials per campaign [1000]")
    p.add_argument("--seed", type=int, default=1, help="seed of the draws and the IMU noise [1]")
    p.add_argument("--vehicle", default="navi", help="vehicle preset or TOML file [navi]")
    p.add_argument("--noise", action="store_true", help="our IMU noise (the thesis: perfect)")
    p.add_argument("--jobs", type=int, help="local worker processes [all cores]")
    p.add_argument("--scheduler", metavar="URL",
                   help="run on a Dask cluster instead, e.g. tcp://HOST:8786")  # fmt: skip
    p.add_argument("--out", default="out/montecarlo", help="output folder [out/montecarlo]")
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_gap(sub) -> None:
    p = sub.add_parser(
        "gap",
        help="sim-to-real gap diagnosis: where simulation and flights disagree, and why",
        description="Diagnose the gap between the simulation and logged flights. With LOGDIR (a "
        "folder of tlogs and manifest.toml): re-simulate every trial closed-loop, show where "
        "the logs and the simulation disagree, rank the library's candidate effects by their "
        "leave-one-out held-out shrink of the gap, and write OUT/report.json and "
        "OUT/report.html. 'crp gap effects' lists the library. Without LOGDIR: the "
        "features-only diagnosis of the thesis's experiments (--vehicle) or of a CSV of "
        "per-trial conditions and features (--features).",
    )
    p.add_argument("logdir", nargs="?", metavar="LOGDIR|effects",
                   help="folder with manifest.toml and the trial tlogs, or 'effects'")  # fmt: skip
    p.add_argument("--out", default="out/gap", help="output folder [out/gap]")
    p.add_argument("--jobs", type=int, help="worker processes [all cores]")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the noise replicas (recorded in the report) [0]")  # fmt: skip
    p.add_argument("--replicas", type=int, default=6,
                   help="sensor-noise re-simulations per trial for the noise band [6]")  # fmt: skip
    p.add_argument("--effects", metavar="A,B", help="only these library effects [all]")
    p.add_argument("--effects-module", action="append", default=[], metavar="MODULE|FILE.py",
                   help="import a module that registers more candidate effects (repeatable; "
                   "docs/gap-effects.md)")  # fmt: skip
    p.add_argument("--no-forward", action="store_true", help="rank single effects only")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--vehicle",
        choices=("navi", "spiri"),
        default="navi",
        help="features-only: navi: Appendix A's δ_init and first-contact duration; spiri: "
        "Table 4-2's response categories [navi]",
    )
    p.add_argument("--features", metavar="CSV",
                   help="features-only: per-trial initial conditions and observed features, in "
                   "the columns of params/experiments/navi_appendix_a.csv")  # fmt: skip
    p.add_argument("--json", metavar="PATH", help="features-only: also write the report as JSON")


def _add_reconstruct(sub) -> None:
    # Defined here, not in sitl.studies.reconstruct: building the parser must not import the
    # simulator (the onboard computer has the `crp` command but not the simulator's dependencies).
    p = sub.add_parser(
        "reconstruct",
        help="re-simulate the Chapter 4 experiments (Table 4-2, Appendix A)",
        description="Re-simulate the thesis's Spiri (Table 4-2) and Navi (Appendix A) wall "
        "collisions from their initial conditions and print the thesis's experiment and "
        "simulation values beside ours, with summary statistics.",
    )
    p.add_argument("--vehicle", choices=("navi", "spiri", "both"), default="both", help="[both]")
    p.add_argument("--jobs", type=int, help="worker processes [all cores]")
    p.add_argument("--csv", metavar="PATH", help="also write every row to this CSV file")
    p.add_argument("--json", metavar="PATH", help="also write rows and summaries as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crp",
        description="crp: collision recovery for bumper-protected quadrotors.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_simulate(sub)
    _add_sweep(sub)
    _add_chapter3(sub)
    _add_sitl(sub)
    _add_onboard(sub)
    _add_replay(sub)
    _add_demo(sub)
    _add_montecarlo(sub)
    _add_reconstruct(sub)
    _add_gap(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "simulate":
            from sitl.studies.commands import simulate

            return simulate(args)
        if args.command == "sweep":
            from sitl.studies.commands import sweep

            return sweep(args)
        if args.command == "sitl":
            from sitl.server.cli import run

            return run(args)
        if args.command == "onboard":
            from bridge.onboard import run as run_onboard

            return run_onboard(args)
        if args.command == "replay":
            from bridge.replay import run as run_replay

            return run_replay(args)
        if args.command == "gap":
            from sitl.gap.cli import run as run_gap

            return run_gap(args)
        if args.command == "reconstruct":
            from sitl.studies.reconstruct import run as run_reconstruct

            return run_reconstruct(args)
        if args.command == "montecarlo":
            from sitl.studies.montecarlo_report import run as run_montecarlo

            return run_montecarlo(args)
        if args.command == "demo":
            from sitl.studies.demo import run as run_demo

            return run_demo(args)
        if args.command == "chapter3":
            from sitl.studies.chapter3 import report

            print(report(args.vehicle, jobs=args.jobs, progress=not args.quiet))
            return 0
    except ValueError as exc:  # ParamError is a ValueError: bad input, not a crash
        print(f"crp {args.command}: error: {exc}", file=sys.stderr)
        return 2
    parser.error(f"unknown command {args.command}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
