"""``crp gap LOGDIR``: where the simulation and the logged flights disagree, which effect of the
library explains it, and by how much it shrinks on held-out trials.

Steps (modules of ``sitl.gap``): read the manifest and logs; find each trial's first contact
and pre-impact state (``events``); re-simulate every trial closed-loop with the nominal model,
with sensor-noise replicas (the noise band), and at every grid point of every candidate
(``resim``, in parallel worker processes, memoized); residuals per bin, window and feature
(``residuals``); leave-one-out fits, ranking, forward selection and verdict (``fit``); the
report (``report``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sitl.gap import events, fit, residuals
from sitl.gap import noise as gap_noise
from sitl.gap.candidates import LIBRARY
from sitl.gap.flightlog import SIGNAL_NAMES, SIGNALS, LogError, TrialLog, read_log
from sitl.gap.manifest import Manifest, load_manifest
from sitl.gap.resim import Cache, TrialSetup, resimulate, setup_for
from sitl.runner import Runner, Workers

REPLICAS = 6  # sensor-noise re-simulations per trial for the noise band
REFINE_TOP = 3  # candidates fitted continuously beyond their grid
# A trial's z is its level against its own noise replicas' as a standard normal deviate
# (residuals.predictive_z, the replicas leave-one-out): about N(0, 1) on noise alone.
SUBSET_Z = 3.0  # a trial stands out from noise at this z (p ≈ 0.001 each) ...
SUBSET_MIN = 3  # ... and this many such trials (by chance ≈ C(n, 3)·0.001³) are an effect
Z_CLIP = 3.0  # a trial's z counts at most this much in the trials' combined z
# one sensor's signals stand out when their combined z reaches this, with all signals within
# noise: five sensors are looked at (a one-sided 4 σ for one, ≈ 2·10⁻⁴ for the largest of
# five; docs/gap.md, step 4, has the largest noise-only logs gave)
GROUP_Z = 4.0
# one signal's approach-window mean stands out (a steady offset) at this combined |z|, with all
# signals and every sensor within noise: 15 two-sided tests, Bonferroni at a family-wise 10⁻³,
# 2 · 15 · Φ(−4.0) = 9.5·10⁻⁴ (docs/gap.md, step 4, has what noise-only logs and the
# independent benchmark's offsets read).
STEADY_Z = 4.0


@dataclass
class Trial:
    name: str
    log_path: Path
    log: TrialLog
    t_c: float
    duration: float
    pre: events.PreImpact
    setup: TrialSetup
    al: residuals.Aligned
    real_binned: np.ndarray
    features: dict
    recovery: tuple[float, float] | None
    noise: np.ndarray | None = None  # (bins, 15) variance of a bin-mean residual
    expected: float = 1.0  # E₀: the mean z² noise alone gives (residuals.bin_noise)
    # the nominal noise-free simulation's signals at the real samples, (N, 15)
    nominal: np.ndarray | None = None
    # aligned replica signals minus the noise-free simulation's, (N, 15) each
    deviations: list = field(default_factory=list)
    null_spread: float = math.inf  # standard deviation of the replicas' own gaps
    # each replica's (bins, 15) z² against the other replicas' noise (residuals.replica_z2),
    # and their mean z² over ``columns``: the noise-alone distribution of this trial's level
    null_z2: list = field(default_factory=list)
    null_levels: list = field(default_factory=list)
    # the signals the gap is taken over (all; or one sensor's, residuals.GROUPS, when only it
    # stands out from noise)
    columns: list[int] | slice = field(default_factory=lambda: slice(None))
    # the steady-offset rule's view (``_steady_rule``): the whole flight's (alignment, binned
    # real signals, bin noise), whose mean z² is added to the approach view's in ``_gap``
    whole: tuple | None = None


def _resim_task(task) -> TrialLog:
    setup, chosen, seed = task
    return resimulate(setup, chosen, seed)


def _prepare_worker() -> None:
    """The compiled kernel loaded once before the workers fork (sitl.runner.Runner's prepare):
    every worker starts with it instead of loading it for itself."""
    from sitl.server.server import _warm_kernel
    from sitl.simulator import Wall
    from sitl.vehicle import load_vehicle

    _warm_kernel(load_vehicle("navi"), Wall.thesis())


class Resimulations:
    """Re-simulations through a cache, on the study runner's workers (:mod:`sitl.runner`).

    An effect at its family's nominal values is no change (every library family's nominal point
    flies bit for bit as the vehicle without it: ``tests/test_gap_speed.py``), so it is left
    out of the task and its key: every family's nominal grid point, and on top of a selection
    the selection alone, is the one shared re-simulation."""

    def __init__(self, workers: Workers, cache: Cache | None, progress: bool):
        self.runner = Runner(workers, progress, prepare=_prepare_worker)
        self.cache = cache if cache is not None else Cache()
        self.simulated = 0
        self.by_stage: dict[str, int] = {}  # re-simulations per ``desc`` of :meth:`run`
        self._nominal: dict[tuple[str, str], dict[str, float]] = {}

    def __enter__(self) -> Resimulations:
        return self

    def __exit__(self, *exc) -> None:
        self.runner.close()

    def _at_nominal(self, vehicle: str, name: str, values: dict[str, float]) -> bool:
        from sitl.vehicle import load_vehicle

        if name not in LIBRARY:
            return False
        key = (vehicle, name)
        if key not in self._nominal:
            self._nominal[key] = LIBRARY[name].nominal(load_vehicle(vehicle))
        return dict(values) == self._nominal[key]

    def canonical(self, task: tuple) -> tuple:
        """The task with every effect at its nominal values left out."""
        setup, chosen, seed = task
        kept = tuple((n, v) for n, v in chosen if not self._at_nominal(setup.vehicle, n, v))
        return setup, kept, seed

    def run(self, tasks: list[tuple], desc: str) -> list[TrialLog]:
        tasks = [self.canonical(t) for t in tasks]
        keys = [setup.key(chosen, seed) for setup, chosen, seed in tasks]
        out: list[TrialLog | None] = [self.cache.get(k) for k in keys]
        todo = [i for i, log in enumerate(out) if log is None]
        # a point asked twice in one call flies once
        first: dict[str, int] = {}
        for i in todo:
            first.setdefault(keys[i], i)
        unique = sorted(first.values())
        if unique:
            results = self.runner.map(_resim_task, [tasks[i] for i in unique], desc, unit="sim",
                                      leave=False)  # fmt: skip
            done = {keys[i]: log for i, log in zip(unique, results, strict=True)}
            for k, log in done.items():
                self.cache.put(k, log)
            for i in todo:
                out[i] = done[keys[i]]
            self.simulated += len(unique)
            label = desc.removesuffix(" fit")
            stage = "fits" if desc.endswith(" fit") else ("screen" if label in LIBRARY else desc)
            self.by_stage[stage] = self.by_stage.get(stage, 0) + len(unique)
        return out  # type: ignore[return-value]


# ----- trials --------------------------------------------------------------------------------
def load_trials(m: Manifest) -> list[Trial]:
    """Read every log of the manifest and reconstruct its first contact and set-up."""
    trials, problems = [], []
    for entry in m.trials:
        try:
            log = read_log(entry.log, entry.name)
        except (LogError, ValueError) as exc:
            problems.append(str(exc))
            continue
        t_c, dur = events.first_contact(log, after=float(log.imu_t[0]) + 0.02)
        if not math.isfinite(t_c):
            problems.append(
                f"{entry.log}: no accelerometer spike above 1 g (no wall contact to align on)"
            )
            continue
        if log.pos_t[-1] < t_c + 0.1:
            problems.append(
                f"{entry.log}: motion capture ends {log.pos_t[-1] - t_c:.2f} s after "
                "first contact; need at least 0.1 s"
            )
            continue
        pre = events.pre_impact(log, t_c, m.wall_normal)
        setup = setup_for(entry.name, log, t_c, m, entry)
        t_end = min(t_c + m.after_contact, float(log.imu_t[-1]))
        al = residuals.align(log, t_c, setup.t0, t_end)
        feats = events.features(log, t_c, dur, m.wall_normal)
        recovery = None
        if math.isfinite(feats["time to detection"]) and math.isfinite(feats["recovery time"]):
            recovery = (feats["time to detection"] * 1e-3, feats["recovery time"] * 1e-3)
        trials.append(
            Trial(
                entry.name,
                entry.log,
                log,
                t_c,
                dur,
                pre,
                setup,
                al,
                residuals.bin_means(al, al.real),
                feats,
                recovery,
            )
        )
    if problems:
        raise LogError("\n".join(problems))
    if len(trials) < 3:
        raise LogError(f"{m.path}: {len(trials)} usable trials; leave-one-out needs at least 3")
    return trials


def _aligned(trial: Trial, sim: TrialLog) -> tuple[np.ndarray, float]:
    t_c, _ = events.first_contact(sim, after=trial.setup.t0 + 0.02)
    return residuals.sim_on(trial.al, sim, t_c), t_c


def _views(trial: Trial, sim: TrialLog) -> tuple[np.ndarray, np.ndarray | None]:
    """``sim``'s signals at the trial's samples, and in the steady rule's view at the whole
    flight's too (else None), from one alignment."""
    s, t_c = _aligned(trial, sim)
    whole = residuals.sim_on(trial.whole[0], sim, t_c) if trial.whole is not None else None
    return s, whole


