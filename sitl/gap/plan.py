"""``crp gap plan LOGDIR``: the flights that decide, when a diagnosis could not.

A diagnosis ends "low confidence" or "unexplained" for one of two reasons its report states:
rival families explain the logs as well as the leader, or there are too few (affected) trials
for the held-out test to reach its p (the Wilcoxon p of n trials is at least 2⁻ⁿ). The plan
answers both with re-simulations of the rivals, taking the leader at its fitted values as the
hypothesis to test (the vehicle as the logs suggest it):

1. **Where the rivals part.** Over a grid of conditions within the envelope the set was flown
   in (impact speed, inclination ζ and heading ψ, extended to the synthetic benchmark's
   1.2–2.6 m/s, −6…18°, ±30°), a noise-free flight with the leader is set against each rival's
   (and the nominal model's, when no rival is left), in units of the noise band of the leader's
   own noise replicas: the separation is the mean z² over bins and signals, as the diagnosis
   measures a gap. The conditions are ranked by their smallest separation from any rival.
2. **How many.** The fewest new trials that let the held-out test reach the p naming needs:
   2⁻ⁿ ≤ p over the trials the effect is fitted on (``fit.trials_for``), at least 2 more.
3. **What they would show.** Each proposal (the count at the best-separating conditions, and
   the same count spread over the envelope like the set's own draw; twice the count if one does
   not decide) is flown as synthetic trials with the leader's effect and sensor noise (seeded),
   added to the real logs, and diagnosed again against the leader and its rivals: the expected
   verdict, held-out shrink and p of each proposal.

The recommended proposal (the first that names the leader, else the one with the lowest p) is
written as ``OUT/plan/manifest.toml``: the set's trials and the new ones, with the attitude to
hold and, in each note, the speed and heading to fly in (``sitl.gap.manifest``'s format); fly
them, put the tlogs beside it under the names it gives, and run ``crp gap`` on that folder.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from sitl.gap import fit, residuals
from sitl.gap.synthetic import SyntheticTrial, draw

ENVELOPE = {"speed": (1.2, 2.6), "zeta_deg": (-6.0, 18.0), "psi_deg": (-30.0, 30.0)}
GRID = {"speed": 3, "zeta_deg": 3, "psi_deg": 2}  # grid points per condition axis
SCREEN_REPLICAS = 4  # noise replicas per screened condition (noise.min_replicas)
MAX_RIVALS = 2


def _rivals(rep: dict) -> list[dict]:
    """The families the leader must be told from: the report's rivals, else the ranked
    families after it that removed a share of the gap (``fit.TENTATIVE_SHRINK``)."""
    ranked = rep["ranking"]
    named = {r["effect"] for r in rep.get("rivals") or []}
    out = [r for r in ranked[1:] if r["effect"] in named]
    out += [r for r in ranked[1:] if r["effect"] not in named and
            r["shrink"] >= fit.TENTATIVE_SHRINK]  # fmt: skip
    return out[:MAX_RIVALS]


def _values(r: dict) -> dict[str, float]:
    return {k: float(v["value"]) for k, v in r["params"].items()}


def _envelope(rep: dict) -> dict[str, tuple[float, float]]:
    """The conditions' ranges: the set's own, extended to the benchmark's envelope."""
    out = {}
    for key, (lo, hi) in ENVELOPE.items():
        flown = [t[key] for t in rep["trials"] if math.isfinite(t.get(key, math.nan))]
        out[key] = (min([lo, *flown]), max([hi, *flown]))
    return out


def conditions(rep: dict) -> list[SyntheticTrial]:
    """The screening grid over the envelope (names c01, c02, …; noise seeds from 900)."""
    env = _envelope(rep)
    axes = [np.linspace(*env[k], GRID[k]) for k in ("speed", "zeta_deg", "psi_deg")]
    grid = [(s, z, p) for s in axes[0] for z in axes[1] for p in axes[2]]
    return [SyntheticTrial(f"c{i + 1:02d}", round(float(s), 3), round(float(z), 2),
                           round(float(p), 2), 900 + i)
            for i, (s, z, p) in enumerate(grid)]  # fmt: skip


