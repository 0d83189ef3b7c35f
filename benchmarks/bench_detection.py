"""Collision detection: false detections and delays of both detectors (not a test: it prints).

Three measurements, each for ``detector = "robust"`` (params/pipeline.toml) and ``"thesis"``
((5.2) as printed), through the flight code's own ``CollisionIdentification`` node or its
detector:

1. **Table 5–2 campaign** (detection delay): the Monte Carlo draws of ``sitl.studies.montecarlo``
   (``draw_trials(n, seed, "phase")``: roll ±15°, pitch ±45°, yaw ±45°, 0.5–2.5 m/s), flown by
   ``run_trial`` (§3.1.2 attitude control, no recovery) with perfect sensing; the IMU record is
   then read three ways: perfect (the thesis's §5.5.1), plus Q_acc noise, plus Q_acc noise and
   motor vibration (``sitl.sensors.vibration``, params/vibration/navi.toml at the hover speed).
   Start: ``--start random`` (default) puts the nearest bumper 5 cm + U(0, Ẋ_C × 5 ms) from the
   wall, so first contact falls at a random instant within a 200 Hz sample; ``--start 1mm`` is
   the campaign on main (1 mm out, contact ~1 ms after the first sample). Each trial's record is
   preceded by 3 s of its own t = 0 sample (the steady tilted approach the trial starts in), the
   first 2 s only observed (``CollisionIdentification.observe``, as while the landed gate holds
   detection off before take-off), so that a detector meets the collision as in flight, with its
   estimates settled, not at power-on.
   Delay = t_D − t_C (first bumper deflection); a detection before t_C is "early" (a false one).
2. **Hover** (false detections per hour): our IMU model sampled open-loop in a level hover
   (specific force −g on body z, a seeded yaw per run), with Q_acc noise, and with Q_acc plus
   vibration at 1×, 2× and 4× the model's amplitudes, in 5-minute runs each from a cold start.
   Detections in a run's first second (the running estimates starting from the prior) are
   reported apart from the steady ones.
3. **Real corpus** (``--corpus``, default ../shared/reallogs): every log judged by
   ``bridge.log_detection.judge_log`` with the gates the log itself gives (in the air: armed
   and IN_AIR for ``arm_delay``; at touchdowns: armed, 6 s before to 1 s after each landing
   event, whatever the landed state says), the attitude reconstructed at the IMU's rate
   (``crp_onboard.gyro_attitude``), for the robust detector as shipped, without its ground
   impact hold, and the thesis's; a log below 150 Hz is judged at its own rate and marked so.
   Also the reconstruction's error against the logged attitude at withheld logged stamps.

Usage: python benchmarks/bench_detection.py [--trials 1000] [--seed 1] [--start random|1mm]
       [--hover-hours 10] [--jobs 2 | --scheduler URL] [--corpus DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from crp_onboard import topics
from crp_onboard.bus import Bus
from crp_onboard.frames import GRAVITY_NED, G
from crp_onboard.identification import CollisionIdentification, make_detector
from crp_onboard.messages import Sample
from crp_onboard.params import IdentificationParams, load_params

DETECTORS = ("robust", "thesis")
SENSING = ("perfect", "noise", "noise+vibration")
RATE = 200.0  # Hz
PRE_ROLL = 600  # samples (3 s) of the steady approach before each trial, of which
SETTLE = 400  # the first 2 s with the flag suppressed (as the landed gate does on the ground)
RUN_SECONDS = 300.0  # one hover run
STARTUP_SECONDS = 1.0


def identification(detector: str) -> IdentificationParams:
    p = load_params().identification
    return replace(p, detector=detector)


# ----- 1. Table 5-2 campaign -------------------------------------------------------------------
def fly_trial(args) -> dict:
    """One Table 5–2 trial, perfect sensing: its IMU record, attitude and first contact time."""
    from sitl.scenario import CollisionScenario
    from sitl.sensors.imu import Imu
    from sitl.studies.montecarlo import _vehicle
    from sitl.trial import run_trial

    t, gap = args
    v = _vehicle(t.vehicle)
    sc = CollisionScenario.from_euler(t.roll_deg, t.pitch_deg, t.yaw_deg, t.speed, duration=0.5,
                                      gap=gap)  # fmt: skip
    r = run_trial(v, sc, record_dt=1.0 / RATE, imu=Imu(v.imu, seed=None, noise=False))
    n = len(r.imu["t"])
    return {
        "index": t.index,
        "noise_seed": t.noise_seed,
        "collided": bool(r.summary.get("collided")),
        "t_contact": r.summary.get("first_contact_time", math.nan),
        "t": r.imu["t"],
        "accel": r.imu["accel"],
        "gyro": r.imu["gyro"],
        "q": r.quaternion[:n],
    }


def sensed(trial: dict, sensing: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(times s, accel, gyro, q) with the 1 s pre-roll and the sensing's noise added (seeded)."""
    from sitl.sensors.vibration import Vibration, load_vibration
    from sitl.studies.montecarlo import _vehicle

    k = PRE_ROLL
    t = np.concatenate([trial["t"][0] - (np.arange(k, 0, -1)) / RATE, trial["t"]])
    accel = np.vstack([np.repeat(trial["accel"][:1], k, 0), trial["accel"]])
    gyro = np.vstack([np.repeat(trial["gyro"][:1], k, 0), trial["gyro"]])
    q = np.vstack([np.repeat(trial["q"][:1], k, 0), trial["q"]])
    if sensing != "perfect":
        v = _vehicle("navi")
        rng = np.random.default_rng(trial["noise_seed"])
        chol = np.linalg.cholesky(v.imu.accel_covariance)
        accel = accel + rng.standard_normal(accel.shape) @ chol.T
        if sensing == "noise+vibration":
            vib = Vibration(load_vibration("navi"), v.rotor_spin, v.hover_speed,
                            seed=trial["noise_seed"])  # fmt: skip
            accel = accel + vib.sample_steady(t - t[0], [v.hover_speed] * 4)
    return t, accel, gyro, q