def _gap(trial: Trial, sim: TrialLog) -> float:
    return _gap_on(trial, *_views(trial, sim))


def _gap_on(trial: Trial, s: np.ndarray, whole: np.ndarray | None = None) -> float:
    """The trial's gap of simulated signals ``s`` at its samples (``whole``: at the whole
    flight's samples, in the steady rule's view, whose gap is added; its E₀ is in
    ``trial.expected``)."""
    c = trial.columns
    gap = residuals.trial_gap(
        residuals.bin_means(trial.al, s)[:, c],
        trial.real_binned[:, c],
        trial.noise[:, c],
        trial.expected,
    )
    if trial.whole is not None:
        al, real_binned, noise = trial.whole
        gap += residuals.trial_gap(residuals.bin_means(al, whole), real_binned, noise, 0.0)
    return gap


def _scored(trial: Trial, sim: TrialLog) -> tuple[float, np.ndarray]:
    """The trial's gap of ``sim`` and the (bins, signals) residuals in noise units whose mean
    square (less E₀) is its first term: what the least-squares fit (``fit.optimize``) fits."""
    s, whole = _views(trial, sim)
    c = trial.columns
    z = (trial.real_binned[:, c] - residuals.bin_means(trial.al, s)[:, c]) / np.sqrt(
        trial.noise[:, c]
    )
    return _gap_on(trial, s, whole), z


def replica_seeds(seed: int, trial: int, replicas: int) -> list[int]:
    """The noise seeds of trial number ``trial``'s ``replicas`` replicas: each replica of each
    trial its own (sensor noise and start draw), so that the trials' evidence against their
    replicas is independent from trial to trial (Stouffer's sum assumes it), and none is a
    small integer a log's own noise may have been drawn from."""
    return [int(x) for x in np.random.SeedSequence([seed, trial]).generate_state(replicas)]