def separations(folder: Path, leader, rivals: list, runner, noise_scale) -> list[dict]:
    """Per screened trial of ``folder`` (noise-free flights with the leader): the mean z² of
    each rival's noise-free flight (and the nominal's) against it, in the noise band of the
    leader's own replicas."""
    from dataclasses import replace

    from sitl.gap.diagnose import _aligned, load_trials, replica_seeds
    from sitl.gap.manifest import load_manifest

    trials = load_trials(load_manifest(folder))
    for t in trials:
        t.setup = replace(t.setup, noise_scale=noise_scale)
    others = [("nominal", [])] + [(r["effect"], [(r["effect"], _values(r))]) for r in rivals]
    lead = [(leader["effect"], _values(leader))]
    tasks = []
    for i, t in enumerate(trials):
        tasks += [(t.setup, lead, s) for s in replica_seeds(0, 900 + i, SCREEN_REPLICAS)]
        tasks += [(t.setup, chosen, None) for _, chosen in others]
        tasks.append((t.setup, lead, None))
    logs = runner.run(tasks, "plan: where the rivals part")
    per = SCREEN_REPLICAS + len(others) + 1
    out = []
    for i, t in enumerate(trials):
        block = logs[i * per : (i + 1) * per]
        reps, sims, mine = block[:SCREEN_REPLICAS], block[SCREEN_REPLICAS:-1], block[-1]
        own = _aligned(t, mine)[0]
        noise, _ = residuals.bin_noise(t.al, [_aligned(t, r)[0] - own for r in reps])
        sep = {}
        for (name, _), sim in zip(others, sims, strict=True):
            s = residuals.bin_means(t.al, _aligned(t, sim)[0])
            sep[name] = float(np.nanmean(residuals.noise_z2(s, t.real_binned, noise)))
        out.append({"trial": t.name, "separation": sep})
    return out


def _combined(m, new: list[SyntheticTrial], path: Path, flown: Path | None) -> Path:
    """A manifest of the set's trials and the ``new`` ones: those of ``flown`` (synthetic logs
    of them, by absolute path), or, None, the trials to fly, named by the tlogs to record."""
    from sitl.gap.manifest import load_manifest, write_manifest
    from sitl.gap.synthetic import hold_of

    fresh = load_manifest(flown).trials if flown is not None else None
    entries = []
    for t in m.trials:
        e = {"log": str(t.log)}
        if t.hold_attitude_deg is not None:
            e["hold_attitude_deg"] = list(t.hold_attitude_deg)
        if t.altitude is not None:
            e["altitude"] = t.altitude
        if t.seed is not None:
            e["seed"] = t.seed
        e["note"] = t.note or "flown"
        entries.append(e)
    for i, s in enumerate(new):
        if fresh is not None:
            f = fresh[i]
            e = {"log": str(f.log), "hold_attitude_deg": list(f.hold_attitude_deg),
                 "altitude": f.altitude, "seed": s.seed}  # fmt: skip
        else:
            e = {"log": f"{s.name}.tlog", "hold_attitude_deg": list(hold_of(s)),
                 "altitude": _altitude()}  # fmt: skip
        e["note"] = (f"planned: fly in at {s.speed} m/s, zeta {s.zeta_deg} deg, heading psi "
                     f"{s.psi_deg} deg to the wall normal")  # fmt: skip
        entries.append(e)
    top = {"vehicle": m.vehicle, "companion": m.companion,
           "wall": {"normal": list(m.wall_normal), "point": list(m.wall_point)},
           "setup": {"mode": m.mode, "before_contact": m.before_contact,
                     "after_contact": m.after_contact}}  # fmt: skip
    if m.pipeline:
        top["pipeline"] = str(m.pipeline)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_manifest(path, top, entries)