def first_detection(p: IdentificationParams, t, accel, gyro, q, settle: int = 0) -> float:
    """t_D (s) by the flight code's node on these samples, NaN if none; a detection in the
    first ``settle`` samples cannot happen: the node only observes them, as while gated."""
    bus = Bus()
    node = CollisionIdentification(bus, p)
    hits: list = []
    bus.subscribe(topics.COLLISION_DETECTED, hits.append)
    for k in range(len(t)):
        s = Sample(round(t[k] * 1e6), accel[k], gyro[k], q[k])
        if k < settle:
            node.observe(s)
            continue
        bus.publish(topics.SAMPLE, s)
        bus.spin()
        if hits:
            return hits[0].time_usec * 1e-6
    return math.nan


def evaluate_trial(trial: dict) -> dict:
    out = {"index": trial["index"], "collided": trial["collided"]}
    if not trial["collided"]:
        return out
    for sensing in SENSING:
        data = sensed(trial, sensing)
        for det in DETECTORS:
            td = first_detection(identification(det), *data, settle=SETTLE)
            out[(det, sensing)] = 1e3 * (td - trial["t_contact"])  # ms; NaN: missed
    return out


def campaign_trial(args) -> dict:
    return evaluate_trial(fly_trial(args))


def campaign(n: int, seed: int, start: str, runner) -> list[dict]:
    from sitl.studies.montecarlo import draw_trials

    trials = draw_trials(n, seed, "phase")
    rng = np.random.default_rng([seed, 52])  # the start gaps: recorded by (seed, 52)
    if start == "random":
        gaps = [0.05 + t.speed * (1.0 / RATE) * rng.uniform() for t in trials]
    else:
        gaps = [1e-3] * n
    return runner.map(campaign_trial, list(zip(trials, gaps, strict=True)), "Table 5-2 campaign")