# ----- the diagnosis ---------------------------------------------------------------------------
def diagnose(
    folder: str | Path,
    jobs: int | None = None,
    seed: int = 0,
    replicas: int = REPLICAS,
    effects: list[str] | None = None,
    cache: Cache | None = None,
    progress: bool = True,
    forward: bool = True,
    scheduler=None,
) -> tuple[dict, dict]:
    """The report (``report.json``'s content) and the plotted series of a trial folder.

    ``effects``: library names to try [all]; ``seed``: the noise replicas' seeds come from it
    (:func:`replica_seeds`, recorded per trial in the report); ``cache`` may be shared between
    calls; the re-simulations run on ``jobs`` local processes or the Dask cluster at ``scheduler``.
    """
    start = time.perf_counter()
    gap_noise.check_replicas(replicas)
    m = load_manifest(folder)
    names = effects or list(LIBRARY)
    unknown = [n for n in names if n not in LIBRARY]
    if unknown:
        raise ValueError(f"unknown effect(s) {', '.join(unknown)} (crp gap effects lists them)")
    trials = load_trials(m)
    seeds = {t.name: replica_seeds(seed, i, replicas) for i, t in enumerate(trials)}
    from sitl.vehicle import load_vehicle

    vehicle = load_vehicle(m.vehicle)
    with Resimulations(Workers(jobs, scheduler), cache, progress) as runner:
        # nominal model, noise-free, and its sensor-noise replicas
        tasks = [(t.setup, (), None) for t in trials]
        tasks += [(t.setup, (), s) for t in trials for s in seeds[t.name]]
        logs = runner.run(tasks, "nominal + noise replicas")
        n = len(trials)
        nominal = logs[:n]
        reps = [logs[n + i * replicas : n + (i + 1) * replicas] for i in range(n)]
        # the noise model checked before anything is measured against it (sitl.gap.noise)
        windows = [gap_noise.quiet_window(t.setup, t.t_c) for t in trials]
        noise = gap_noise.measure(windows, [t.log for t in trials], reps)
        scale = (noise["used"]["accel"], noise["used"]["gyro"])
        if scale != (1.0, 1.0):
            for t in trials:
                t.setup = replace(t.setup, noise_scale=scale)
            reps = runner.run([(t.setup, (), s) for t in trials for s in seeds[t.name]],
                              "noise replicas at the measured levels")  # fmt: skip
            reps = [reps[i * replicas : (i + 1) * replicas] for i in range(n)]
            after = gap_noise.measure(windows, [t.log for t in trials], reps)
            noise["after"] = {s: after["sensors"][s] for s in gap_noise.SENSORS}
        for i, t in enumerate(trials):
            t.nominal = _aligned(t, nominal[i])[0]
            t.deviations = [_aligned(t, r)[0] - t.nominal for r in reps[i]]
            t.noise, t.expected = residuals.bin_noise(t.al, t.deviations)
            t.null_z2 = residuals.replica_z2(t.al, t.deviations)
            t.null_levels = residuals.replica_levels(t.null_z2)
            t.null_spread = residuals.null_spread(t.null_levels)
        before = np.array([_gap(t, s) for t, s in zip(trials, nominal, strict=True)])
        baseline = residuals.systematic(before)
        evidence = _per_trial_evidence(trials, before, baseline)
        groups = _group_evidence(trials, nominal)
        evidence["group_z"] = groups
        evidence["signals"] = "all"
        loudest = max(groups, key=groups.get)
        if (
            fit.within_noise(baseline, evidence["combined_z"])
            and not evidence["subset"]
            and groups[loudest] >= GROUP_Z
        ):
            # all signals together are within noise, but one sensor's stand out: the effect is
            # seen by that sensor alone; the gap (fits, shrink, verdict) is taken over its signals
            _restrict(trials, residuals.GROUPS[loudest])
            before = np.array([_gap(t, s) for t, s in zip(trials, nominal, strict=True)])
            baseline = residuals.systematic(before)
            evidence = _per_trial_evidence(trials, before, baseline) | {
                "group_z": groups,
                "signals": loudest,
            }
            note = (
                f"all signals together are within noise, but the {loudest}'s stand out "
                f"(combined z {groups[loudest]:.1f} ≥ {GROUP_Z:g}): the gap is taken over them"
            )
            evidence["explanation"] = "; ".join(x for x in (note, evidence["explanation"]) if x)
        full = None
        if (
            evidence["signals"] == "all"
            and fit.within_noise(baseline, evidence["combined_z"])
            and not evidence["subset"]
        ):
            steady = _steady_evidence(trials)
            evidence["steady_z"] = steady
            full, before, baseline, evidence = _steady_rule(
                trials, nominal, steady, evidence, before, baseline
            )
        # the fits run on the trials the effect acts in: all, or the subset that stands out
        fit_trials = [trials[i] for i in evidence["fitted_on"]]
        fit_baseline = residuals.systematic(before[evidence["fitted_on"]])

        # every candidate at every grid point
        fits: dict[str, fit.Fit] = {}
        searches: dict[str, fit.Search] = {}
        for name in names:
            fits[name] = _fit_candidate(runner, fit_trials, vehicle, name, chosen=[])
        # the leaders, fitted continuously and scored held-out by re-simulation
        for f in sorted(fits.values(), key=lambda f: f.heldout_after)[:REFINE_TOP]:
            fits[f.effect], searches[f.effect] = _optimize(runner, fit_trials, vehicle, f, [])
        ranking = sorted(fits.values(), key=lambda f: f.heldout_after)
        ranked = [_ranked(f, vehicle, searches.get(f.effect)) for f in ranking]

        selection, selected, chosen = _forward(
            runner, fit_trials, vehicle, ranking, fit_baseline, forward
        )
        remainder = None
        if forward and chosen and evidence["signals"] == "all":
            remainder = _sensor_remainder(runner, fit_trials, vehicle, chosen, names)
            if remainder is not None:
                selection.append(remainder["step"])
                if remainder["step"]["accepted"]:
                    selected = [*selected, remainder["step"]["effects"][-1]]
        rival = fit.rivals(ranking, selected)
        effect, status, explanation = fit.verdict(
            fit_baseline, ranked, selected, evidence["combined_z"], rival
        )
        if remainder is not None:
            evidence["remainder_group_z"] = remainder["group_z"]
            if effect is not None and not remainder["step"]["accepted"]:
                # said, not acted on: a single effect fitted a little off leaves such a
                # remainder too (docs/gap.md, step 4)
                explanation = (
                    f"{explanation}; after it the {remainder['signals']}'s remainder still stands "
                    f"out from noise (combined z {remainder['group_z'][remainder['signals']]:.1f}"
                    f" ≥ {GROUP_Z:g}) and no candidate explains it: the fit is a little off, or "
                    "another effect acts too"
                )
        if evidence["subset"]:
            explanation = f"{evidence['explanation']}; {explanation}"
        elif evidence["explanation"]:
            explanation = f"{explanation} ({evidence['explanation']})"
        if full is not None:
            _restore(trials, full)  # the report's windows and plots are the whole flight's
        warnings = _warnings(ranked[:REFINE_TOP], effect)
        after_effect = effect or (ranked[0]["effect"] if ranked else None)
        after_logs = None
        if after_effect is not None and after_effect in fits:
            f = fits[after_effect]
            chosen = [(after_effect, f.best_values)]
            after_logs = runner.run([(t.setup, chosen, None) for t in trials], "fitted")
        where = _where(trials, nominal, after_logs, m, effect, baseline)
        series = _series(trials, after_logs)
        simulated = runner.simulated
        by_stage = dict(runner.by_stage)
        hits = runner.cache.hits
    report = {
        "mode": "logs",
        "manifest": str(m.path),
        "vehicle": vehicle.name,
        "n_trials": len(trials),
        "folds": "leave-one-out",
        "seeds": {
            "noise_replicas": seeds,
            "trial_logs": {t.name: e.seed for t, e in zip(trials, m.trials, strict=False)},
        },
        "elapsed_s": time.perf_counter() - start,
        "simulations": simulated,
        "simulations_by_stage": by_stage,
        "cache_hits": hits,
        "trials": [
            {
                "name": t.name,
                "log": str(t.log_path),
                "t_contact": t.t_c,
                "speed": t.pre.speed,
                "zeta_deg": t.pre.zeta_deg,
                "psi_deg": t.pre.psi_deg,
                "heldout_gap_nominal": float(g),
            }
            for t, g in zip(trials, before, strict=True)
        ],
        "where": where,
        "evidence": {k: v for k, v in evidence.items() if k != "explanation"},
        "ranking": ranked,
        "warnings": warnings,
        "selection": selection,
        "rivals": rival,
        "verdict": effect,
        "status": status,
        "explanation": explanation,
        "seed": seed,
        "replicas": replicas,
        "noise": noise,
        "model": {"effects": _model_effects(ranked, selection, effect)},
    }
    return report, series


