"""The simulator's ``crp`` subcommands: ``simulate``, ``sweep``, ``chapter3``, ``sitl``,
``demo``, ``montecarlo``, ``reconstruct``, ``gap`` and ``study``.

Only argument definitions live here, so that building the parser imports nothing of the
simulator (the companion computer has the ``crp`` command but not numba); each subcommand's
implementation is imported when it runs (see :mod:`bridge.cli`).
"""

from __future__ import annotations

import argparse

from bridge.cli import (
    add_signing,
    command,
    floats,
    in_file,
    local_jobs,
    mavlink_url,
    number,
    out_dir,
    out_file,
    positive_int,
    seed,
)

# Longest simulated times accepted, so a typo cannot start a run that never ends: a collision
# trial lasts seconds (the thesis's recovery timeout is 3 s); the demo and a lockstep flight run
# as fast as the machine allows (a minute of flight is ~1 min of work); a real-time SITL serves a
# flight session (a week)
MAX_TRIAL_S = 600.0
MAX_DEMO_S = 600.0
MAX_SITL_S = 7 * 86400.0


def add_workers(p) -> None:
    """Where the trials of a study run (:mod:`sitl.runner`): local processes or a Dask cluster."""
    p.add_argument("--jobs", type=local_jobs, help="local worker processes, at most the cores "
                   "[all cores]")  # fmt: skip
    p.add_argument("--scheduler", metavar="URL",
                   help="run on a Dask cluster instead, e.g. tcp://HOST:8786 (pip install "
                   "'crp[cluster]')")  # fmt: skip


def add_model(p) -> None:
    """``--model``: fly a calibrated model (``crp gap``'s OUT/model.toml, docs/gap.md)."""
    p.add_argument("--model", metavar="FILE", type=in_file,
                   help="a calibrated model (crp gap's OUT/model.toml): the vehicle file plus "
                   "the effects the logs showed, at their fitted values [none]")  # fmt: skip


