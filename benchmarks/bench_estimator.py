"""How well the SITL autopilot's estimator tracks the truth in hover (not a test: it prints).

For each seed, the §4.2.2 start point is held for ``--seconds`` of simulated time with the IMU
noise on and the controllers flying on the estimate (sitl.sensors.estimator); printed per seed:
the attitude error (angle between the true and estimated attitude) RMS and maximum after the
first second, the position error maximum, and how far the vehicle wandered from the start
point. PX4's EKF2 holds attitude within a few tenths of a degree in hover.

Usage: python benchmarks/bench_estimator.py [--seeds 5] [--seconds 10]
"""

from __future__ import annotations

import argparse

import numpy as np

from sitl.control.gains import load_controllers
from sitl.server.server import ServerOptions, SitlServer
from sitl.server.sitl_scenario import load_sitl_scenario
from sitl.vehicle import load_vehicle


def hover(seed: int, seconds: float) -> tuple[float, float, float, float]:
    sc = load_sitl_scenario("experiment")
    sc.target = None
    opts = ServerOptions(endpoints=(), clock="free", quiet=True, noise=True, estimate=True,
                         seed=seed)  # fmt: skip
    server = SitlServer(load_vehicle(sc.vehicle), load_controllers(), sc, opts)
    start = np.asarray(sc.start, dtype=float)
    att, pos, wander = [], [], []
    while server.sim.t < seconds - 1e-9:
        server.step()
        if server.sim.t < 1.0:
            continue
        dot = abs(float(np.dot(server.sim.y[6:10], server.estimator.q)))
        att.append(np.degrees(2.0 * np.arccos(min(1.0, dot))))
        pos.append(np.linalg.norm(server.estimator.position - server.sim.y[0:3]))
        wander.append(np.linalg.norm(server.sim.y[0:3] - start))
    a = np.array(att)
    return float(np.sqrt(np.mean(a**2))), float(a.max()), max(pos), max(wander)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    print(f"bench_estimator: hover {args.seconds:g} s, noise on, flying on the estimate")
    for seed in range(1, args.seeds + 1):
        rms, peak, pos, wander = hover(seed, args.seconds)
        print(f"  seed {seed}: attitude error RMS {rms:.2f}°, max {peak:.2f}°; position error "
              f"max {pos * 1e3:.1f} mm; wander from the start {wander * 1e3:.0f} mm")  # fmt: skip


if __name__ == "__main__":
    main()