def _fit_candidate(
    runner: Resimulations, trials: list[Trial], vehicle, name: str, chosen: list
) -> fit.Fit:
    """The candidate screened on its start grid, in two stages: first the points of
    :func:`_first_points` (about half), and the rest only when those leave it hopeful (the
    folds' held-out shrink on them at least ``fit.HOPELESS_SHRINK``); a hopeless candidate's
    fit is that of the first points."""
    cand = LIBRARY[name]
    grid = cand.grid(vehicle)
    nominal = grid.index(cand.nominal(vehicle))
    n = len(trials)

    def gaps_at(points: list[dict]) -> np.ndarray:
        tasks = [(t.setup, [*chosen, (name, pt)], None) for pt in points for t in trials]
        logs = runner.run(tasks, name)
        return np.array([[_gap(t, logs[g * n + j]) for j, t in enumerate(trials)]
                         for g in range(len(points))])  # fmt: skip

    first = _first_points(cand, vehicle, grid, nominal)
    sub, early = [grid[k] for k in first], gaps_at([grid[k] for k in first])
    screen = fit.leave_one_out(name, sub, early, first.index(nominal))
    if screen.shrink < fit.HOPELESS_SHRINK and cand.design == "star":
        # before a star is given up, its axes' optima combined (from these points): the one
        # point near an effect that moves several parameters at once
        point = _star_combination(cand, vehicle, sub, early, first.index(nominal))
        if point is not None and point not in sub:
            sub, early = [*sub, point], np.vstack([early, gaps_at([point])])
            screen = fit.leave_one_out(name, sub, early, first.index(nominal))
    if screen.shrink < fit.HOPELESS_SHRINK:
        screen.screen_stopped = True
        return screen
    # hopeful: the whole grid, and the fit on it, as without the first stage
    rest = [k for k in range(len(grid)) if k not in first]
    gaps = np.empty((len(grid), n))
    gaps[first] = early[: len(first)]  # a star's combined point, if tried, comes again below
    if rest:
        gaps[rest] = gaps_at([grid[k] for k in rest])
    if cand.design == "star":
        # the star tries each parameter alone; an effect that is a combination of them (one
        # weak rotor is a roll, a pitch and a diagonal spread at once) is near none of its
        # points: the axes' own optima, combined, are one more point
        point = _star_combination(cand, vehicle, grid, gaps, nominal)
        if point is not None and point not in grid:
            grid = [*grid, point]
            gaps = np.vstack([gaps, gaps_at([point])])
    return fit.leave_one_out(name, grid, gaps, nominal)


def _first_points(cand, vehicle, grid: list[dict], nominal: int) -> list[int]:
    """The grid points screened first: the nominal point, a star's centre, and every other
    value of each parameter's grid with both ends (the span, at half the resolution)."""
    keep = {nominal}
    for p in cand.parameters:
        axis = p.grid_for(vehicle)
        coarse = {*axis[::2], axis[-1]}
        if cand.design == "product" and len(cand.parameters) == 1:
            keep |= {k for k, pt in enumerate(grid) if pt[p.name] in coarse}
        elif cand.design == "star":
            centre = {q.name: q.centre_value(vehicle) for q in cand.parameters}
            keep |= {k for k, pt in enumerate(grid)
                     if all(pt[q.name] == centre[q.name] for q in cand.parameters if q is not p)
                     and pt[p.name] in coarse}  # fmt: skip
    if cand.design == "product" and len(cand.parameters) > 1:
        return list(range(len(grid)))  # a product of several: screened whole
    return sorted(keep)


def _star_combination(cand, vehicle, grid: list[dict], gaps: np.ndarray, nominal: int):
    """Each parameter's optimum along its axis of the star (the vertex of the parabola through
    the best axis point and its neighbours, kept between them), all at once; None when that
    is the centre. The parabolas are fitted to the trials' gaps relative to their nominal ones
    (floored at 1), not to the fits' log loss: near its minimum a gap is quadratic in the
    parameters, its log is not."""
    g = np.where(np.isfinite(gaps), gaps, np.inf)
    loss = (g / np.maximum(gaps[nominal], 1.0)[None, :]).sum(axis=1)
    centre = {p.name: p.centre_value(vehicle) for p in cand.parameters}
    point = dict(centre)
    for p in cand.parameters:
        axis = sorted(
            (g[p.name], float(loss[i]))
            for i, g in enumerate(grid)
            if all(g[q.name] == centre[q.name] for q in cand.parameters if q is not p)
        )
        if len(axis) < 2 or not all(math.isfinite(v) for _, v in axis):
            continue
        # ties go to the centre: a parameter moves only where its axis does better
        k = min(range(len(axis)), key=lambda i: (axis[i][1], abs(axis[i][0] - centre[p.name])))
        x = axis[k][0]
        if 0 < k < len(axis) - 1:
            (x0, y0), (x1, y1), (x2, y2) = axis[k - 1 : k + 2]
            den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
            if den != 0.0:
                num = (x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)
                x = float(np.clip(x1 - 0.5 * num / den, x0, x2))
        point[p.name] = x
    return None if point == centre else point


# evaluations per search box of the continuous fit: a few per parameter
def _budget(n_params: int) -> int:
    return 6 + 4 * n_params