def plan(logdir: str | Path, report_path: str | Path, out: str | Path, jobs=None,
         scheduler=None, seed: int = 1, progress: bool = False) -> dict:  # fmt: skip
    """The plan (``OUT/plan.json``'s content; the recommended manifest written beside it)."""
    import tempfile

    from sitl.gap.diagnose import Resimulations, diagnose
    from sitl.gap.manifest import load_manifest
    from sitl.gap.resim import Cache
    from sitl.gap.synthetic import WALL_DISTANCE, generate
    from sitl.paramfile import ParamError
    from sitl.runner import Workers

    report_path = Path(report_path)
    try:
        rep = json.loads(report_path.read_text())
    except FileNotFoundError:
        raise ParamError(f"{report_path}: no report (run crp gap LOGDIR --out DIR first, "
                         "then crp gap plan LOGDIR --out DIR)") from None  # fmt: skip
    m = load_manifest(logdir)
    if Path(rep.get("manifest", "")).resolve() != m.path.resolve():
        raise ParamError(f"{report_path} is the report of {rep.get('manifest')}, not of {m.path}")
    wall_ok = np.allclose(m.wall_normal, (-1.0, 0.0, 0.0)) and math.isclose(
        m.wall_point[0], WALL_DISTANCE
    )
    if m.mode != "attitude" or not wall_ok:
        raise ParamError(f"{m.path}: crp gap plan flies attitude-mode trials into the wall of "
                         f"normal (-1, 0, 0) through X = {WALL_DISTANCE} m (the set's is mode "
                         f"{m.mode!r}, normal {list(m.wall_normal)})")  # fmt: skip
    if not rep.get("ranking"):
        raise ParamError(f"{report_path}: no ranked candidate to plan for")
    leader, rivals = rep["ranking"][0], _rivals(rep)
    within = fit.within_noise(rep["where"]["gap"], rep["evidence"]["combined_z"])
    need = fit.quiet_name_p(len(rep["ranking"])) if within else fit.NAME_P
    fitted_on = len(rep["evidence"]["fitted_on"])
    count = max(fit.trials_for(need) - fitted_on, 2)
    scale = tuple(
        float(rep.get("noise", {}).get("used", {}).get(s, 1.0)) for s in ("accel", "gyro")
    )
    lead_effect = (leader["effect"], _values(leader))
    families = [leader["effect"], *(r["effect"] for r in rivals)]
    result: dict = {
        "report": str(report_path),
        "status": rep["status"],
        "hypothesis": {"effect": leader["effect"], "values": _values(leader)},
        "rivals": [r["effect"] for r in rivals],
        "p_needed": need,
        "fitted_on": fitted_on,
        "seed": seed,
        "why": _why(rep, rivals, fitted_on, need),
    }
    cache = Cache()
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="crp-gap-plan-") as tmp:
        tmp = Path(tmp)
        grid = conditions(rep)
        generate(tmp / "screen", lead_effect, noise=False, trials=grid, jobs=jobs,
                 scheduler=scheduler)  # fmt: skip
        with Resimulations(Workers(jobs, scheduler), cache, progress) as runner:
            seps = separations(tmp / "screen", leader, rivals, runner, scale)
            simulated = runner.simulated
        key = [r["effect"] for r in rivals] or ["nominal"]
        for c, s in zip(grid, seps, strict=True):
            s |= {"speed": c.speed, "zeta_deg": c.zeta_deg, "psi_deg": c.psi_deg,
                  "score": min(s["separation"][k] for k in key)}  # fmt: skip
        order = sorted(range(len(grid)), key=lambda i: -seps[i]["score"])
        result["screen"] = [seps[i] for i in order]
        proposals = []
        for n in (count, 2 * count):
            best = [grid[order[i % len(order)]] for i in range(n)]
            spread = draw(n, seed + n, ENVELOPE["zeta_deg"])
            for kind, picked in (("separating", best), ("spread", spread)):
                new = [
                    SyntheticTrial(f"p{i + 1:02d}", c.speed, c.zeta_deg, c.psi_deg,
                                   seed * 1000 + n * 10 + i)
                    for i, c in enumerate(picked)
                ]  # fmt: skip
                folder = tmp / f"{kind}-{n}"
                generate(folder, lead_effect, trials=new, noise_scale=scale, jobs=jobs,
                         scheduler=scheduler)  # fmt: skip
                combined = _combined(m, new, folder / "all.toml", folder)
                diag, _ = diagnose(combined, jobs=jobs, seed=rep.get("seed", 0),
                                   replicas=rep.get("replicas", 6), effects=families,
                                   cache=cache, progress=progress, forward=False,
                                   scheduler=scheduler)  # fmt: skip
                simulated += diag["simulations"]
                top = next(r for r in diag["ranking"] if r["effect"] == leader["effect"])
                proposals.append({
                    "kind": kind, "trials": n,
                    "conditions": [{"speed": c.speed, "zeta_deg": c.zeta_deg,
                                    "psi_deg": c.psi_deg} for c in new],
                    "expected_verdict": diag["verdict"], "expected_status": diag["status"],
                    "expected_shrink": top["shrink"], "expected_p": top["p"],
                    "expected_rivals": [r["effect"] for r in diag.get("rivals") or []],
                    "decides": diag["verdict"] == leader["effect"], "new": new,
                })  # fmt: skip
            if any(p["decides"] for p in proposals):
                break
    result["simulations"] = simulated
    chosen = next((p for p in proposals if p["decides"]),
                  min(proposals, key=lambda p: p["expected_p"]))  # fmt: skip
    path = _combined(m, chosen["new"], out / "plan" / "manifest.toml", None)
    for p in proposals:
        p.pop("new")
    result["proposals"] = proposals
    result["recommended"] = proposals.index(chosen)
    result["manifest"] = str(path)
    result["decidable"] = chosen["decides"]
    out.mkdir(parents=True, exist_ok=True)
    (out / "plan.json").write_text(json.dumps(result, indent=2, default=float))
    return result


