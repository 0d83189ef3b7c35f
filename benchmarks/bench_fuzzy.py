"""Speed benchmark of the onboard Mamdani engine (not a test: it prints its figures).

Times ``MamdaniSystem.evaluate`` on the 4-input, 2-rule-set CRI system of thesis §5.3.3 /
Table 5–1 (the flight sets of params/pipeline.toml, or a file given with ``--toml``), one call at
a time with ``time.perf_counter_ns`` over ``--n`` (20 000) varied, seeded inputs after a
warm-up, and reports p50 and p99; then the mean over a tight loop of the same inputs. The same
is done for scikit-fuzzy's ``ControlSystemSimulation`` built from the same spec (far slower, so
over ``--n-skfuzzy`` inputs). Target: ours under 30 µs per evaluation (p50 and mean); the exit
status is 1 when it is missed.

Usage: python benchmarks/bench_fuzzy.py [--n 20000] [--n-skfuzzy 1000] [--toml FILE]
"""

from __future__ import annotations

import argparse
import gc
import platform
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the backport the project depends on there
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the shared spec and skfuzzy builder live in the tests

from crp_onboard.fuzzy import MamdaniSystem, from_dict  # noqa: E402
from tests.test_fuzzy import CRI_SPEC, SkfuzzyCri  # noqa: E402

TARGET_US = 30.0


def varied_inputs(spec: dict[str, Any], n: int, seed: int) -> list[list[float]]:
    """Seeded inputs spread over each universe plus 10 % beyond it (exercises clamping)."""
    rng = np.random.default_rng(seed)
    cols = []
    for var in spec["inputs"].values():
        lo, hi = var["universe"]
        margin = 0.1 * (hi - lo)
        cols.append(rng.uniform(lo - margin, hi + margin, n))
    return np.column_stack(cols).tolist()


def time_per_call(fn: Callable[[list[float]], float], xs: Sequence[list[float]]) -> np.ndarray:
    """Per-call wall time in µs, GC paused so that a collection is not billed to one call."""
    clock = time.perf_counter_ns
    out = np.empty(len(xs))
    gc.disable()
    try:
        for i, x in enumerate(xs):
            t0 = clock()
            fn(x)
            out[i] = clock() - t0
    finally:
        gc.enable()
    return out / 1e3


def time_tight_loop(fn: Callable[[list[float]], float], xs: Sequence[list[float]]) -> float:
    """Mean µs per call over a loop with no per-call timing."""
    t0 = time.perf_counter()
    for x in xs:
        fn(x)
    return (time.perf_counter() - t0) / len(xs) * 1e6


def timer_overhead_us(n: int = 20000) -> float:
    clock = time.perf_counter_ns
    ts = []
    for _ in range(n):
        t0 = clock()
        ts.append(clock() - t0)
    return float(np.median(ts)) / 1e3


def report(name: str, per_call: np.ndarray, mean: float) -> None:
    p50, p99 = np.percentile(per_call, [50, 99])
    print(
        f"  {name:<34} p50 {p50:9.2f} µs   p99 {p99:9.2f} µs   max {per_call.max():9.1f} µs"
        f"   tight-loop mean {mean:9.2f} µs   (n = {per_call.size})"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="evaluations of ours (≥ 20 000)")
    ap.add_argument("--n-skfuzzy", type=int, default=1000, help="evaluations of skfuzzy")
    ap.add_argument("--toml", type=Path, help="a fuzzy.toml in the from_dict layout")
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument(
        "--test-spec",
        action="store_true",
        help="the test suite's stand-in sets instead of params/pipeline.toml",
    )
    args = ap.parse_args()

    if args.toml is not None:
        spec = tomllib.loads(args.toml.read_text())
        spec = spec.get("fuzzy", spec)  # a pipeline file, or a bare fuzzy system
        source = str(args.toml)
    elif args.test_spec:
        spec = CRI_SPEC
        source = "tests/test_fuzzy.py CRI_SPEC"
    else:
        from crp_onboard.params import load_params

        params = load_params()
        spec, source = params.fuzzy, f"{params.source} [fuzzy]"
    system: MamdaniSystem = from_dict(spec)

    print(
        f"bench_fuzzy: {platform.machine()}, {platform.processor() or 'cpu ?'}, "
        f"Python {platform.python_version()}, numpy {np.__version__}"
    )
    print(
        f"system: {source}; inputs {system.input_names}; {len(system.rules)} rules "
        f"(rule sets {system.rule_sets}); output grid {system.grid.size} points"
    )
    print(f"timer overhead (perf_counter_ns pair, median): {timer_overhead_us():.3f} µs")

    xs = varied_inputs(spec, args.n, args.seed)
    warm = varied_inputs(spec, 2000, args.seed + 1)
    for x in warm:
        system.evaluate(x)
    per_call = time_per_call(system.evaluate, xs)
    mean = time_tight_loop(system.evaluate, xs)
    print("ours (crp_onboard.fuzzy):")
    report("MamdaniSystem.evaluate", per_call, mean)
    p50 = float(np.percentile(per_call, 50))
    ok = p50 < TARGET_US and mean < TARGET_US
    print(f"  target < {TARGET_US:.0f} µs per evaluation: {'PASS' if ok else 'FAIL'}")
    if system.no_fire_count:
        print(f"  note: {system.no_fire_count} evaluations fired no rule")

    try:
        import networkx  # noqa: F401
        import skfuzzy
    except ImportError as exc:
        print(f"skfuzzy comparison skipped ({exc}); pip install scikit-fuzzy networkx")
        return 0 if ok else 1
    with warnings.catch_warnings():
        # skfuzzy 0.5 passes np.maximum a positional out argument, deprecated by numpy 2.
        warnings.simplefilter("ignore", DeprecationWarning)
        ref = SkfuzzyCri(spec)
        n_sk = min(args.n_skfuzzy, len(xs))
        for x in warm[:50]:
            ref.evaluate(x)
        sk_call = time_per_call(ref.evaluate, xs[:n_sk])
        sk_mean = time_tight_loop(ref.evaluate, xs[n_sk : 2 * n_sk] or xs[:n_sk])
        diffs = [system.evaluate(x) - ref.evaluate(x) for x in xs[:200]]
    print(f"scikit-fuzzy {skfuzzy.__version__} (control API, universes of 2001 samples):")
    report("ControlSystemSimulation.compute", sk_call, sk_mean)
    speedup = float(np.percentile(sk_call, 50)) / p50
    print(
        f"  ours is {speedup:.0f}× faster at p50; max |CRI difference| over 200 inputs "
        f"{max(abs(d) for d in diffs):.2e}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