def _optimize(
    runner: Resimulations, trials: list[Trial], vehicle, f: fit.Fit, chosen: list
) -> tuple[fit.Fit, fit.Search]:
    """The candidate fitted continuously from its best grid point (``fit.optimize``), every
    evaluation a re-simulation of every trial."""
    cand = LIBRARY[f.effect]

    def evaluate(values: dict[str, float]) -> fit.Evaluation:
        logs = runner.run(
            [(t.setup, [*chosen, (f.effect, values)], None) for t in trials], f.effect + " fit"
        )
        scored = [_scored(t, log) for t, log in zip(trials, logs, strict=True)]
        return np.array([g for g, _ in scored]), [z for _, z in scored]

    n = len(cand.parameters)
    return fit.optimize(
        f, evaluate, cand.limits(vehicle), _budget(n), [t.al.bin_start for t in trials]
    )


def _ranked(f: fit.Fit, vehicle, search: fit.Search | None) -> dict:
    cand = LIBRARY[f.effect]
    limits = cand.limits(vehicle)
    params = {}
    for p in cand.parameters:
        nominal = p.nominal_value(vehicle)
        value = f.best_values[p.name]
        folds = [v[p.name] for v in f.fold_values]
        box = search.box[p.name] if search else (min(p.grid_for(vehicle)), max(p.grid_for(vehicle)))
        params[p.name] = {
            "value": value,
            "std": fit.jackknife(folds),
            "folds": [min(folds), max(folds)],
            "unit": p.unit,
            "nominal": nominal,
            "bounds": list(limits[p.name]),
            "searched": list(box),
            # on a physical bound (the fit may want to go beyond what the bounds allow), or,
            # for a candidate fitted on its grid only, on the grid's edge
            "at_bound": fit.at_bound(value, limits[p.name], nominal)
            if search
            else fit.at_bound(value, box, nominal),
            "folds_at_bound": sum(
                fit.at_bound(x, limits[p.name] if search else box, nominal) is not None
                for x in folds
            ),
            "widened": bool(search and p.name in search.widened),
        }
    return {
        "effect": f.effect,
        "subsystem": cand.subsystem,
        "description": cand.description,
        "params": params,
        "heldout_gap_before": f.heldout_before,
        "heldout_gap_after": f.heldout_after,
        "shrink": f.shrink,
        "improved_trials": f.improved,
        "n": len(f.after),
        "sign_p": f.sign_p,
        "p": f.p,
        "test": "one-sided Wilcoxon signed-rank on the held-out improvement",
        "confidence": fit.confidence(f),
        "fold_values": f.fold_values,
        "refined": f.refined,
        "fit": (
            {
                "method": "least squares (scipy.optimize, trf), bounded, from the best grid point",
                "evaluations": search.evaluations,
                "converged": search.converged,
                # hopeless after the first stage (fit.HOPELESS_SHRINK): the later ones not run
                "stopped_early": search.stopped_early,
            }
            if search
            else {
                "method": "grid only (not among the leaders)",
                # hopeless on the screen's first points: the rest of the grid not flown
                "screen_stopped": f.screen_stopped,
            }
        ),
    }


def _warnings(ranked: list[dict], effect: str | None) -> list[str]:
    """One line per fitted value on a bound (or, unrefined, on its grid's edge)."""
    out = []
    for r in ranked:
        if r["confidence"] == "none" and r["effect"] != effect:
            continue
        for name, p in r["params"].items():
            if p["at_bound"] is None and not p["folds_at_bound"]:
                continue
            lo, hi = p["bounds"] if r["refined"] else p["searched"]
            where = "physical bound" if r["refined"] else "grid edge (not refined)"
            side = p["at_bound"] or "a bound in some folds"
            out.append(
                f"{r['effect']}: {name} = {p['value']:.4g} {p['unit']} is on its {side} "
                f"{where} [{lo:g}, {hi:g}] ({p['folds_at_bound']}/{r['n']} folds on a bound): "
                "the data may want a value the bounds exclude, or another effect"
            )
    return out


def _group_evidence(trials: list[Trial], nominal: list[TrialLog]) -> dict[str, float]:
    """Per sensor (residuals.GROUPS): the trials' combined z (Stouffer, each trial's gap over
    its signals against its own replicas' spread, clipped at ±Z_CLIP)."""
    z: dict[str, list[float]] = {name: [] for name in residuals.GROUPS}
    for t, sim in zip(trials, nominal, strict=True):
        if len(t.deviations) < 2:
            continue
        if not t.null_z2:
            t.null_z2 = residuals.replica_z2(t.al, t.deviations)
        s, _ = _aligned(t, sim)
        data = residuals.noise_z2(residuals.bin_means(t.al, s), t.real_binned, t.noise)
        for name, cols in residuals.GROUPS.items():
            c = list(cols)
            levels = residuals.replica_levels(t.null_z2, c)
            z[name].append(residuals.predictive_z(float(np.nanmean(data[:, c])), levels))
    out = {}
    for name, zs in z.items():
        zc = np.clip(zs, -Z_CLIP, Z_CLIP)
        out[name] = float(np.sum(zc) / math.sqrt(len(zc))) if len(zc) else 0.0
    return out


def _restrict(trials: list[Trial], cols: tuple[int, ...]) -> None:
    """Take every trial's gap over ``cols`` only: its E₀ and null spread from its replicas on
    those signals."""
    for t in trials:
        if not t.null_z2:
            t.null_z2 = residuals.replica_z2(t.al, t.deviations)
        levels = residuals.replica_levels(t.null_z2, list(cols))
        t.columns = list(cols)
        t.null_levels = levels
        t.expected = float(np.median(levels))
        t.null_spread = residuals.null_spread(levels)


def _steady_evidence(trials: list[Trial]) -> dict[str, float]:
    """Per signal: the trials' combined z of the approach-window mean residual
    (``residuals.steady_z`` per trial, clipped at ±Z_CLIP, Stouffer), signed."""
    zs = np.array([residuals.steady_z(t.al, t.nominal, t.deviations) for t in trials])
    combined = np.clip(zs, -Z_CLIP, Z_CLIP).sum(axis=0) / math.sqrt(len(trials))
    return {name: float(z) for name, z in zip(SIGNAL_NAMES, combined, strict=True)}


_VIEW = ("al", "real_binned", "nominal", "deviations", "noise", "expected", "null_z2", "whole")
_GAP = ("columns", "null_levels", "null_spread")