def _add_simulate(sub) -> None:
    # ζ, speed and heading are checked with the rest of the scenario (sitl.scenario), which
    # refuses NaN and values out of range in one line before the trial runs
    p = command(
        sub,
        "simulate",
        "sitl.studies.commands:simulate",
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
    add_model(p)
    p.add_argument("--zeta", type=float, help="inclination ζ, degrees (+ into the wall)")
    p.add_argument("--speed", type=float, help="incoming speed Ẋ_C, m/s")
    p.add_argument("--psi", type=float, help="heading relative to the wall normal, degrees")
    p.add_argument("--friction", type=number(0.0, 5.0),
                   help="Coulomb coefficient μ_C (0: no friction)")  # fmt: skip
    p.add_argument("--duration", type=number(0.0, MAX_TRIAL_S, "s", low_open=True),
                   help="simulated time, s")  # fmt: skip
    p.add_argument(
        "--after-contact",
        choices=("attitude", "position"),
        help="controller after first contact: keep the attitude hold (Chapter 3) "
        "or switch to Mellinger-Kumar position control into the wall (§4.2.3)",
    )
    p.add_argument(
        "--rotor-shutoff",
        type=number(0.0, 10.0, "s", low_open=True),
        metavar="TAU",
        help="rotors decay to zero after first contact with this time constant, s "
        "(Spiri's ESC power-off, §4.1.4)",
    )
    p.add_argument("--record-dt", type=number(1e-4, 1.0, "s"), default=0.001,
                   help="recording step, s [0.001]")  # fmt: skip
    p.add_argument("--out", default="out", type=out_dir, help="output folder [out]")
    p.add_argument("--animate", action="store_true", help="also write a GIF animation")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def _add_batch_options(p) -> None:
    """Options shared by the commands that run many trials."""
    p.add_argument("--vehicle", default="navi", help="vehicle preset or TOML file [navi]")
    add_workers(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_sweep(sub) -> None:
    p = command(
        sub,
        "sweep",
        "sitl.studies.commands:sweep",
        help="the Chapter 3 study over ζ, speed, heading and friction",
        description="Run the grid of collisions of thesis Chapter 3 in parallel and write "
        "sweep.csv, plots like Figures 3-1 to 3-3, and with --json sweep.json.",
    )
    _add_batch_options(p)
    p.add_argument("--psi", type=floats, default=(0.0, 45.0), help="headings, deg [0,45]")
    p.add_argument("--speeds", type=floats, help="speeds, m/s [0.5,1,1.5,1.75,2,2.25,2.5]")
    p.add_argument("--zeta-min", type=number(-90.0, 90.0, "deg"), default=-30.0,
                   help="ζ grid start, deg [-30]")  # fmt: skip
    p.add_argument("--zeta-max", type=number(-90.0, 90.0, "deg"), default=30.0,
                   help="ζ grid end, deg [30]")  # fmt: skip
    p.add_argument("--zeta-step", type=number(0.01, 180.0, "deg"), default=2.5,
                   help="ζ grid step, deg [2.5]")  # fmt: skip
    p.add_argument(
        "--friction",
        choices=("both", "on", "off"),
        default="both",
        help="with the vehicle's μ_C, without (μ_C = 0), or both [both]",
    )
    p.add_argument("--duration", type=number(0.0, MAX_TRIAL_S, "s", low_open=True), default=1.5,
                   help="simulated time per trial, s [1.5]")  # fmt: skip
    p.add_argument("--out", default="out/sweep", type=out_dir, help="output folder [out/sweep]")
    p.add_argument("--json", action="store_true", help="also write sweep.json")
    p.add_argument("--no-plots", action="store_true", help="do not write the PNGs")


def _add_chapter3(sub) -> None:
    p = command(
        sub,
        "chapter3",
        "sitl.studies.chapter3:run",
        help="compare our model with thesis Chapter 3 (prints a Markdown table)",
        description="Run the Chapter 3 sweep, the four §3.5 examples and the §3.2 geometry "
        "check, and print the thesis's figures beside ours as a Markdown table.",
    )
    _add_batch_options(p)


def _add_sitl(sub) -> None:
    p = command(
        sub,
        "sitl",
        "sitl.studies.commands:sitl",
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
    add_model(p)
    p.add_argument(
        "--wall-distance",
        type=number(0.1, 1000.0, "m"),
        metavar="M",
        help="put the wall (the thesis's YZ plane, facing the vehicle) at X = M metres "
        "north of home [the scenario's, 1.5]",
    )
    p.add_argument(
        "--out",
        dest="endpoints",
        action="append",
        type=mavlink_url,
        metavar="URL",
        help="MAVLink endpoint, repeatable [udpout:127.0.0.1:14540 (MAVSDK/offboard), "
        "udpout:127.0.0.1:14550 (ground station) and udpout:127.0.0.1:14030 (crp onboard), "
        "as PX4 SITL]",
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
    p.add_argument("--lockstep-timeout", type=number(0.0, 3600.0, "s", low_open=True),
                   default=1.0, help="s of wall time [1.0]")  # fmt: skip
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="speak as PX4 or as ArduCopter: HEARTBEAT, mode numbers and names, "
                   "GUIDED_NOGPS, parameter names (sitl/server/ardupilot.py) [px4]")  # fmt: skip
    p.add_argument("--seed", type=seed, default=0, help="noise seed [0]")
    p.add_argument("--no-noise", action="store_true", help="perfect sensing")
    p.add_argument(
        "--true-state",
        action="store_true",
        help="the controllers fly on the true state (the thesis's perfect estimation), not on "
        "the estimate from the noisy sensors",
    )
    p.add_argument(
        "--tlog", type=out_file, help="record every message sent and received to this tlog"
    )
    add_signing(p, default_link=0)
    p.add_argument("--duration", type=number(0.0, MAX_SITL_S, "s", low_open=True),
                   help="stop after this many simulated seconds")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no console messages")


def _add_demo(sub) -> None:
    p = command(
        sub,
        "demo",
        "sitl.studies.demo:run",
        help="the whole stack: the SITL and crp onboard over UDP, a wall hit and its recovery",
        description="Serve the SITL in lockstep and run `crp onboard` as a second process "
        "against it over UDP; print the collision timeline, and write a plot and both tlogs.",
    )
    p.add_argument(
        "--scenario",
        default="experiment",
        help="params/sitl or Chapter 3 preset, or a file [experiment: §4.2.2]",
    )
    p.add_argument("--duration", type=number(0.0, MAX_DEMO_S, "s", low_open=True), default=7.0,
                   help="simulated seconds (the hit at 2.8 s, then the hand-back) [7]")  # fmt: skip
    p.add_argument("--seed", type=seed, default=0, help="IMU noise seed [0]")
    add_model(p)
    p.add_argument("--out", default="out/demo", type=out_dir, help="output folder [out/demo]")


def _add_montecarlo(sub) -> None:
    p = command(
        sub,
        "montecarlo",
        "sitl.studies.montecarlo_report:run",
        help="the Monte Carlo campaigns of thesis §5.5 and §5.6 (Table 5-2)",
        description="Phase verification (no recovery: detection, wall normal, fuzzy inputs, CRI) "
        "and full-pipeline recovery (with and without characterization) over Table 5-2's initial "
        "conditions; per-trial CSV, JSON summary, plots and an HTML report.",
    )
    p.add_argument("--campaign", choices=("phase", "full", "all"), default="all")
    p.add_argument("--trials", type=positive_int, default=1000, help="trials per campaign [1000]")
    p.add_argument("--seed", type=seed, default=1, help="seed of the draws and the IMU noise [1]")
    p.add_argument("--vehicle", help="vehicle preset or TOML file [the model's, or navi]")
    add_model(p)
    p.add_argument("--noise", action="store_true", help="our IMU noise (the thesis: perfect)")
    p.add_argument("--detector", choices=("robust", "thesis"),
                   help="collision detector [pipeline.toml's identification.detector: robust]; "
                   "'thesis' is (5.2) as printed (docs/detection.md)")  # fmt: skip
    p.add_argument("--law", choices=("release", "thesis", "pinned_thrust"),
                   help="recovery law [pipeline.toml's reorientation.law: release]; 'thesis' is "
                   "§5.4's two-stage law as printed (docs/recovery.md)")  # fmt: skip
    p.add_argument("--start", choices=("approach", "contact"), default="approach",
                   help="approach: 5 cm out at the drawn speed, as flown; contact: 1 mm out, "
                   "the speed corrected to meet the wall at it (§3.1.3) [approach]")  # fmt: skip
    p.add_argument("--airmode", type=int, choices=(0, 1),
                   help="the SITL autopilot's MC_AIRMODE [params/controllers.toml: 1]; PX4's "
                   "default 0 is the thesis pipeline's reading (docs/recovery.md §8)")  # fmt: skip
    add_workers(p)
    p.add_argument(
        "--out", default="out/montecarlo", type=out_dir, help="output folder [out/montecarlo]"
    )
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_reconstruct(sub) -> None:
    # Defined here, not in sitl.studies.reconstruct: building the parser must not import the
    # simulator (the onboard computer has the `crp` command but not the simulator's dependencies).
    p = command(
        sub,
        "reconstruct",
        "sitl.studies.reconstruct:run",
        help="re-simulate the Chapter 4 experiments (Table 4-2, Appendix A)",
        description="Re-simulate the thesis's Spiri (Table 4-2) and Navi (Appendix A) wall "
        "collisions from their initial conditions and print the thesis's experiment and "
        "simulation values beside ours, with summary statistics.",
    )
    p.add_argument("--vehicle", choices=("navi", "spiri", "both"), default="both", help="[both]")
    add_workers(p)
    p.add_argument(
        "--csv", metavar="PATH", type=out_file, help="also write every row to this CSV file"
    )
    p.add_argument(
        "--json", metavar="PATH", type=out_file, help="also write rows and summaries as JSON"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_gap(sub) -> None:
    p = command(
        sub,
        "gap",
        "sitl.gap.cli:run",
        help="sim-to-real gap diagnosis: where simulation and flights disagree, and why",
        description="Diagnose the gap between the simulation and logged flights. With LOGDIR (a "
        "folder of tlogs and manifest.toml): re-simulate every trial closed-loop, show where "
        "the logs and the simulation disagree, rank the library's candidate effects by their "
        "leave-one-out held-out shrink of the gap, and write OUT/report.json and "
        "OUT/report.html. 'crp gap effects' lists the library. Without LOGDIR: the "
        "features-only diagnosis of the thesis's experiments (--vehicle) or of a CSV of "
        "per-trial conditions and features (--features).",
    )
    p.add_argument("logdir", nargs="?", metavar="LOGDIR|effects|plan",
                   help="folder with manifest.toml and the trial tlogs, 'effects' (the "
                   "library) or 'plan' (crp gap plan LOGDIR: the trials that would decide, "
                   "from OUT/report.json of an earlier crp gap LOGDIR --out OUT)")  # fmt: skip
    p.add_argument("plan_logdir", nargs="?", metavar="LOGDIR", help=argparse.SUPPRESS)
    p.add_argument("--out", default="out/gap", type=out_dir, help="output folder [out/gap]")
    add_workers(p)
    p.add_argument("--seed", type=seed, default=0,
                   help="seed of the noise replicas (recorded in the report) [0]")  # fmt: skip
    p.add_argument("--replicas", type=int, default=6,
                   help="sensor-noise re-simulations per trial for the noise band [6]")  # fmt: skip
    p.add_argument("--effects", metavar="A,B", help="only these library effects [all]")
    p.add_argument("--effects-module", action="append", default=[], metavar="MODULE|FILE.py",
                   help="import a module that registers more candidate effects (repeatable; "
                   "docs/gap-effects.md)")  # fmt: skip
    p.add_argument("--no-forward", action="store_true", help="rank single effects only")
    p.add_argument("--campaign", type=int, default=20, metavar="TRIALS",
                   help="full-pipeline recovery trials flown on the calibrated model and "
                   "on the nominal (OUT/model.toml beside the vehicle file; 0: none) "
                   "[20]")  # fmt: skip
    p.add_argument("--plan-seed", type=seed, default=1,
                   help="crp gap plan: seed of the proposed trials' draws [1]")  # fmt: skip
    p.add_argument("--campaign-seed", type=seed, default=1,
                   help="seed of the campaign's Table 5-2 draws and noise [1]")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--vehicle",
        choices=("navi", "spiri"),
        default="navi",
        help="features-only: navi: Appendix A's δ_init and first-contact duration; spiri: "
        "Table 4-2's response categories [navi]",
    )
    p.add_argument("--features", metavar="CSV", type=in_file,
                   help="features-only: per-trial initial conditions and observed features, in "
                   "the columns of params/experiments/navi_appendix_a.csv")  # fmt: skip
    p.add_argument(
        "--json", metavar="PATH", type=out_file, help="features-only: also write the report as JSON"
    )


def _add_study(sub) -> None:
    p = sub.add_parser(
        "study",
        help="the supporting studies: fuzzy-input indicators, link faults, synthetic gap logs",
        description="Studies behind the pipeline's design and the gap benchmark.",
    )
    studies = p.add_subparsers(dest="study", required=True, metavar="STUDY")
    s = command(
        studies,
        "indicators",
        "sitl.studies.indicator_study:run_cli",
        help="the four collision response indicators of §5.3.1 per category (Table 5-2 draws)",
        description="Fly Table 5-2 collisions, measure the four indicators of §5.3.1 per "
        "response category (the fuzzy sets' design data) and the detection delay.",
    )
    s.add_argument("--trials", type=positive_int, default=400, help="collisions [400]")
    s.add_argument("--seed", type=seed, default=1, help="seed of the draws [1]")
    s.add_argument("--vehicle", default="navi", help="vehicle preset or TOML file [navi]")
    add_workers(s)
    s.add_argument("--csv", metavar="PATH", type=out_file, help="also write one row per trial")
    s = command(
        studies,
        "link-faults",
        "sitl.studies.link_faults:run_cli",
        help="collision detection through a link that drops, delays and reorders datagrams",
        description="Fly a fixed set of Table 5-2 collisions with the onboard core behind a "
        "faulty link and report detection rate and delay per fault level.",
    )
    s.add_argument("--trials", type=positive_int, default=40, help="collisions per level [40]")
    s.add_argument("--seed", type=seed, default=1, help="seed of the draws and faults [1]")
    add_workers(s)
    s = command(
        studies,
        "synthetic-logs",
        "sitl.gap.synthetic:run_cli",
        help="write simulated trial tlogs with a withheld effect, for testing crp gap",
        description="Fly simulated collisions with one library effect added (or none) and write "
        "their tlogs and manifest.toml: a data set whose answer is known, for crp gap.",
    )
    s.add_argument("out", type=out_dir, help="folder to write the tlogs and manifest.toml into")
    s.add_argument("--effect", help="a library effect (crp gap effects), e.g. rotor-drag")
    s.add_argument("--value", action="append", default=[], metavar="NAME=X",
                   help="its parameter values, e.g. coefficient=0.05 (repeatable)")  # fmt: skip
    s.add_argument("--trials", type=positive_int, default=8, help="trials [8]")
    s.add_argument("--seed", type=seed, default=1, help="seed of the draws and the noise [1]")
    s.add_argument("--no-noise", action="store_true", help="perfect sensing")
    s.add_argument("--imu-noise", type=floats, metavar="ACCEL,GYRO",
                   help="the IMU's noise σ as factors on the vehicle file's, accelerometer and "
                   "gyroscope (a sensor noisier or quieter than its file) [1,1]")  # fmt: skip
    add_workers(s)


def register(sub) -> None:
    """The ``crp.commands`` entry point of the simulator package."""
    _add_simulate(sub)
    _add_sweep(sub)
    _add_chapter3(sub)
    _add_sitl(sub)
    _add_demo(sub)
    _add_montecarlo(sub)
    _add_reconstruct(sub)
    _add_gap(sub)
    _add_study(sub)
