"""The SITL's protocol fuzzer at length (tests.protocol_fuzz): random valid and invalid client
sequences against the real server, both autopilot personalities, several clients at once.
Prints and writes to benchmarks/results/sitl_fuzz.txt: sequences run, clients at once, messages
sent, replies checked per kind, and SITL exits (target 0).

    nice -n 5 .venv/bin/python benchmarks/bench_sitl_fuzz.py [--seeds 20] [--sequences 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.protocol_fuzz import Fuzzer, FuzzError

RESULTS = Path(__file__).resolve().parent / "results" / "sitl_fuzz.txt"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds per personality (0 … n−1)")
    ap.add_argument("--sequences", type=int, default=5, help="sequences per seed")
    ap.add_argument("--length", type=int, default=60, help="ticks per sequence")
    ap.add_argument("--clients", type=int, default=4, help="clients at once")
    args = ap.parse_args(argv)
    if min(args.seeds, args.sequences, args.length, args.clients) < 1:
        ap.error("--seeds, --sequences, --length and --clients must each be at least 1")
    lines = [f"{'autopilot':10} {'seeds':>5} {'sequences':>9} {'clients':>7} {'messages':>8} "
             f"{'sim s':>7} {'exits':>5} {'failures':>8} {'wall s':>7}"]  # fmt: skip
    failures: list[str] = []
    for autopilot in ("px4", "ardupilot"):
        seqs = messages = exits = failed = 0
        sim = 0.0
        kinds: Counter = Counter()
        start = time.perf_counter()
        for seed in range(args.seeds):
            fuzzer = Fuzzer(seed, autopilot, clients=args.clients)
            try:
                fuzzer.run(args.sequences, args.length)
            except FuzzError as exc:
                failed += 1
                failures.append(f"{autopilot}: {exc}")
            st = fuzzer.stats
            seqs, messages, exits = seqs + st.sequences, messages + st.messages, exits + st.exits
            sim += fuzzer.server.sim.t
            kinds += st.kinds
        wall = time.perf_counter() - start
        lines.append(f"{autopilot:10} {args.seeds:5d} {seqs:9d} {args.clients:7d} {messages:8d} "
                     f"{sim:7.0f} {exits:5d} {failed:8d} {wall:7.1f}")  # fmt: skip
        lines.append("  sent: " + ", ".join(f"{k} {n}" for k, n in kinds.most_common()))
    lines += [f"FAILED {f}" for f in failures]
    text = "\n".join(lines)
    print(text)
    cmd = "nice -n 5 .venv/bin/python benchmarks/bench_sitl_fuzz.py " + " ".join(
        argv or sys.argv[1:]
    )
    RESULTS.write_text(f"# {cmd.strip()}\n{text}\n")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
