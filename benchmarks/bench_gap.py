"""crp gap benchmark: the confusion matrix of withheld effects, and the time to diagnose.

For every effect of the library, at each strength of ``STRENGTHS``, simulated flight logs
(sitl.gap.synthetic: the SITL with the onboard core, Navi's sensor noise, seed-drawn speeds,
ζ and ψ) are made with that effect switched on and handed, logs and manifest only, to the
diagnosis. Printed: the confusion matrix (withheld effect against the top-ranked one and the
verdict), the held-out shrink, and for "none" and an effect outside the library (the frame
ringing of benchmarks/bench_gap_independent.py) the status. The effects here are the
library's own forms; bench_gap_independent.py is the benchmark with other forms. Then the
time to diagnose 10 trials against the whole library from a cold cache (the issue's < 10 min
on this 2-core machine).

    python benchmarks/bench_gap.py [--trials 8] [--seed 1] [--jobs N] [--quick] [--store DIR]

``--quick``: one strength per effect. The data sets share one re-simulation cache (the same
trials, so each candidate grid point is simulated once); the timing run does not.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_gap_independent import (  # benchmarks/ is the script's own folder
    DiskCache,
    FrameRinging,
)

from sitl.gap.diagnose import diagnose
from sitl.gap.resim import Cache
from sitl.gap.synthetic import WITHHELD, generate

STRENGTHS = WITHHELD  # the first strength of each is the test suite's


def run(
    effect, trials: int, seed: int, jobs: int | None, cache: Cache, root: Path, extra=None
) -> dict:
    tag = "ringing" if extra else "none"
    if effect is not None:
        tag = f"{effect[0]}-" + "-".join(f"{k}{v:g}" for k, v in sorted(effect[1].items()))
    folder = root / f"{tag}-n{trials}-s{seed}"
    if not (folder / "manifest.toml").exists():
        generate(folder, effect, n=trials, seed=seed, effects=extra, jobs=jobs)
    rep, _ = diagnose(folder, jobs=jobs, cache=cache, progress=False)
    return rep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--quick", action="store_true", help="one strength per effect")
    ap.add_argument("--no-timing", action="store_true", help="skip the 10-trial timing run")
    ap.add_argument(
        "--store",
        help="keep logs and re-simulations in this folder and reuse them (one tree's simulator: "
        "see bench_gap_independent.py)",
    )
    args = ap.parse_args()
    cache = DiskCache(Path(args.store) / "resim") if args.store else Cache()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.store) / "logs" if args.store else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        for name, strengths in STRENGTHS.items():
            for values in strengths[:1] if args.quick else strengths:
                rep = run((name, values), args.trials, args.seed, args.jobs, cache, root)
                top = rep["ranking"][0]
                rows.append(
                    (
                        name,
                        values,
                        top["effect"],
                        rep["verdict"],
                        rep["status"],
                        top["shrink"],
                        rep["where"]["gap"],
                    )
                )
                print(
                    f"{name:22s} {values!s:42s} → top {top['effect']:22s} "
                    f"shrink {100 * top['shrink']:5.1f}%  verdict {rep['verdict']} "
                    f"({rep['status']}; gap {rep['where']['gap']:.2f}, median trial "
                    f"{np.median([t['heldout_gap_nominal'] for t in rep['trials']]):.3f})",
                    flush=True,
                )
        for label, effect, extra in (
            ("none", None, None),
            ("frame ringing (not in library)", None, [FrameRinging]),
        ):
            rep = run(effect, args.trials, args.seed, args.jobs, cache, root, extra)
            top = rep["ranking"][0]
            print(
                f"{label:65s} → top {top['effect']:22s} shrink {100 * top['shrink']:5.1f}%  "
                f"verdict {rep['verdict']} ({rep['status']}; gap {rep['where']['gap']:.2f}, "
                f"median trial {np.median([t['heldout_gap_nominal'] for t in rep['trials']]):.3f})",
                flush=True,
            )
        elapsed = time.perf_counter() - start
        names = list(STRENGTHS)
        print("\nconfusion matrix: rows withheld, columns top-ranked (counts over strengths)")
        m = np.zeros((len(names), len(names)), dtype=int)
        for withheld, _, top, *_ in rows:
            m[names.index(withheld), names.index(top)] += 1
        short = [n[:6] for n in names]
        print(" " * 23 + " ".join(f"{s:>6s}" for s in short))
        for i, n in enumerate(names):
            print(f"{n:22s} " + " ".join(f"{x:6d}" for x in m[i]))
        correct = sum(1 for w, _, top, *_ in rows if w == top)
        named = sum(1 for w, _, _, verdict, *_ in rows if verdict == w)
        wrong = sum(1 for w, _, _, verdict, *_ in rows if verdict not in (None, w))
        ok50 = sum(1 for w, _, top, _, _, shrink, _ in rows if w == top and shrink >= 0.5)
        print(
            f"\ntop-ranked = withheld: {correct}/{len(rows)}; with held-out shrink ≥ 50%: "
            f"{ok50}/{len(rows)}; verdict names the withheld effect: {named}/{len(rows)}; "
            f"verdict names another effect: {wrong}/{len(rows)}"
        )
        print(
            f"confusion runs: {elapsed:.0f} s, {cache.misses} re-simulations "
            f"({cache.hits} from the cache), {os.cpu_count()} cores"
        )
        if not args.no_timing:
            folder = generate(
                Path(tmp) / "timing",
                ("rotor-drag", {"coefficient": 0.05}),
                n=10,
                seed=args.seed + 100,
                jobs=args.jobs,
            )
            t0 = time.perf_counter()
            rep, _ = diagnose(folder, jobs=args.jobs, cache=Cache(), progress=False)
            print(
                f"\n10 trials against the whole library ({len(rep['ranking'])} effects), cold "
                f"cache: {time.perf_counter() - t0:.0f} s ({rep['simulations']} "
                f"re-simulations, {os.cpu_count()} cores); verdict {rep['verdict']}"
            )


if __name__ == "__main__":
    main()
