"""``crp gap``: the command line of the gap diagnosis (log folders, the library, features-only)."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def list_effects() -> str:
    """The library, one block per candidate: name, subsystem, what it models, its grid."""
    from sitl.gap.candidates import LIBRARY
    from sitl.vehicle import load_vehicle

    navi = load_vehicle("navi")
    lines = [
        f"{len(LIBRARY)} candidate effects (for Navi: each parameter's unit, physical bounds the "
        "continuous fit stays within, and start grid, nominal marked *):"
    ]
    for c in LIBRARY.values():
        design = f", {len(c.grid(navi))} start points ({c.design})"
        lines.append(f"\n{c.name}  [{c.subsystem}{design}]\n    {c.description}")
        for p in c.parameters:
            nominal = p.nominal_value(navi)
            lo, hi = p.limits(navi)
            grid = ", ".join(f"{x:g}*" if x == nominal else f"{x:g}" for x in p.grid_for(navi))
            lines.append(f"    {p.name} ({p.unit or '-'}) in [{lo:g}, {hi:g}]: {grid}")
    return "\n".join(lines)


def format_report(rep: dict) -> str:
    lines = [
        f"crp gap: {rep['n_trials']} trials of {rep['vehicle']} ({rep['manifest']})",
        f"systematic gap with the nominal model: {rep['where']['gap']:.2f} noise σ; "
        f"subsystem: {rep['where']['subsystem'] or '–'}",
    ]
    sys_cells = [c for c in rep["where"]["cells"] if c["systematic"]]
    if sys_cells:
        lines.append("where (window-mean residual real − sim, systematic across trials):")
        for c in sorted(sys_cells, key=lambda c: -abs(c["z"]))[:10]:
            lines.append(
                f"  {c['signal']:11s} {c['window']:13s} {c['mean']:+9.4f} {c['unit']:5s} "
                f"z {c['z']:+6.1f}  {c['positive']}/{c['n']} positive"
            )
    lines.append("ranking (held-out gap before → after, shrink, improved trials, Wilcoxon p):")
    for r in rep["ranking"]:
        params = ", ".join(
            f"{k} {v['value']:.4g}±{v['std']:.2g} {v['unit']}".rstrip()
            + (f" (ON {v['at_bound'].upper()} BOUND)" if v.get("at_bound") else "")
            for k, v in r["params"].items()
        )
        lines.append(
            f"  {r['effect']:22s} {r['heldout_gap_before']:7.2f} → "
            f"{r['heldout_gap_after']:7.2f}  {100 * r['shrink']:5.1f}%  "
            f"{r['improved_trials']}/{r['n']}  p {r['p']:.3g}  {r['confidence']:4s}  "
            f"{params}"
        )
    if rep["selection"]:
        steps = "; ".join(
            f"{'+'.join(s['effects'])}: {s['heldout_gap']:.2f}"
            f"{'' if s['accepted'] else ' (rejected)'}"
            for s in rep["selection"]
        )
        lines.append(f"forward selection: {steps}")
    for w in rep.get("warnings", []):
        lines.append(f"warning: {w}")
    lines.append(f"verdict: {rep['verdict']} ({rep['status']}): {rep['explanation']}")
    lines += _noise_lines(rep.get("noise"))
    from sitl.gap.campaign import format_campaign

    lines += format_campaign(rep.get("campaign") or {})
    lines.append(f"{rep['simulations']} re-simulations in {rep['elapsed_s']:.0f} s")
    return "\n".join(lines)


def _noise_lines(noise: dict | None) -> list[str]:
    """The noise check's console lines (``sitl.gap.noise``)."""
    if not noise:
        return []
    parts = [
        f"{s} {r['ratio']:.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}]"
        for s, r in noise["sensors"].items()
    ]
    return [f"sensor noise, logs / vehicle file (σ, 95 % interval): {'; '.join(parts)}; "
            f"{noise['explanation']}"]  # fmt: skip


