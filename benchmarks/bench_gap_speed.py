"""crp gap speed: re-simulations, CPU time and wall-clock time of one diagnosis from a cold cache.

Generates a synthetic log set with a withheld library effect (``sitl.gap.synthetic``; the
issue's timing set is rotor drag 0.05 s/m, 10 trials, seed 101), diagnoses it against the
library from an empty re-simulation cache, and prints the re-simulation count, the CPU time of
this process and of its worker processes, the wall-clock time with the load average before
and after (the machine is shared: wall-clock alone says little), the verdict, and every
candidate's held-out shrink. ``--json`` writes those figures; ``--compare A.json B.json``
prints two runs' verdicts and rankings side by side (the same verdicts with fewer
re-simulations is what a speed-up must show).

    python benchmarks/bench_gap_speed.py [--effect rotor-drag] [--value coefficient=0.05]
        [--trials 10] [--seed 101] [--jobs 2] [--effects a,b,...] [--logs DIR] [--json OUT]
    python benchmarks/bench_gap_speed.py --compare before.json after.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from sitl.gap.diagnose import diagnose
from sitl.gap.resim import Cache
from sitl.gap.synthetic import generate


def _cpu() -> tuple[float, float]:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


def _values(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            sys.exit(f"bench_gap_speed: --value {item!r}: expected NAME=NUMBER")
        out[key] = float(value)
    return out


def measure(args) -> dict:
    effect = (args.effect, _values(args.value)) if args.effect != "none" else None
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.logs) if args.logs else Path(tmp) / "logs"
        if not (folder / "manifest.toml").exists():
            generate(folder, effect, n=args.trials, seed=args.seed, jobs=args.jobs)
        names = args.effects.split(",") if args.effects else None
        load0 = os.getloadavg()
        cpu0 = _cpu()
        t0 = time.perf_counter()
        rep, _ = diagnose(folder, jobs=args.jobs, effects=names, cache=Cache(), progress=False)
        wall = time.perf_counter() - t0
        cpu1 = _cpu()
        load1 = os.getloadavg()
    return {
        "set": {
            "effect": args.effect,
            "value": _values(args.value),
            "trials": args.trials,
            "seed": args.seed,
        },
        "jobs": args.jobs,
        "effects": len(rep["ranking"]),
        "simulations": rep["simulations"],
        "cache_hits": rep["cache_hits"],
        "wall_s": wall,
        "cpu_main_s": cpu1[0] - cpu0[0],
        "cpu_workers_s": cpu1[1] - cpu0[1],
        "load_before": load0,
        "load_after": load1,
        "verdict": rep["verdict"],
        "status": rep["status"],
        "gap": rep["where"]["gap"],
        "ranking": [
            {
                "effect": r["effect"],
                "shrink": r["shrink"],
                "p": r["p"],
                "values": {k: v["value"] for k, v in r["params"].items()},
            }
            for r in rep["ranking"]
        ],
        "selection": [
            {"effects": s["effects"], "accepted": s["accepted"]} for s in rep["selection"]
        ],
    }


def show(r: dict) -> None:
    s = r["set"]
    print(
        f"{s['effect']} {s['value']} · {s['trials']} trials, seed {s['seed']}, "
        f"{r['effects']} effects, --jobs {r['jobs']}"
    )
    print(
        f"  re-simulations {r['simulations']} ({r['cache_hits']} cache hits) · wall "
        f"{r['wall_s']:.0f} s at load {r['load_before'][0]:.1f} → {r['load_after'][0]:.1f} "
        f"(1-min avg) · CPU {r['cpu_main_s'] + r['cpu_workers_s']:.0f} s "
        f"({r['cpu_main_s']:.0f} main + {r['cpu_workers_s']:.0f} workers)"
    )
    print(f"  verdict {r['verdict']} ({r['status']}; gap {r['gap']:.2f} σ)")
    for x in r["ranking"][:5]:
        vals = ", ".join(f"{k}={v:.4g}" for k, v in x["values"].items())
        print(f"    {x['effect']:22s} {100 * x['shrink']:6.1f}%  p {x['p']:.3g}  {vals}")


def compare(a: dict, b: dict) -> None:
    for label, r in (("A", a), ("B", b)):
        print(f"{label}: ", end="")
        show(r)
    same = (a["verdict"], a["status"]) == (b["verdict"], b["status"])
    print(f"verdict {'the same' if same else 'DIFFERS'}: {a['verdict']} / {b['verdict']}")
    rb = {x["effect"]: x for x in b["ranking"]}
    print(f"  {'effect':22s} {'shrink A':>9s} {'shrink B':>9s} {'p A':>8s} {'p B':>8s}")
    for x in a["ranking"]:
        y = rb.get(x["effect"])
        if y is None:
            continue
        print(
            f"  {x['effect']:22s} {100 * x['shrink']:8.1f}% {100 * y['shrink']:8.1f}% "
            f"{x['p']:8.3g} {y['p']:8.3g}"
        )
    exact = [
        x["effect"]
        for x in a["ranking"]
        if x["effect"] in rb and (x["values"], x["shrink"], x["p"]) == (
            rb[x["effect"]]["values"], rb[x["effect"]]["shrink"], rb[x["effect"]]["p"])
    ]  # fmt: skip
    print(f"the same to the last bit (values, shrink, p): {', '.join(exact) or 'none'}")
    print(
        f"re-simulations {a['simulations']} → {b['simulations']}; CPU "
        f"{a['cpu_main_s'] + a['cpu_workers_s']:.0f} → {b['cpu_main_s'] + b['cpu_workers_s']:.0f} s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--effect", default="rotor-drag", help="library effect withheld, or none")
    ap.add_argument("--value", action="append", default=[], help="NAME=NUMBER (repeatable)")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--effects", help="comma-separated library names to try [all]")
    ap.add_argument("--logs", help="keep (or reuse) the generated logs in this folder")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"))
    args = ap.parse_args()
    if args.compare:
        a, b = (json.loads(Path(p).read_text()) for p in args.compare)
        compare(a, b)
        return
    if args.effect == "rotor-drag" and not args.value:
        args.value = ["coefficient=0.05"]
    r = measure(args)
    show(r)
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1))


if __name__ == "__main__":
    main()