def _steady_rule(
    trials: list[Trial],
    nominal: list[TrialLog],
    steady: dict[str, float],
    evidence: dict,
    before: np.ndarray,
    baseline: float,
) -> tuple[list | None, np.ndarray, float, dict]:
    """When one signal's approach-window mean stands out (|combined z| ≥ STEADY_Z) while the
    bins, the trials and every sensor are within noise, a steady offset: the gap is taken over
    the approach window as one bin (``residuals.approach_view``) and that signal's sensor
    (``residuals.GROUPS``), plus the whole flight's gap as before (all bins and signals), so
    that the fits, the selection and the verdict judge what explains the offset without
    spoiling the rest of the flight. The second term is what tells apart effects the steady
    approach cannot: an IMU tilted by (φ, θ) reads gravity as an offset (g·θ, −g·φ) just as a
    bias does, but it also turns the contact's 90 m/s² spike (on the benchmark's offset, the
    misalignment that removes the approach offset leaves the whole flight at 0.77 σ, the bias
    at 0.00). Returns the trials' whole-flight state (for :func:`_restore`; None when nothing
    stands out), the nominal gaps, the baseline and the evidence to go on with (``before``,
    ``baseline`` and ``evidence`` as given when nothing stands out)."""
    loudest = max(steady, key=lambda k: abs(steady[k]))
    if abs(steady[loudest]) < STEADY_Z:
        return None, before, baseline, evidence
    group = next(g for g, cols in residuals.GROUPS.items() if SIGNAL_NAMES.index(loudest) in cols)
    full = [{a: getattr(t, a) for a in _VIEW + _GAP} for t in trials]
    for t in trials:
        _steady_view(t, residuals.GROUPS[group])
    before = np.array([_gap(t, s) for t, s in zip(trials, nominal, strict=True)])
    baseline = residuals.systematic(before)
    out = _per_trial_evidence(trials, before, baseline) | {
        "group_z": evidence["group_z"],
        "steady_z": steady,
        "signals": f"{group} (approach mean)",
    }
    note = (
        f"the bins, the trials and every sensor are within noise, but the approach-window mean "
        f"of {loudest} stands out (combined z {steady[loudest]:+.1f}, |z| ≥ {STEADY_Z:g}): a "
        f"steady offset; the gap is taken over the {group}'s approach means and the whole "
        "flight"
    )
    out["explanation"] = "; ".join(x for x in (note, out["explanation"]) if x)
    return full, before, baseline, out


def _steady_view(t: Trial, cols: tuple[int, ...]) -> None:
    """The trial seen as the steady rule sees it: the approach as one bin over ``cols``
    (:func:`_approach_only`) plus the whole flight over every signal (``t.whole``), E₀ and the
    null spread those of the sum (each replica's approach level plus its whole-flight one).
    The continuous fit's least squares (``_scored``) then sees the approach means alone, the
    residuals an offset's parameters are read from; the whole flight enters through the gaps
    that its best point and the folds are chosen by."""
    if not t.null_z2:
        t.null_z2 = residuals.replica_z2(t.al, t.deviations)
    whole_levels = residuals.replica_levels(t.null_z2)
    t.whole = (t.al, t.real_binned, t.noise)
    _approach_only(t)
    levels = np.add(residuals.replica_levels(t.null_z2, list(cols)), whole_levels).tolist()
    t.columns, t.null_levels = list(cols), levels
    t.expected = float(np.median(levels))
    t.null_spread = residuals.null_spread(levels)


def _approach_only(t: Trial) -> None:
    """Swap the trial's alignment, real and nominal signals and replica deviations for their
    approach samples as one bin (``residuals.approach_view``), with the noise, E₀ and the
    replicas' z² re-derived there: ``_gap`` then scores a simulation's approach means (and,
    with ``t.whole`` set, the whole flight's bins besides)."""
    mask = residuals.approach_mask(t.al)
    t.al = residuals.approach_view(t.al)
    t.real_binned = residuals.bin_means(t.al, t.al.real)
    t.nominal = t.nominal[mask]
    t.deviations = [d[mask] for d in t.deviations]
    t.noise, t.expected = residuals.bin_noise(t.al, t.deviations)
    t.null_z2 = residuals.replica_z2(t.al, t.deviations)


def _restore(trials: list[Trial], full: list[dict]) -> None:
    for t, state in zip(trials, full, strict=True):
        for a, v in state.items():
            setattr(t, a, v)


def _per_trial_evidence(trials: list[Trial], gaps: np.ndarray, baseline: float) -> dict:
    """Which trials stand out from noise, each against its own noise replicas: a trial's mean z²
    against its replicas' own (``residuals.predictive_z``: a standard normal deviate on noise
    alone). When the median trial
    is within noise but at least SUBSET_MIN trials stand out by SUBSET_Z, the effect acts in a
    subset of the trials: the fits run on those."""
    z = np.array(
        [
            residuals.predictive_z(g + t.expected, t.null_levels) if math.isfinite(g) else 0.0
            for t, g in zip(trials, gaps, strict=True)
        ]
    )
    out = (z >= SUBSET_Z) & (gaps >= fit.NOISE_GAP**2)
    standing = [t.name for t, o in zip(trials, out, strict=True) if o]
    # Stouffer's combination of the trials' z, each clipped at ±Z_CLIP: the trials together,
    # against noise alone, without one trial that diverged (a detector fired on a noise spike)
    # deciding it for the others
    zc = np.clip(z, -Z_CLIP, Z_CLIP)
    combined = float(np.sum(zc) / math.sqrt(len(z))) if len(z) else 0.0
    quiet = fit.within_noise(baseline, combined)
    subset = quiet and len(standing) >= SUBSET_MIN
    fitted_on = [i for i, o in enumerate(out) if o] if subset else list(range(len(trials)))
    if subset:
        combined = float(np.sum(zc[fitted_on]) / math.sqrt(len(fitted_on)))
    explanation = ""
    if subset:
        explanation = (
            f"the median trial is within noise, but {len(standing)} of {len(trials)} trials "
            f"({', '.join(standing)}) stand out from their noise replicas (z ≥ {SUBSET_Z:g}): "
            "an effect acting in these trials, fitted on them alone"
        )
    elif standing and quiet:
        explanation = (
            f"{', '.join(standing)} stand{'s' if len(standing) == 1 else ''} out by ≥ "
            f"{SUBSET_Z:g} against noise; fewer than {SUBSET_MIN} trials, too few to fit an "
            "effect on"
        )
    return {
        "baseline": baseline,
        "trial_z": z.tolist(),
        "combined_z": combined,
        "standing_out": standing,
        "subset": subset,
        "fitted_on": fitted_on,
        "explanation": explanation,
    }