def campaign_stats(rows: list[dict], det: str, sensing: str) -> dict:
    hit = [r for r in rows if r["collided"]]
    d = np.array([r[(det, sensing)] for r in hit])
    early = int(np.sum(d < 0.0))
    missed = int(np.sum(np.isnan(d)))
    ok = d[np.isfinite(d) & (d >= 0.0)]
    return {
        "collisions": len(hit),
        "detected": len(ok) / max(len(hit), 1),
        "early": early,
        "missed": missed,
        "median_ms": float(np.median(ok)) if len(ok) else math.nan,
        "p90_ms": float(np.percentile(ok, 90)) if len(ok) else math.nan,
        "max_ms": float(ok.max()) if len(ok) else math.nan,
    }


# ----- 2. hover --------------------------------------------------------------------------------
def hover_run(args) -> dict:
    """One cold-started run of RUN_SECONDS of level hover: detections (startup, steady)."""
    det_name, scale, seed = args
    from sitl.sensors.vibration import Vibration, load_vibration
    from sitl.studies.montecarlo import _vehicle

    v = _vehicle("navi")
    rng = np.random.default_rng(seed)
    n = round(RUN_SECONDS * RATE)
    times = np.arange(n) / RATE
    chol = np.linalg.cholesky(v.imu.accel_covariance)
    accel = rng.standard_normal((n, 3)) @ chol.T + np.array([0.0, 0.0, -G])
    if scale > 0.0:
        vib = Vibration(replace(load_vibration("navi"), scale=scale), v.rotor_spin,
                        v.hover_speed, seed=seed)  # fmt: skip
        accel += vib.sample_steady(times, [v.hover_speed] * 4)
    yaw = rng.uniform(-math.pi, math.pi)
    q = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    a_hat = accel @ rot.T + GRAVITY_NED  # (5.1) for this attitude, vectorized
    detector = make_detector(identification(det_name))
    startup = steady = 0
    in_spike = False
    start_n = round(STARTUP_SECONDS * RATE)
    for k in range(n):
        spike = detector.spike(round(times[k] * 1e6), a_hat[k], q)
        if spike and not in_spike:  # a new spike: the node's flag would rise (then cleared)
            if k < start_n:
                startup += 1
            else:
                steady += 1
        in_spike = spike
    return {"startup": startup, "steady": steady, "seconds": RUN_SECONDS}


def hover(hours: dict, seed: int, runner) -> dict:
    tasks, keys = [], []
    for (det, scale), h in hours.items():
        runs = max(1, round(h * 3600.0 / RUN_SECONDS))
        for i in range(runs):
            tasks.append((det, scale, seed * 100_003 + round(scale * 10) * 1009 + i))
            keys.append((det, scale))
    out: dict = {k: {"startup": 0, "steady": 0, "seconds": 0.0, "runs": 0} for k in hours}
    for key, r in zip(keys, runner.map(hover_run, tasks, "hover", unit="run"), strict=True):
        o = out[key]
        o["startup"] += r["startup"]
        o["steady"] += r["steady"]
        o["seconds"] += r["seconds"]
        o["runs"] += 1
    return out


# ----- 3. real corpus --------------------------------------------------------------------------
CORPUS_VARIANTS = ("robust", "robust, no impact hold", "thesis")


def _variant_params(variant: str):
    params = load_params()
    ident = params.identification
    if variant == "thesis":
        ident = replace(ident, detector="thesis")
    elif variant == "robust, no impact hold":
        ident = replace(ident, impact_hold=0.0)
    params.identification = ident
    return params


