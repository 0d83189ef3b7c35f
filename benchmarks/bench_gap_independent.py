"""crp gap against effects it was not written with: the independent benchmark.

The effects below are implemented here, as ``sitl.effects.Effect`` plug-ins, without
``sitl.unmodelled``'s code and mostly in other functional forms (piecewise-linear thrust loss
and shut-off, exponential wall effect, quadratic rotor drag, linear airframe drag, per-rotor
motor lags, a boxcar IMU filter for latency, a second-order estimate lag, a non-linear gyro
scale, one weak rotor), some acting in only a subset of trials or varying in time, some in
pairs, some outside the library altogether. Each data set is flown by ``sitl.gap.synthetic``
(the SITL with the onboard core, Navi's sensor noise, trial seeds never used elsewhere) and
handed, logs and manifest only, to ``crp gap``'s diagnosis with the whole library.

Printed: one line per case, the confusion matrix (the family each case is an instance of,
against the verdict), and the issue's figures: the withheld family named (shrink ≥ 50 %,
p ≤ 0.05) in in-library cases, "no effect needed" on noise only, out-of-library effects never
named, pairs yielding the pair or "low confidence", and every fit that ended on a bound.
``--current`` adds the library's own withheld forms (``sitl.gap.synthetic.WITHHELD``, first
strength each) to the matrix. ``--oracle`` diagnoses each in-library case again with its own
true effect added to the library (:func:`oracle`): the cases whose true form the diagnosis
cannot name are beyond what their logs show, and the score is also given over the others
(local processes only: the true effects are this script's own factories, which the pool's
processes inherit by forking after the candidate is registered).

    python benchmarks/bench_gap_independent.py [--trials 10] [--seed 7] [--replica-seed 0]
        [--jobs N] [--current] [--oracle] [--only NAME,...] [--out results.json] [--store DIR]
    python benchmarks/bench_gap_independent.py --merge part1.json part2.json ...

``--store DIR`` keeps each case's logs and every re-simulation on disk (re-simulations by the
hash of their inputs, as ``sitl.gap.resim.Cache`` keys them): a second run on the same tree
re-simulates only what the diagnosis asks for anew (runs in parts, on several cores or machines
sharing it, each with its own ``--out``, are printed as one by ``--merge``). The keys do not
cover the simulator's code: a store is valid for one tree's physics, autopilot and onboard code
only (clear it when they change; the diagnosis's own logic may change freely).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import pickle
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from sitl.effects import Effect
from sitl.gap import fit
from sitl.gap.candidates import LIBRARY, Candidate, Change, Parameter, register
from sitl.gap.diagnose import diagnose
from sitl.gap.resim import Cache
from sitl.gap.synthetic import WITHHELD, generate
from sitl.rotations import quat_rotate, quat_rotate_inv
from sitl.sensors.imu import ImuSample
from sitl.vehicle import load_vehicle

NAVI = load_vehicle("navi")


class DiskCache(Cache):
    """:class:`Cache` that also keeps every re-simulated log in ``folder`` (one pickle per key):
    valid for one tree's simulator code (the key is the re-simulation's inputs only)."""

    def __init__(self, folder: Path) -> None:
        super().__init__()
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def get(self, key: str):
        log = self._logs.get(key)
        if log is None:
            path = self.folder / f"{key}.pkl"
            if path.exists():
                log = pickle.loads(path.read_bytes())
                self._logs[key] = log
        if log is None:
            self.misses += 1
        else:
            self.hits += 1
        return log

    def put(self, key: str, log) -> None:
        super().put(key, log)
        tmp = self.folder / f"{key}.tmp{os.getpid()}"
        tmp.write_bytes(pickle.dumps(log, protocol=pickle.HIGHEST_PROTOCOL))
        tmp.replace(self.folder / f"{key}.pkl")


def _case_folder(root: Path, label: str, trials: int, seed: int) -> Path:
    slug = re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-")
    tag = hashlib.sha1(f"{label}|{trials}|{seed}".encode()).hexdigest()[:8]
    return root / f"{slug}-{tag}"


# ----- effects written for this benchmark ----------------------------------------------------
def _since_contact(snap) -> float:
    return snap.t - snap.first_contact_time if not math.isnan(snap.first_contact_time) else -1.0


class RampedThrustLoss(Effect):
    """The rotors whose bumpers touch lose thrust along a straight ramp to ``depth`` over
    ``ramp`` s, keep it while touching, and regain it along a straight ramp over ``back`` s
    after release (the library's family is first-order)."""

    def __init__(self, depth=0.55, ramp=0.015, back=0.15, min_speed=0.0):
        self.depth, self.ramp, self.back, self.min_speed = depth, ramp, back, min_speed
        self.level = np.zeros(4)
        self.t_last = None
        self.active = None

    def thrust_gain(self, snap):
        if self.active is None and not math.isnan(snap.first_contact_time):
            # only intense first contacts (the thesis's §4.2.3) when min_speed is set
            self.active = float(np.linalg.norm(snap.velocity)) >= self.min_speed
        dt = 0.0 if self.t_last is None else snap.t - self.t_last
        self.t_last = snap.t
        if not self.active:
            return None
        touching = snap.in_contact.any(axis=1)
        up = self.depth * dt / self.ramp
        down = self.depth * dt / self.back
        self.level = np.where(
            touching, np.minimum(self.level + up, self.depth), np.maximum(self.level - down, 0.0)
        )
        return 1.0 - self.level if self.level.any() else None


class LeverArm(Effect):
    """The accelerometer sits ``r`` (FRD, m) from where the file says: rigid-body kinematics
    from the snapshot's angular acceleration and rates."""

    def __init__(self, r=(-0.022, 0.017, 0.041)):
        self.r = np.asarray(r, dtype=float)

    def imu(self, snap, sample, rng):
        w, wd, r = snap.body_rates, snap.angular_acceleration, self.r
        extra = np.cross(wd, r) + np.cross(w, np.cross(w, r))
        return ImuSample(sample.t, sample.accel + extra, sample.gyro)


class QuadraticRotorDrag(Effect):
    """In-plane drag of each rotor growing with the square of the in-plane airspeed, at its hub
    (so it also pitches the vehicle). Applied at the CM instead, c T |v| v with T ≈ m g is the
    airframe-drag law: the diagnosis named airframe-drag for that version, rightly."""

    def __init__(self, c=0.02):
        self.c = c

    def wrench(self, snap):
        v = quat_rotate_inv(snap.quaternion, snap.velocity)
        v[2] = 0.0
        thrust = NAVI.k_t * snap.rotor_speeds**2  # (4,) N
        forces = -self.c * thrust[:, None] * (np.linalg.norm(v) * v)[None, :]  # (4, 3) FRD
        return forces.sum(axis=0), np.cross(NAVI.rotor_pos, forces).sum(axis=0)


class LinearDrag(Effect):
    """Airframe drag linear in the velocity (a low-Reynolds-number law), N per m/s."""

    def __init__(self, b=0.35):
        self.b = b

    def wrench(self, snap):
        return quat_rotate_inv(snap.quaternion, -self.b * snap.velocity), np.zeros(3)


class PerRotorLag(Effect):
    """Each motor follows its command with its own first-order lag (ESCs not matched)."""

    def __init__(self, taus=(0.03, 0.05, 0.04, 0.06), step=0.005):
        self.a = step / (np.asarray(taus) + step)
        self.omega = None

    def motor_command(self, snap, cmd):
        if self.omega is None:
            self.omega = snap.rotor_speeds.astype(float)
        self.omega = self.omega + self.a * (np.asarray(cmd) - self.omega)
        return self.omega


class BoxcarImu(Effect):
    """The IMU's samples are the mean of the last four (an anti-aliasing filter, 7.5 ms of
    group delay at 200 Hz, and a smoothing the library's pure delay does not have)."""

    def __init__(self, n=4):
        self.buf = []
        self.n = n

    def imu(self, snap, sample, rng):
        self.buf = ([*self.buf, sample])[-self.n :]
        acc = np.mean([s.accel for s in self.buf], axis=0)
        gyr = np.mean([s.gyro for s in self.buf], axis=0)
        return ImuSample(sample.t, acc, gyr)


class SecondOrderEstimateLag(Effect):
    """The attitude estimate lags through two cascaded first-order filters (25 ms each)."""

    def __init__(self, tau=0.025, step=0.005):
        self.a = step / (tau + step)
        self.q1 = self.q2 = None

    def estimate(self, snap, q, rates):
        q = np.asarray(q, dtype=float)
        if self.q1 is None:
            self.q1, self.q2 = q.copy(), q.copy()
        if self.q1 @ q < 0:
            q = -q
        self.q1 = self.q1 + self.a * (q - self.q1)
        self.q1 /= np.linalg.norm(self.q1)
        self.q2 = self.q2 + self.a * (self.q1 - self.q2)
        self.q2 /= np.linalg.norm(self.q2)
        return self.q2, rates


class NonlinearGyro(Effect):
    """The gyroscope reads 7 % high on x and y plus a small cubic term."""

    def imu(self, snap, sample, rng):
        g = sample.gyro
        out = g * np.array([1.07, 1.07, 1.0]) + 0.004 * g**3
        return ImuSample(sample.t, sample.accel, out)


class WeakRotor(Effect):
    """Rotor 2 (port rear) gives 9 % less thrust than the others (a chipped propeller)."""

    def thrust_gain(self, snap):
        return np.array([1.0, 1.0, 0.91, 1.0])


class ExponentialWallEffect(Effect):
    """Rotor thrust rises near the wall as 1 + c exp(−d/λ), d the hub's distance (m)."""

    def __init__(self, c=0.25, lam=0.06, wall_x=1.5):
        self.c, self.lam, self.wall_x = c, lam, wall_x

    def thrust_gain(self, snap):
        hubs_x = [snap.position[0] + quat_rotate(snap.quaternion, r)[0] for r in NAVI.rotor_pos]
        d = np.maximum(self.wall_x - np.array(hubs_x), 0.0)  # the wall is X = 1.5 m
        return 1.0 + self.c * np.exp(-d / self.lam)


class LinearShutoff(Effect):
    """After first contact every rotor winds down linearly to idle over 0.25 s."""

    def motor_command(self, snap, cmd):
        age = _since_contact(snap)
        if age < 0:
            return cmd
        return np.asarray(cmd) * max(0.0, 1.0 - age / 0.25)


class AccelOffset(Effect):
    """The accelerometer reads 0.35 m/s² high on x and 0.25 m/s² low on y."""

    def imu(self, snap, sample, rng):
        return ImuSample(sample.t, sample.accel + np.array([0.35, -0.25, 0.0]), sample.gyro)


class ForwardCm(Effect):
    """The true centre of mass sits 14 mm forward and 6 mm to starboard of the file's."""

    d = np.array([0.014, 0.006, 0.0])

    def plant(self, model):
        return model._replace(
            rotor_pos=np.ascontiguousarray(model.rotor_pos - self.d),
            bumper_centre=np.ascontiguousarray(model.bumper_centre - self.d),
        )

    def imu(self, snap, sample, rng):
        r = -self.d
        w, wd = snap.body_rates, snap.angular_acceleration
        return ImuSample(
            sample.t, sample.accel + np.cross(wd, r) + np.cross(w, np.cross(w, r)), sample.gyro
        )


class StiffContact(Effect):
    """The issue's withheld contact: k × 1.8 and n × 0.72 (between the grid's points)."""

    def plant(self, model):
        return model._replace(k_contact=model.k_contact * 1.8, n_contact=model.n_contact * 0.72)


class SlipperyWall(Effect):
    """μ_C = 0.08 (a glossy wall) instead of the file's."""

    def plant(self, model):
        return model._replace(mu_c=0.08)


class FrameRinging(Effect):
    """Out of the library: a 40 Hz damped ringing of the frame in the accelerometer's x."""

    def imu(self, snap, sample, rng):
        age = _since_contact(snap)
        if age < 0:
            return sample
        ring = 6.0 * math.exp(-age / 0.08) * math.sin(2 * math.pi * 40.0 * age)
        return ImuSample(sample.t, sample.accel + np.array([ring, 0.0, 0.0]), sample.gyro)


class DownwardGust(Effect):
    """Out of the library: a 1.5 N downward gust for 0.3 s, 0.1 s after first contact."""

    def wrench(self, snap):
        age = _since_contact(snap)
        if not 0.1 <= age < 0.4:
            return None
        return quat_rotate_inv(snap.quaternion, np.array([0.0, 0.0, 1.5])), np.zeros(3)


# (label, kind, family or families, factories): kind is "in", "out", "pair", "none"
CASES = [
    ("ramped thrust loss", "in", ("contact-thrust-loss",), [RampedThrustLoss]),
    (
        "thrust loss on intense contacts only",
        "in",
        ("contact-thrust-loss",),
        [lambda: RampedThrustLoss(depth=0.7, min_speed=2.1)],
    ),
    ("3-D accelerometer lever arm", "in", ("imu-position",), [LeverArm]),
    ("quadratic rotor drag", "in", ("rotor-drag",), [QuadraticRotorDrag]),
    ("linear airframe drag", "in", ("airframe-drag",), [LinearDrag]),
    ("per-rotor motor lags", "in", ("motor-dynamics",), [PerRotorLag]),
    ("boxcar IMU filter", "in", ("imu-latency",), [BoxcarImu]),
    ("second-order estimate lag", "in", ("attitude-estimate",), [SecondOrderEstimateLag]),
    ("non-linear gyro scale", "in", ("gyro-scale",), [NonlinearGyro]),
    ("one weak rotor", "in", ("rotor-spread",), [WeakRotor]),
    ("exponential wall effect", "in", ("wall-effect",), [ExponentialWallEffect]),
    ("linear rotor wind-down", "in", ("rotor-shutoff",), [LinearShutoff]),
    ("accelerometer offset", "in", ("accel-bias",), [AccelOffset]),
    ("CM forward and to starboard", "in", ("mass-properties",), [ForwardCm]),
    ("stiff contact k×1.8, n×0.72", "in", ("contact-stiffness",), [StiffContact]),
    ("slippery wall", "in", ("wall-friction",), [SlipperyWall]),
    ("noise only", "none", (), []),
    ("frame ringing", "out", (), [FrameRinging]),
    ("downward gust", "out", (), [DownwardGust]),
    (
        "thrust loss + lever arm",
        "pair",
        ("contact-thrust-loss", "imu-position"),
        [RampedThrustLoss, LeverArm],
    ),
    (
        "rotor drag + gyro scale",
        "pair",
        ("rotor-drag", "gyro-scale"),
        [QuadraticRotorDrag, NonlinearGyro],
    ),
]


def _selected(rep: dict) -> list[str]:
    accepted = [s for s in rep["selection"] if s["accepted"]]
    return accepted[-1]["effects"] if accepted else []


def outcome(kind: str, families: tuple[str, ...], rep: dict) -> tuple[str, bool]:
    """(what happened, whether it is what the issue asks for)."""
    verdict, status = rep["verdict"], rep["status"]
    if kind == "none":
        return status, status == "no effect needed"
    if kind == "out":
        return f"{status}: {verdict}", verdict is None
    if kind == "pair":
        sel = set(_selected(rep)) if verdict else set()
        if sel == set(families):
            return "the pair", True
        if verdict is None:
            return status, status in ("low confidence", "unexplained")
        if verdict in families:
            return f"{'+'.join(sorted(sel))} (one of the pair)", False
        return f"wrong: {verdict}", False
    return (f"{status}: {verdict}", verdict == families[0])


def _answer(rep: dict) -> str:
    """What the diagnosis said, as a confusion-matrix column: the named family (or the pair
    forward selection accepted), else the status."""
    if rep["verdict"] is None:
        return rep["status"]
    return "+".join(_selected(rep)) or rep["verdict"]


def confusion(title: str, rows: list) -> str:
    """Rows: the true family (a pair's two, "none" for noise only, "out: …" outside the
    library); columns: what was named (or the status when nothing was); counts."""
    truth = [
        "+".join(fam) if kind == "pair" else fam[0] if fam else ("none" if kind == "none" else
                                                                  f"out: {label}")
        for label, kind, fam, *_ in rows
    ]  # fmt: skip
    answers = [_answer(r[3]) for r in rows]
    cols = sorted(set(answers), key=lambda c: (c in STATUSES, c))
    lines = [f"\nconfusion matrix, {title}: rows the true family, columns the verdict"]
    width = max(len(t) for t in truth) + 1
    lines.append(" " * width + " | " + " | ".join(cols))
    for t in dict.fromkeys(truth):
        counts = [sum(1 for tt, a in zip(truth, answers, strict=True) if tt == t and a == c)
                  for c in cols]  # fmt: skip
        lines.append(
            f"{t:{width}s} | "
            + " | ".join(f"{n if n else '.':>{len(c)}}" for n, c in zip(counts, cols, strict=True))
        )
    return "\n".join(lines)


def dump(path: str, trials: int, seed: int, rows: list, replica_seed: int = 0) -> None:
    """Every case so far, as JSON (written after each case: a long run can be stopped)."""
    Path(path).write_text(json.dumps(
        {
            "trials": trials,
            "seed": seed,
            "replica_seed": replica_seed,
            "cases": [
                {
                    "label": label,
                    "kind": kind,
                    "families": list(families),
                    "outcome": what,
                    "ok": ok,
                    "gap": rep["where"]["gap"],
                    "combined_z": rep["evidence"]["combined_z"],
                    "subset": rep["evidence"]["subset"],
                    "trial_z": rep["evidence"]["trial_z"],
                    "verdict": rep["verdict"],
                    "status": rep["status"],
                    "selected": _selected(rep),
                    "ranking": [
                        {k: r[k] for k in ("effect", "shrink", "p", "heldout_gap_before",
                                           "heldout_gap_after")}
                        | {"params": {n: v["value"] for n, v in r["params"].items()}}
                        for r in rep["ranking"][:5]
                    ],
                    "warnings": rep["warnings"],
                    "simulations": rep["simulations"],
                    "seconds": rep["elapsed_s"],
                    "explanation": rep["explanation"],
                    "oracle": rep.get("oracle"),
                }
                for label, kind, families, rep, what, ok in rows
            ],
        },
        indent=1,
    ))  # fmt: skip


STATUSES = ("low confidence", "unexplained", "no effect needed")


ORACLE = "truth: "


def oracle(
    folder: Path, label: str, family: str, factories, jobs, cache, replica_seed: int = 0
) -> dict:
    """The diagnosis again with the case's own effects added to the library as one more
    candidate, exactly as the logs were made (``truth: <case>``, one parameter ``on``: 0 the
    nominal model, > 0 the true effects at their true strengths): its held-out shrink and p,
    whether they meet what naming asks, and which other families explain the logs as well
    (``decidable``: it meets it and no family but the withheld one does as well). A case that
    is not decidable is beyond what these logs can show, whatever the library's forms; in one
    that is while the library's family is not named, the shortfall is the library's or the
    method's."""
    name = f"{ORACLE}{label}"

    def build(v, ctx):
        if v["on"] <= 0.0:
            return Change(ctx.vehicle, [])
        return Change(ctx.vehicle, [f() for f in factories])

    register(
        Candidate(
            name,
            LIBRARY[family].subsystem,
            "the benchmark's own effect, as the logs were made",
            (Parameter("on", "", (1.0,), nominal=0.0, bounds=(0.0, 1.0)),),
            build,
        )
    )
    try:
        # the pool's processes fork after the registration, so they know the candidate
        rep, _ = diagnose(folder, jobs=jobs, seed=replica_seed, cache=cache, progress=False)
    finally:
        LIBRARY.pop(name, None)
    rank = next(i for i, r in enumerate(rep["ranking"]) if r["effect"] == name)
    truth = rep["ranking"][rank]
    verdict = rep["verdict"]
    # what naming asks of a candidate (fit.verdict): shrink and p, the p shared by every
    # candidate when the gap is within noise; a rival explaining the logs as well (the
    # library's own family, often) is not a shortfall of the data
    quiet = fit.within_noise(rep["evidence"]["baseline"], rep["evidence"]["combined_z"])
    need = fit.quiet_name_p(len(rep["ranking"])) if quiet else fit.NAME_P

    def named(r: dict) -> bool:
        return fit.meets_naming(r["shrink"], r["p"], need)

    # the families the logs do not tell from the leader: the true form and the withheld family
    # may stand in for each other, any other one leaves the case undecidable between families;
    # the leader counts only where it explains the logs itself (not a 0 % leader of nothing)
    lead = rep["ranking"][0]
    alike = {*([lead["effect"]] if named(lead) else []), *(r["effect"] for r in rep["rivals"])}
    alike -= {name, family}
    meets = named(truth)
    return {
        "shrink": truth["shrink"],
        "p": truth["p"],
        "p_needed": need,
        "rank": rank + 1,
        "status": rep["status"],
        "verdict": "the true form" if verdict == name else verdict,
        "meets": meets,
        "alike": sorted(alike),
        "decidable": meets and not alike,
        "simulations": rep["simulations"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=7, help="the logs' seed [7]")
    ap.add_argument(
        "--replica-seed",
        type=int,
        default=0,
        help="the diagnosis's own seed, its noise replicas' (crp gap --seed) [0]: how much a "
        "verdict owes to that draw",
    )
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--current", action="store_true", help="add the library's own forms")
    ap.add_argument(
        "--oracle",
        action="store_true",
        help="also diagnose each in-library case with its own true effect added (the ceiling)",
    )
    ap.add_argument("--only", help="comma-separated case labels (substrings), run in that order")
    ap.add_argument("--out", help="write every case's outcome and ranking there (JSON)")
    ap.add_argument(
        "--store",
        help="keep logs and re-simulations in this folder and reuse them (one tree's simulator)",
    )
    ap.add_argument(
        "--merge",
        nargs="+",
        metavar="JSON",
        help="print the summary of cases saved by earlier runs' --out (a run split in parts)",
    )
    args = ap.parse_args()
    if args.merge:
        merge(args.merge)
        return
    cases = [(label, kind, fam, facs, None) for label, kind, fam, facs in CASES]
    if args.current:
        cases += [
            (f"library form: {name} {values[0]}", "in", (name,), [], (name, values[0]))
            for name, values in WITHHELD.items()
        ]
    if args.only:
        keys = [k.strip() for k in args.only.split(",")]
        # in the order given (a long run does the cases that matter most first)
        picked = [c for k in keys for c in cases if k in c[0]]
        cases = [c for i, c in enumerate(picked) if c not in picked[:i]]
    cache = DiskCache(Path(args.store) / "resim") if args.store else Cache()
    rows = []
    start = time.perf_counter()
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.store) / "logs" if args.store else Path(tmp)
        for label, kind, families, factories, library_effect in cases:
            folder = _case_folder(root, label, args.trials, args.seed)
            if not (folder / "manifest.toml").exists():
                generate(
                    folder,
                    library_effect,
                    n=args.trials,
                    seed=args.seed,
                    effects=factories or None,
                    jobs=args.jobs,
                )
            t0 = time.perf_counter()
            rep, _ = diagnose(
                folder, jobs=args.jobs, seed=args.replica_seed, cache=cache, progress=False
            )
            what, ok = outcome(kind, families, rep)
            if args.oracle and kind == "in" and factories:
                rep["oracle"] = oracle(
                    folder, label, families[0], factories, args.jobs, cache, args.replica_seed
                )
            rows.append((label, kind, families, rep, what, ok))
            print(_line(label, kind, rep, what, ok, time.perf_counter() - t0), flush=True)
            if args.out:
                dump(args.out, args.trials, args.seed, rows, args.replica_seed)
    elapsed = time.perf_counter() - start
    print(summarize(rows))
    print(
        f"{len(rows)} cases × {args.trials} trials in {elapsed:.0f} s, {cache.misses} "
        f"re-simulations ({cache.hits} from the cache), {os.cpu_count()} cores, load average "
        f"{load0[0]:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    )


def _line(label: str, kind: str, rep: dict, what: str, ok: bool, seconds: float) -> str:
    top = rep["ranking"][0]
    out = (
        f"{'ok ' if ok else 'NO '} {label:42s} [{kind:4s}] gap {rep['where']['gap']:6.2f}"
        f" → {what:38s} top {top['effect']:20s} shrink {100 * top['shrink']:5.1f}% "
        f"p {top['p']:.3g}  sel {'+'.join(_selected(rep)) or '-'}  "
        f"({seconds:.0f} s, {rep['simulations']} sims)"
    )
    lines = [out, *(f"      bound: {w}" for w in rep["warnings"])]
    if rep.get("oracle"):
        o = rep["oracle"]
        lines.append(
            f"      oracle: the true form shrink {100 * o['shrink']:5.1f}% p {o['p']:.3g} "
            f"(naming needs ≥ {100 * fit.NAME_SHRINK:.0f} %, p ≤ {o['p_needed']:.2g}: "
            f"{'met' if o['meets'] else 'not met'}), ranked {o['rank']}, "
            f"the verdict then {o['status']}: {o['verdict']}"
            + (f", {', '.join(o['alike'])} explaining it as well" if o["alike"] else "")
            + f": {'decidable' if o['decidable'] else 'beyond these logs'}"
            f" ({o['simulations']} sims)"
        )
    return "\n".join(lines)


def summarize(rows: list) -> str:
    """The confusion matrices and the issue's scores over ``rows`` (label, kind, families,
    report, outcome, ok)."""
    lines = []
    for title, subset in (
        ("independent forms", [r for r in rows if not r[0].startswith("library form")]),
        ("library forms (--current)", [r for r in rows if r[0].startswith("library form")]),
    ):
        if subset:
            lines.append(confusion(title, subset))
    in_rows = [r for r in rows if r[1] == "in"]
    for title, subset in (
        ("independent forms", [r for r in in_rows if not r[0].startswith("library form")]),
        ("library forms", [r for r in in_rows if r[0].startswith("library form")]),
    ):
        if not subset:
            continue
        named = sum(
            1
            for _, _, fam, rep, _, _ in subset
            if rep["verdict"] == fam[0]
            and rep["ranking"][0]["shrink"] >= 0.5
            and rep["ranking"][0]["p"] <= 0.05
        )
        wrong = sum(1 for _, _, fam, rep, _, _ in subset if rep["verdict"] not in (None, fam[0]))
        lines.append(
            f"\nin-library, {title}: withheld family named (shrink ≥ 50 %, p ≤ 0.05) "
            f"{named}/{len(subset)} ({100 * named / len(subset):.0f} %), another family named "
            f"{wrong}"
        )
        told = [r for r in subset if r[3].get("oracle")]
        if told:
            can = [r for r in told if r[3]["oracle"]["decidable"]]
            got = sum(1 for _, _, fam, rep, _, _ in can if rep["verdict"] == fam[0])
            lines.append(
                f"  decidable (--oracle: the true form meets what naming asks and no other family "
                f"explains the logs as well) {len(can)}/{len(told)}; in those, the withheld "
                f"family named {got}/{len(can)} "
                f"({100 * got / max(len(can), 1):.0f} %)"
            )

    def score(kind):
        sel = [ok for _, k, *_, ok in rows if k == kind]
        return f"{sum(sel)}/{len(sel)}"

    bounds = sum(len(r[3]["warnings"]) for r in rows)
    lines.append(
        f"noise only, 'no effect needed': {score('none')}"
        f"\nout of library, nothing named: {score('out')}"
        f"\npairs, the pair or 'low confidence'/'unexplained': {score('pair')}"
        f"\nfits reported on a bound: {bounds}"
    )
    return "\n".join(lines)


def merge(paths: list[str]) -> None:
    """Print the cases of several ``--out`` files (a run split over cores or machines) as one
    run prints them: each case's line (the last file's, where a case appears twice), the
    confusion matrices and the scores."""
    cases: dict[str, dict] = {}
    for path in paths:
        try:
            data = json.loads(Path(path).read_text())
            for c in data["cases"]:
                cases[c["label"]] = c
        except (OSError, ValueError, KeyError) as exc:
            raise SystemExit(
                f"--merge: {path}: not a file this benchmark's --out wrote ({exc})"
            ) from None
    order = [label for label, *_ in CASES]
    rows = []
    rank = {label: i for i, label in enumerate(order)}
    for c in sorted(cases.values(), key=lambda c: (rank.get(c["label"], len(rank)), c["label"])):
        accepted = [{"effects": c["selected"], "accepted": True}] if c["selected"] else []
        rep = {
            "verdict": c["verdict"],
            "status": c["status"],
            "selection": accepted,
            "ranking": c["ranking"],
            "warnings": c["warnings"],
            "where": {"gap": c["gap"]},
            "simulations": c["simulations"],
            "oracle": c.get("oracle"),
        }
        rows.append((c["label"], c["kind"], tuple(c["families"]), rep, c["outcome"], c["ok"]))
        print(_line(c["label"], c["kind"], rep, c["outcome"], c["ok"], c.get("seconds", 0.0)))
    print(summarize(rows))


if __name__ == "__main__":
    main()