def _forward(
    runner, trials, vehicle, ranking: list[fit.Fit], baseline: float, enabled: bool
) -> tuple[list[dict], list[str]]:
    """Forward selection: add the best effect while it earns its place on held-out data (its
    fold fits shrink the remaining held-out gap by ADD_SHRINK, improving trials consistently),
    until the gap is within noise (its size, or the trials' combined z against their noise
    replicas, as for the nominal model) or MAX_EFFECTS are in. Effects already chosen stay at their
    all-trial fit."""
    if not ranking or fit.confidence(ranking[0]) == "none":
        return [], [], []
    first = ranking[0]
    chosen = [(first.effect, first.best_values)]
    selected = [first.effect]
    steps = [
        {
            "effects": list(selected),
            "heldout_gap": first.heldout_after,
            "shrink": first.shrink,
            "accepted": True,
        }
    ]
    current = first.heldout_after
    pool = [f.effect for f in ranking[1:] if f.shrink >= fit.TENTATIVE_SHRINK][:4]
    while enabled and pool and len(selected) < fit.MAX_EFFECTS and current > fit.NOISE_GAP:
        if _remainder_within_noise(runner, trials, chosen):
            break  # what is left is what the model's own noise gives: nothing to add
        tries = [_fit_candidate(runner, trials, vehicle, name, chosen) for name in pool]
        best = min(tries, key=lambda f: f.heldout_after)
        best, _ = _optimize(runner, trials, vehicle, best, chosen)
        gain = 1.0 - best.heldout_after / current if current > 0 else 0.0
        # earns its place: shrinks what is left by ADD_SHRINK, consistently over the folds
        ok = gain >= fit.ADD_SHRINK and best.p <= fit.NAME_P
        steps.append(
            {
                "effects": [*selected, best.effect],
                "heldout_gap": best.heldout_after,
                "shrink": 1.0 - best.heldout_after / baseline if baseline > 0 else 0.0,
                "gain_over_previous": gain,
                "accepted": ok,
            }
        )
        steps[-1]["params"] = _fitted_params(best, vehicle)
        steps[-1]["p"] = best.p
        if not ok:
            break
        chosen.append((best.effect, best.best_values))
        selected.append(best.effect)
        current = best.heldout_after
        pool.remove(best.effect)
    return steps, selected, chosen


def _fitted_params(f: fit.Fit, vehicle) -> dict:
    """A fit's values with their jackknife spread over the folds and units (the model's)."""
    return {
        p.name: {
            "value": f.best_values[p.name],
            "std": fit.jackknife([v[p.name] for v in f.fold_values]),
            "unit": p.unit,
        }
        for p in LIBRARY[f.effect].parameters
    }


def _model_effects(ranked: list[dict], selection: list[dict], effect: str | None) -> list[dict]:
    """The named effects in the order they were chosen, as the calibrated model holds them
    (``sitl.gap.model``): the verdict's, then every step forward selection accepted."""
    if effect is None:
        return []
    first = next(r for r in ranked if r["effect"] == effect)
    out = [{"name": effect, "params": {k: {"value": v["value"], "std": v["std"], "unit": v["unit"]}
                                       for k, v in first["params"].items()},
            "shrink": first["shrink"], "p": first["p"]}]  # fmt: skip
    for step in selection[1:]:
        if step["accepted"] and "params" in step:
            out.append({"name": step["effects"][-1], "params": step["params"],
                        "shrink": step.get("gain_over_previous", step["shrink"]),
                        "p": step["p"]})  # fmt: skip
    return out


def _remainder_within_noise(runner: Resimulations, trials: list[Trial], chosen: list) -> bool:
    """The selected effects (all-trial fits) leave the trials within noise, by the same test as
    the nominal model's (``fit.within_noise``: the systematic gap, or the trials' combined z
    against their noise replicas)."""
    _, left = _left_by(runner, trials, chosen)
    return fit.within_noise(left["baseline"], left["combined_z"])


def _left_by(runner: Resimulations, trials: list[Trial], chosen: list) -> tuple[list, dict]:
    """The re-simulations with the ``chosen`` effects, and the per-trial evidence of what they
    leave (:func:`_per_trial_evidence`)."""
    logs = runner.run([(t.setup, chosen, None) for t in trials], "selected")
    gaps = np.array([_gap(t, s) for t, s in zip(trials, logs, strict=True)])
    return logs, _per_trial_evidence(trials, gaps, residuals.systematic(gaps))


REMAINDER_TRY = 3  # candidates fitted on a sensor's remainder (the best there on their own)


def _sensor_remainder(
    runner: Resimulations, trials: list[Trial], vehicle, chosen: list, names: list[str]
) -> dict | None:
    """After forward selection, the per-sensor rule again, on what is left: when the selected
    effects leave all signals together within noise but one sensor's remainder stands out
    (combined z ≥ GROUP_Z), a second effect that sensor alone sees is there (a lever arm under a
    thrust loss). The REMAINDER_TRY candidates best on that sensor's signals by themselves are
    fitted on top of the selection over those signals; the best is added when it earns its
    place there (shrinks the sensor's held-out remainder by ADD_SHRINK with p ≤ NAME_P).
    None when no sensor stands out."""
    logs, left = _left_by(runner, trials, chosen)
    groups = _group_evidence(trials, logs)
    loudest = max(groups, key=groups.get)
    if not (fit.within_noise(left["baseline"], left["combined_z"]) and groups[loudest] >= GROUP_Z):
        return None
    saved = [(t.columns, t.expected, t.null_spread, t.null_levels) for t in trials]
    try:
        _restrict(trials, residuals.GROUPS[loudest])
        done = {n for n, _ in chosen}
        alone = [_fit_candidate(runner, trials, vehicle, n, []) for n in names if n not in done]
        tries = sorted(alone, key=lambda f: f.heldout_after)[:REMAINDER_TRY]
        on_top = [_fit_candidate(runner, trials, vehicle, f.effect, chosen) for f in tries]
        best = min(on_top, key=lambda f: f.heldout_after)
        best, _ = _optimize(runner, trials, vehicle, best, chosen)
    finally:
        for t, (c, e, ns, nl) in zip(trials, saved, strict=True):
            t.columns, t.expected, t.null_spread, t.null_levels = c, e, ns, nl
    ok = best.shrink >= fit.ADD_SHRINK and best.p <= fit.NAME_P
    step = {
        "effects": [*(n for n, _ in chosen), best.effect],
        "signals": loudest,
        "heldout_gap": best.heldout_after,
        "gain_over_previous": best.shrink,
        "p": best.p,
        "accepted": ok,
        "params": _fitted_params(best, vehicle),
    }
    return {"step": step, "signals": loudest, "group_z": groups}