def reconstruction_error(path: Path) -> dict | None:
    """The attitude reconstruction against the logged attitude at stamps it was not given:
    every other logged estimate withheld, the reconstruction (and, for comparison, the last
    estimate held) compared at the withheld ones (degrees: whole rotation and tilt)."""
    from bridge.flightlog import LogError, open_flight_log
    from bridge.tlog import TlogError
    from crp_onboard.gyro_attitude import angle_between, reconstruct, tilt_between

    imu_t, gyro, att_t, att_q = [], [], [], []
    try:
        for _, m in open_flight_log(path):
            kind = m.get_type()
            if kind == "HIGHRES_IMU":
                imu_t.append(m.time_usec)
                gyro.append((m.xgyro, m.ygyro, m.zgyro))
            elif kind == "ATTITUDE_QUATERNION":
                att_t.append(m.time_boot_ms * 1000)
                att_q.append((m.q1, m.q2, m.q3, m.q4))
    except (LogError, TlogError):
        pass  # read up to the damage
    if len(imu_t) < 2 or len(att_t) < 4:
        return None
    att_t, att_q = np.array(att_t), np.array(att_q)
    keep = np.arange(len(att_t)) % 2 == 0
    rec = reconstruct(att_t[keep], att_q[keep], imu_t, gyro, query_t_us=att_t[~keep])
    ok = np.isfinite(rec[:, 0])
    truth = att_q[~keep][ok]
    held = att_q[keep][np.searchsorted(att_t[keep], att_t[~keep][ok], side="right") - 1]
    out = {"log": path.name, "withheld": int((~keep).sum()), "compared": int(ok.sum())}
    for key, q in (("reconstructed", rec[ok]), ("held", held)):
        for what, f in (("total", angle_between), ("tilt", tilt_between)):
            e = np.degrees(f(q, truth))
            out[f"{key}_{what}"] = {
                "median": float(np.median(e)),
                "p99": float(np.percentile(e, 99)),
                "max": float(e.max()),
            }
    return out


def corpus_log(path: Path) -> dict:
    """One real log: the detector variants with the log's own gates (bridge.log_detection),
    and the attitude reconstruction's error."""
    from bridge.log_detection import judge_log

    row: dict = {"log": path.name}
    for variant in CORPUS_VARIANTS:
        j = judge_log(path, _variant_params(variant))
        row[variant] = {
            "air_samples": j.air_samples, "touchdown_samples": j.touchdown_samples,
            "touchdowns": j.touchdowns, "air": j.air_detections,
            "touchdown": j.touchdown_detections, "held_air_samples": j.held_air_samples,
            "after_impact_ms": [1e3 * x for x in j.after_impact_s],
        }  # fmt: skip
        row.update(imu_hz=j.imu_hz, attitude_hz=j.attitude_hz, design_rate=j.design_rate,
                   note=j.note, imu_samples=j.imu_samples)  # fmt: skip
    row["reconstruction"] = reconstruction_error(path)
    return row


def corpus(folder: Path, runner) -> list[dict]:
    logs = sorted(p for p in folder.iterdir() if p.suffix in (".ulg", ".bin", ".tlog"))
    rows = runner.map(corpus_log, logs, "real corpus", unit="log")
    # the logs at the design rate first, fastest IMU first; then the others by name
    return sorted(rows, key=lambda r: (not r["design_rate"],
                                       -(r["imu_hz"] if r["imu_hz"] == r["imu_hz"] else 0),
                                       r["log"]))  # fmt: skip


# ----- report ----------------------------------------------------------------------------------
def _times(ts: list[float]) -> str:
    if not ts:
        return "0"
    shown = ", ".join(f"{t:.1f}" for t in ts[:4]) + (" …" if len(ts) > 4 else "")
    return f"{len(ts)} ({shown} s)"


def _times_s(ts: list[float]) -> str:
    if not ts:
        return "0"
    shown = ", ".join(f"{t:.2f}" for t in ts[:4]) + (" …" if len(ts) > 4 else "")
    return f"{len(ts)} ({shown} s)"