def run(args) -> int:
    from sitl.gap.candidates import load_plugins

    try:
        added = load_plugins(args.effects_module)
    except ValueError as exc:
        print(f"crp gap: {exc}", file=sys.stderr)
        return 2
    if added:
        print(f"added candidate effects: {', '.join(added)}", file=sys.stderr)
    if args.logdir == "effects":
        print(list_effects())
        return 0
    if args.logdir == "plan":
        return _plan(args)
    if args.campaign < 0:
        print(f"crp gap: --campaign {args.campaign}: allowed 0 (none) or more trials",
              file=sys.stderr)  # fmt: skip
        return 2
    if args.logdir is None:
        return _features_only(args)
    from sitl.gap.diagnose import diagnose
    from sitl.gap.flightlog import LogError
    from sitl.gap.report import write_all
    from sitl.paramfile import ParamError

    effects = [e.strip() for e in args.effects.split(",")] if args.effects else None
    try:
        rep, series = diagnose(
            args.logdir,
            jobs=args.jobs,
            seed=args.seed,
            replicas=args.replicas,
            effects=effects,
            progress=not args.quiet,
            forward=not args.no_forward,
            scheduler=args.scheduler,
        )
    except (ParamError, LogError, ValueError) as exc:
        print(f"crp gap: {exc}", file=sys.stderr)
        return 2
    from sitl.gap.campaign import recovery_campaign
    from sitl.gap.manifest import load_manifest
    from sitl.gap.model import write_model

    out = Path(args.out)
    vehicle_ref = load_manifest(args.logdir).vehicle
    model_path = write_model(rep, out / "model.toml", vehicle_ref)
    rep["model"]["path"] = str(model_path)
    if args.campaign:
        rep["campaign"] = recovery_campaign(model_path, vehicle_ref, args.campaign,
                                            args.campaign_seed, args.jobs, args.scheduler,
                                            progress=not args.quiet)  # fmt: skip
    paths = write_all(rep, series, out)
    sim_dir = write_simulated_logs(rep, args.logdir, out / "sim")
    print(format_report(rep))
    print(f"wrote {paths['json']}, {paths['html']}, {model_path} (the calibrated model: "
          f"--model in crp simulate, sitl, demo, montecarlo) and the simulated tlogs in "
          f"{sim_dir}")  # fmt: skip
    return 0


def write_simulated_logs(rep: dict, logdir: str, folder: Path) -> Path:
    """The re-simulated flights as tlogs beside the report: each trial with the nominal model
    and, when an effect is named, with it fitted (``<trial>-nominal.tlog``, ``<trial>-<effect>
    .tlog``), to open in any MAVLink tool next to the real log."""
    from sitl.gap.diagnose import load_trials
    from sitl.gap.manifest import load_manifest
    from sitl.gap.resim import resimulate

    folder.mkdir(parents=True, exist_ok=True)
    effect = rep["verdict"]
    fitted = None
    if effect is not None:
        ranked = next(r for r in rep["ranking"] if r["effect"] == effect)
        fitted = [(effect, {k: v["value"] for k, v in ranked["params"].items()})]
    for setup in (t.setup for t in load_trials(load_manifest(logdir))):
        resimulate(setup, (), None, tlog=str(folder / f"{setup.name}-nominal.tlog"))
        if fitted:
            resimulate(setup, fitted, None, tlog=str(folder / f"{setup.name}-{effect}.tlog"))
    return folder


def _plan(args) -> int:
    """``crp gap plan LOGDIR``: the trials that would decide (``sitl.gap.plan``)."""
    from sitl.gap.plan import format_plan, plan
    from sitl.paramfile import ParamError

    if not args.plan_logdir:
        print("crp gap plan: give the log folder: crp gap plan LOGDIR [--out OUT, where "
              "crp gap LOGDIR --out OUT wrote report.json]", file=sys.stderr)  # fmt: skip
        return 2
    out = Path(args.out)
    try:
        result = plan(args.plan_logdir, out / "report.json", out, jobs=args.jobs,
                      scheduler=args.scheduler, seed=args.plan_seed,
                      progress=not args.quiet)  # fmt: skip
    except (ParamError, ValueError) as exc:
        print(f"crp gap plan: {exc}".replace("\n", "; "), file=sys.stderr)
        return 2
    print(format_plan(result))
    print(f"wrote {out / 'plan.json'} and {result['manifest']}")
    return 0


def _features_only(args) -> int:
    from sitl.gap import features as gf

    if args.vehicle == "spiri":
        report = gf.diagnose_spiri(args.jobs, args.scheduler, progress=not args.quiet)
        print(gf.format_spiri(report))
    else:
        report = gf.diagnose(args.vehicle, args.jobs, features=args.features,
                             scheduler=args.scheduler, progress=not args.quiet)  # fmt: skip
        print(gf.format_report(report))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0