# ----- where -----------------------------------------------------------------------------------
# which subsystem a systematic cell points to, when no effect is named: (window, signal kind)
_POINTS_TO = {
    ("approach", "imu"): "sensing and estimation",
    ("approach", "attitude"): "sensing and estimation",
    ("approach", "motion"): "propulsion",
    ("first contact", None): "contact mechanics",
    ("0-50 ms", None): "contact mechanics",
    ("50-150 ms", "motion"): "propulsion",
    ("150-500 ms", "motion"): "propulsion",
    ("50-150 ms", None): "control and latency",
    ("150-500 ms", None): "control and latency",
    ("recovery", None): "control and latency",
}


def _kind(signal: str) -> str:
    if signal.startswith(("accel", "gyro")):
        return "imu"
    if signal in ("roll", "pitch", "yaw"):
        return "attitude"
    return "motion"


def _stats(x) -> dict:
    from scipy import stats

    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    p, k, n = fit.sign_test_two_sided(x)
    if len(x) < 2:
        return {
            "mean": float(x.mean()) if len(x) else math.nan,
            "ci95": [math.nan, math.nan],
            "sign_p": p,
            "positive": k,
            "n": n,
            "t_p": math.nan,
        }
    mean, se = float(x.mean()), float(x.std(ddof=1) / math.sqrt(len(x)))
    half = float(stats.t.ppf(0.975, len(x) - 1)) * se
    t_p = (
        float(2 * stats.t.sf(abs(mean) / se, len(x) - 1)) if se > 0 else (0.0 if mean != 0 else 1.0)
    )
    return {
        "mean": mean,
        "ci95": [mean - half, mean + half],
        "sign_p": p,
        "positive": k,
        "n": n,
        "t_p": t_p,
    }


def _where(
    trials: list[Trial],
    nominal: list[TrialLog],
    after: list[TrialLog] | None,
    m: Manifest,
    effect: str | None,
    baseline: float,
) -> dict:
    from scipy import stats

    cells = []
    votes: dict[str, float] = {}
    for w in residuals.WINDOWS:
        per_trial, zs = [], []
        for t in trials:
            s = t.nominal
            mask = residuals.window_masks(t.al, t.duration, t.recovery)[w]
            if not mask.any():
                per_trial.append(np.full(len(SIGNALS), np.nan))
                zs.append(np.full(len(SIGNALS), np.nan))
                continue
            r = np.nanmean(t.al.real[mask] - s[mask], axis=0)
            per_trial.append(r)
            zs.append(r / np.sqrt(residuals.window_noise(t.al, mask, t.deviations)))
        per_trial, zs = np.array(per_trial), np.array(zs)
        for i, sig in enumerate(SIGNAL_NAMES):
            st = _stats(per_trial[:, i])
            z = float(np.nanmean(zs[:, i])) if np.isfinite(zs[:, i]).any() else math.nan
            sysm = bool(st["t_p"] < 0.01 and abs(z) >= 1.0)
            cells.append(
                {"signal": sig, "window": w, "unit": SIGNALS[sig], **st, "z": z, "systematic": sysm}
            )
            if sysm:
                key = (w, _kind(sig)) if (w, _kind(sig)) in _POINTS_TO else (w, None)
                sub = _POINTS_TO.get(key)
                if sub:
                    votes[sub] = votes.get(sub, 0.0) + abs(z)
    feats = []
    nominal_feats = [
        events.features(s, *events.first_contact(s, after=t.setup.t0 + 0.02), m.wall_normal)
        for t, s in zip(trials, nominal, strict=True)
    ]
    after_feats = (
        [
            events.features(s, *events.first_contact(s, after=t.setup.t0 + 0.02), m.wall_normal)
            for t, s in zip(trials, after, strict=True)
        ]
        if after is not None
        else None
    )
    covariates = {
        "speed": [t.pre.speed for t in trials],
        "zeta": [t.pre.zeta_deg for t in trials],
        "psi": [t.pre.psi_deg for t in trials],
    }
    for name, unit in events.FEATURES.items():
        real = np.array([t.features[name] for t in trials])
        sim = np.array([f[name] for f in nominal_feats])
        res = real - sim
        st = _stats(res)
        dep = {}
        for cov, values in covariates.items():
            ok = np.isfinite(res)
            if ok.sum() >= 4 and np.ptp(res[ok]) > 0:
                r, p = stats.spearmanr(np.asarray(values)[ok], res[ok])
                dep[cov] = {"r": float(r), "p": float(p)}
            else:
                dep[cov] = {"r": math.nan, "p": math.nan}
        feats.append(
            {
                "feature": name,
                "unit": unit,
                "real": real.tolist(),
                "sim": sim.tolist(),
                "sim_after": [f[name] for f in after_feats] if after_feats else None,
                "residual_mean": st["mean"],
                "ci95": st["ci95"],
                "sign_p": st["sign_p"],
                "t_p": st["t_p"],
                "systematic": bool(st["t_p"] < 0.01),
                "dependence": dep,
            }
        )
    subsystem = (
        LIBRARY[effect].subsystem if effect else (max(votes, key=votes.get) if votes else None)
    )
    return {
        "gap": baseline,
        "subsystem": subsystem,
        "subsystem_from": "the named effect" if effect else "the systematic cells' windows",
        "windows": list(residuals.WINDOWS),
        "signals": list(SIGNAL_NAMES),
        "cells": cells,
        "features": feats,
    }


def _series(trials: list[Trial], after) -> dict:
    out = {}
    for i, t in enumerate(trials):
        s_before = t.nominal
        s_after = _aligned(t, after[i])[0] if after is not None else None
        band = residuals.sample_band(t.deviations, t.al)
        out[t.name] = {
            "t": t.al.tau.tolist(),
            "signals": {
                sig: {
                    "real": t.al.real[:, k].tolist(),
                    "before": s_before[:, k].tolist(),
                    "after": s_after[:, k].tolist() if s_after is not None else None,
                    "band": band[:, k].tolist(),
                }
                for k, sig in enumerate(SIGNAL_NAMES)
            },
        }
    return out