def _corpus_report(logs: list[dict]) -> list[str]:
    from bridge.log_detection import TOUCHDOWN_AFTER_S, TOUCHDOWN_BEFORE_S

    lines = [
        "Real corpus (../shared/reallogs; no wall collision in any log: every detection is "
        "false). Gates from the log only: in the air = armed and IN_AIR for >= 1 s (the "
        "companion's arm_delay); at touchdowns = armed, from "
        f"{TOUCHDOWN_BEFORE_S:g} s before to {TOUCHDOWN_AFTER_S:g} s after each landing event "
        "(ON_GROUND, a disarm, or the log ending armed) WHATEVER the landed state says. The "
        "attitude is the logged one carried with the gyro to each IMU stamp. No rate gate: a "
        "log below 150 Hz is judged at its own rate (marked). Times: s from the log's first "
        "message.",
        "",
        "| log | IMU / att Hz | judged at | evaluated in the air | at touchdowns (events) |"
        " false in the air | false at touchdowns | held off in the air |"
        " no impact hold: in the air / at touchdowns | thesis: in the air / at touchdowns |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in logs:
        rob = r["robust"]
        if not r["imu_samples"] or rob["air_samples"] + rob["touchdown_samples"] == 0:
            why = r["note"] if not r["imu_samples"] else "no sample with an attitude"
            why = "no HIGHRES_IMU (RAW_IMU at 2-3 Hz only)" if not r["imu_samples"] else why
            lines.append(f"| {r['log']} | - | not judged: {why} | - | - | - | - | - | - | - |")
            continue
        rate = ("design rate" if r["design_rate"] else
                f"its own {r['imu_hz']:.0f} Hz (below 150 Hz)")  # fmt: skip
        nh, th = r["robust, no impact hold"], r["thesis"]
        held = 100.0 * rob["held_air_samples"] / max(rob["air_samples"], 1)
        lines.append(
            f"| {r['log']} | {r['imu_hz']:.1f} / {r['attitude_hz']:.1f} | {rate} | "
            f"{rob['air_samples']} | {rob['touchdown_samples']} ({len(rob['touchdowns'])}) | "
            f"{_times_s(rob['air'])} | {_times_s(rob['touchdown'])} | {held:.1f}% | "
            f"{_times_s(nh['air'])} / {_times_s(nh['touchdown'])} | "
            f"{_times_s(th['air'])} / {_times_s(th['touchdown'])} |"
        )
    judged = [r for r in logs if r["robust"]["air_samples"]]
    total = {k: sum(len(r["robust"][k]) for r in judged) for k in ("air", "touchdown")}
    after = sorted(x for r in judged for x in r["robust, no impact hold"]["after_impact_ms"])
    lines += [
        "",
        f"robust, all judged logs: {sum(r['robust']['air_samples'] for r in judged)} samples "
        f"evaluated in the air, {sum(r['robust']['touchdown_samples'] for r in judged)} at "
        f"touchdowns; false detections {total['air']} in the air, {total['touchdown']} at "
        "touchdowns.",
        "without the impact hold, its false detections came "
        + (", ".join(f"{x:.0f}" for x in after) or "-")
        + " ms after the ground impact before them.",
    ]
    recs = [r["reconstruction"] for r in logs if r["reconstruction"]]
    if recs:
        lines += [
            "",
            "Attitude reconstruction against the logged attitude, every other logged estimate "
            "withheld and compared at its stamp (degrees; 'held' = the last estimate kept, "
            "what pairing with the logged attitude gives):",
            "",
            "| log | compared | tilt median / p99 / max | total median / p99 / max |"
            " held: tilt median / p99 / max | held: total median / p99 / max |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        order = {r["log"]: i for i, r in enumerate(logs)}
        for e in sorted(recs, key=lambda e: order[e["log"]]):
            cells = []
            for k in ("reconstructed_tilt", "reconstructed_total", "held_tilt", "held_total"):
                x = e[k]
                cells.append(f"{x['median']:.3f} / {x['p99']:.3f} / {x['max']:.2f}")
            lines.append(f"| {e['log']} | {e['compared']} of {e['withheld']} | "
                         + " | ".join(cells) + " |")  # fmt: skip
    notes = [f"{r['log']}: {r['note']}" for r in logs if r["note"]]
    return [*lines, "", *notes]


def report(args, rows, hov, logs) -> str:
    lines = []
    if rows is not None:
        lines += [
            f"Table 5-2 campaign: {args.trials} trials, seed {args.seed}, start {args.start}"
            + (
                " (5 cm + U(0, v x 5 ms) out: contact at a random instant of a sample)"
                if args.start == "random"
                else " (1 mm out, as main's campaign)"
            )
            + "; 3 s steady pre-roll (the first 2 s only observed); delay = t_D - t_C",
            "",
            "| detector | sensing | detected | early (before contact) | missed | median delay |"
            " p90 | max |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for det in DETECTORS:
            for sensing in SENSING:
                s = campaign_stats(rows, det, sensing)
                lines.append(
                    f"| {det} | {sensing} | {100 * s['detected']:.1f}% of {s['collisions']} |"
                    f" {s['early']} | {s['missed']} | {s['median_ms']:.2f} ms |"
                    f" {s['p90_ms']:.1f} ms | {s['max_ms']:.1f} ms |"
                )
        lines.append("")
    if hov is not None:
        p = identification("robust")
        gauss = math.exp(-(p.noise_sigmas**2) / 2.0) * RATE * 3600.0
        lines += [
            f"Hover (open-loop IMU model, level, {RUN_SECONDS:.0f} s runs from a cold start; "
            f"Gaussian bound of the robust test alone: {gauss:.2f}/h)",
            "",
            "| detector | sensing | hours | steady detections | per hour | in the first"
            " second of a run |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for (det, scale), o in hov.items():
            h = o["seconds"] / 3600.0
            sensing = "Q_acc noise" if scale == 0 else f"Q_acc + vibration {scale:g}x"
            rate = o["steady"] / h
            bound = f"{rate:.2f}" if o["steady"] else f"0 (< {3.0 / h:.2f} at 95%)"
            lines.append(
                f"| {det} | {sensing} | {h:.2f} | {o['steady']} | {bound} | {o['startup']}"
                f" in {o['runs']} runs |"
            )
        lines.append("")
    if logs is not None:
        lines += _corpus_report(logs)
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--start", choices=("random", "1mm"), default="random")
    ap.add_argument("--hover-hours", type=float, default=10.0,
                    help="hours of hover per robust case (the thesis: a tenth)")  # fmt: skip
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--scheduler", help="a Dask scheduler (tcp://HOST:8786) instead of --jobs")
    ap.add_argument("--corpus", default=str(Path(__file__).resolve().parents[2] / "shared" /
                                            "reallogs"))  # fmt: skip
    ap.add_argument("--skip", nargs="*", default=[], choices=("campaign", "hover", "corpus"))
    ap.add_argument("--json", help="write the figures to this file")
    args = ap.parse_args()
    from sitl.runner import Runner, Workers

    runner = Runner(Workers(jobs=args.jobs, scheduler=args.scheduler))
    t0 = time.time()
    rows = None if "campaign" in args.skip else campaign(args.trials, args.seed, args.start,
                                                           runner)  # fmt: skip
    t1 = time.time()
    hov = None
    if "hover" not in args.skip:
        h = args.hover_hours
        hours = {("robust", 0.0): h, ("robust", 1.0): h, ("robust", 2.0): h / 2,
                 ("robust", 4.0): h / 2, ("thesis", 0.0): h / 10,
                 ("thesis", 1.0): h / 10}  # fmt: skip
        hov = hover(hours, args.seed, runner)
    t2 = time.time()
    folder = Path(args.corpus)
    logs = None
    if "corpus" not in args.skip:
        if folder.is_dir():
            logs = corpus(folder, runner)
        else:
            print(f"no corpus at {folder}: skipped")
    t3 = time.time()
    runner.close()
    print(report(args, rows, hov, logs))
    print(f"\n(campaign {t1 - t0:.0f} s, hover {t2 - t1:.0f} s, corpus {t3 - t2:.0f} s, "
          f"{args.jobs} jobs)")  # fmt: skip
    if args.json:
        out = {
            "args": vars(args),
            "campaign": None if rows is None else {
                f"{d}/{s}": campaign_stats(rows, d, s) for d in DETECTORS for s in SENSING},
            "hover": None if hov is None else {f"{d}/{s:g}": o for (d, s), o in hov.items()},
            "corpus": logs,
        }  # fmt: skip
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