def _why(rep: dict, rivals: list, fitted_on: int, need: float) -> str:
    """Why the set did not decide, as the plan reads its report."""
    if rep.get("rivals"):
        return f"{', '.join(r['effect'] for r in rep['rivals'])} explain the logs as well"
    if fit.p_floor(fitted_on) > need:
        return (f"{fitted_on} trials can reach p ≥ {fit.p_floor(fitted_on):.3g} at best, naming "
                f"needs {need:.2g}")  # fmt: skip
    return rep["explanation"]


def _altitude() -> float:
    from sitl.control.gains import load_controllers

    return load_controllers().altitude_setpoint


def format_plan(p: dict) -> str:
    lines = [
        f"crp gap plan: {p['status']} ({p['why']}); hypothesis {p['hypothesis']['effect']} "
        + ", ".join(f"{k} {v:.4g}" for k, v in p["hypothesis"]["values"].items())
        + (f"; rivals {', '.join(p['rivals'])}" if p["rivals"] else "; no rival left")
        + f"; naming needs p ≤ {p['p_needed']:.2g}",
        "where they part most (smallest mean z² from a rival, or from the nominal, per condition):",
    ]
    for s in p["screen"][:5]:
        lines.append(f"  {s['speed']:4.2f} m/s  ζ {s['zeta_deg']:+6.1f}°  ψ {s['psi_deg']:+6.1f}°"
                     f"  separation {s['score']:8.2f}")  # fmt: skip
    lines.append("proposals (simulated with the hypothesis, diagnosed with the set's logs):")
    for i, q in enumerate(p["proposals"]):
        mark = "*" if i == p["recommended"] else " "
        lines.append(
            f" {mark}{q['trials']:3d} more trials, {q['kind']:10s} → "
            f"{q['expected_verdict'] or '–'} ({q['expected_status']}), held-out shrink "
            f"{100 * q['expected_shrink']:.0f} %, p {q['expected_p']:.3g}"
        )
    verdict = ("decides" if p["decidable"] else "does not decide within twice the count: more "
               "trials or stronger conditions are needed")  # fmt: skip
    lines.append(f"recommended (*) {verdict}; manifest to fly: {p['manifest']} "
                 f"({p['simulations']} re-simulations)")  # fmt: skip
    return "\n".join(lines)
