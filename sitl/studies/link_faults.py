"""Collision detection through a faulty link: dropped, delayed and reordered datagrams.

A fixed set of collisions (Table 5–2 draws, ``seed``) is flown by the SITL with the onboard core
in-process behind a :class:`bridge.links.FaultyLink`, once per fault case; each case reports the
detection rate (the collision flag set within 50 ms of first contact, the thesis's Δt_R,MAX) and
the median and worst detection delay, and the recovery success. The fault draws are seeded too.

Run it with ``crp study link-faults [--trials 40] [--seed 1]``.
"""

from __future__ import annotations

import math

import numpy as np

from crp_onboard.messages import FINISHED, HANDED_BACK, Phase

CASES = {
    "clean": {},
    "5% loss": {"drop": 0.05},
    "20% loss": {"drop": 0.20},
    "50% loss": {"drop": 0.50},
    "0-20 ms jitter": {"jitter": 4},
    "reordering bursts (20%)": {"reorder": 0.20, "jitter": 1},
}
WINDOW = 0.050  # s: Δt_R,MAX of §5.1


def one(trial, faults: dict, seed: int) -> dict:
    from crp_onboard.params import load_params
    from sitl.server.sitl_scenario import SitlScenario
    from sitl.studies.flight import fly
    from sitl.studies.montecarlo import RECOVERY_LIMIT, _scenario

    sc = _scenario(trial, RECOVERY_LIMIT + 1.0)
    ss = SitlScenario(kind="collision", vehicle=trial.vehicle, description="link faults",
                      wall_distance=sc.wall_distance, collision=sc)  # fmt: skip
    params = load_params()

    # RECOVERED is one sample's status (the hand-back follows): a lost one is told by the next
    ended = FINISHED | HANDED_BACK

    def done(f) -> bool:
        last = f.status[-1] if f.status else None
        return (last is not None and last.phase in ended) or f.t[-1] > RECOVERY_LIMIT + 0.5

    link = dict(faults, seed=seed) if faults else None
    f = fly(ss, RECOVERY_LIMIT + 1.0, companion="inprocess", noise=False, params=params,
            ground=False, until=done, faults=link)  # fmt: skip
    t_c, t_d = f.first_contact, f.detection_time()
    end = next((m for m in f.status if m.phase in ended), None)
    return {
        "collided": not math.isnan(t_c),
        "detected": not math.isnan(t_d) and t_d - t_c <= WINDOW,
        "delay_ms": 1e3 * (t_d - t_c) if not math.isnan(t_d) else math.nan,
        "recovered": end is not None and end.phase != Phase.ABORTED,
    }


def _one_task(task) -> dict:
    return one(*task)


def study(trials: int = 40, seed: int = 1, jobs: int | None = None, scheduler=None,
          progress: bool = True) -> dict[str, dict]:  # fmt: skip
    """Per fault case: detection rate, median and worst delay, recovery rate. The fault draws of
    trial ``i`` are seeded ``seed + 1000 + i``."""
    from sitl.runner import Workers, run_map
    from sitl.studies.montecarlo import draw_trials

    ts = draw_trials(trials, seed, "full")
    tasks = [(t, faults, seed + 1000 + t.index) for faults in CASES.values() for t in ts]
    flat = run_map(_one_task, tasks, "link faults", Workers(jobs, scheduler), progress)
    out = {}
    for k, name in enumerate(CASES):
        rows = flat[k * len(ts) : (k + 1) * len(ts)]
        hit = [r for r in rows if r["collided"]]
        delays = np.array([r["delay_ms"] for r in hit if r["detected"]])
        out[name] = {
            "collisions": len(hit),
            "detection_rate": sum(r["detected"] for r in hit) / max(1, len(hit)),
            "median_delay_ms": float(np.median(delays)) if delays.size else math.nan,
            "max_delay_ms": float(delays.max()) if delays.size else math.nan,
            "recovery_rate": sum(r["recovered"] for r in hit) / max(1, len(hit)),
        }
    return out


def run_cli(args) -> int:
    """``crp study link-faults``."""
    res = study(args.trials, args.seed, args.jobs, args.scheduler)
    print(f"{'case':<26}{'detected':>10}{'median delay':>14}{'max delay':>11}{'recovered':>11}")
    for name, r in res.items():
        print(f"{name:<26}{r['detection_rate']:>9.0%} {r['median_delay_ms']:>11.1f} ms"
              f"{r['max_delay_ms']:>8.1f} ms{r['recovery_rate']:>10.0%}")  # fmt: skip
    print(
        f"({args.trials} collisions of Table 5-2, seed {args.seed}; detected = flag within 50 ms)"
    )
    return 0
