"""Speed benchmark of the simulator core (not a test: it prints its figures).

Measures, on one core, simulated seconds per wall-clock second for
  1. a 3 s collision trial (the §3.5 Figure 3–5 scenario: Navi at 2 m/s, ψ = 45°, ζ = 25°,
     with friction, which has a sequence of impacts and sliding contacts; controllers at
     200 Hz, recorded at 200 Hz, classification included), and
  2. 10 s of closed-loop hover at 200 Hz (no recording),
and, in the same run, RotorPy (PyPI ``rotorpy``, ``pip install -e .[bench]``) on 10 s of hover
at 200 Hz with its own SE3 controller, started exactly at the hover point, both through its
``Environment.run`` and through a bare ``Multirotor.step`` loop (its fastest use). Targets: the
collision trial ≥ 50× real time; our hover ≥ 20× RotorPy's.

Usage: python benchmarks/bench_sim.py [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import replace

import numpy as np


def _best_of(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_collision(repeat: int) -> tuple[float, dict]:
    from sitl.scenario import load_scenario
    from sitl.trial import run_trial
    from sitl.vehicle import load_vehicle

    name, sc, _ = load_scenario("fig3-5")
    vehicle = load_vehicle(name)
    sc = replace(sc, duration=3.0)
    result = run_trial(vehicle, sc, record_dt=0.005)  # warm-up: compile / load the cache
    simulated = result.t[-1] - result.t[0]  # the whole 3 s: this run does not stop at a crash
    wall = _best_of(lambda: run_trial(vehicle, sc, record_dt=0.005), repeat)
    stats = result.integrator | {"contacts": len(result.contacts), "simulated_s": simulated}
    return simulated / wall, stats


def bench_hover(repeat: int) -> float:
    from sitl.control.autopilot import Autopilot
    from sitl.control.gains import load_controllers
    from sitl.simulator import Simulator
    from sitl.vehicle import load_vehicle

    vehicle = load_vehicle("navi")
    controllers = load_controllers()

    def run():
        sim = Simulator(vehicle)
        pilot = Autopilot(sim, controllers)
        sim.reset(position=(0.0, 0.0, -2.0))
        for _ in range(2000):
            sim.step(0.005, pilot.update())

    run()
    return 10.0 / _best_of(run, repeat)


def bench_rotorpy(repeat: int) -> dict[str, float] | None:
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.environments import Environment
        from rotorpy.trajectories.hover_traj import HoverTraj
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
        from rotorpy.wind.default_winds import NoWind
    except ImportError:
        return None

    hover_omega = np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"]))

    def initial_state():
        return {
            "x": np.zeros(3),
            "v": np.zeros(3),
            "q": np.array([0.0, 0.0, 0.0, 1.0]),
            "w": np.zeros(3),
            "wind": np.zeros(3),
            "rotor_speeds": np.full(4, hover_omega),
        }

    def environment():
        env = Environment(
            vehicle=Multirotor(quad_params, initial_state=initial_state()),
            controller=SE3Control(quad_params),
            trajectory=HoverTraj(),
            wind_profile=NoWind(),
            sim_rate=200,
        )
        env.run(t_final=10.0, terminate=False, plot=False)

    def bare_loop():
        vehicle = Multirotor(quad_params, initial_state=initial_state())
        controller, trajectory, wind = SE3Control(quad_params), HoverTraj(), NoWind()
        state = initial_state()
        u = controller.update(0.0, state, trajectory.update(0.0))
        for k in range(2000):
            t = (k + 1) * 0.005
            state["wind"] = wind.update(t, state["x"])
            state = vehicle.step(state, u, 0.005)
            u = controller.update(t, state, trajectory.update(t))

    return {
        "Environment.run": 10.0 / _best_of(environment, repeat),
        "Multirotor.step loop": 10.0 / _best_of(bare_loop, repeat),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per figure; the best is kept")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    print(
        f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}"
    )
    collision, stats = bench_collision(args.repeat)
    print(f"collision trial, 3 s (fig3-5, 200 Hz):  {collision:7.1f}x real time   (target >= 50x)")
    print(f"  integrator: {stats}")
    hover = bench_hover(args.repeat)
    print(f"hover, 10 s closed loop at 200 Hz:      {hover:7.1f}x real time")
    rotorpy = bench_rotorpy(max(1, args.repeat // 2))
    if rotorpy is None:
        print("RotorPy not installed (pip install -e .[bench]): no comparison")
        return
    from importlib.metadata import version

    print(f"RotorPy {version('rotorpy')}, 10 s hover at 200 Hz, SE3Control:")
    for how, speed in rotorpy.items():
        print(
            f"  {how:<22} {speed:7.2f}x real time   ours/RotorPy = {hover / speed:6.1f}x"
            "   (target >= 20x)"
        )


if __name__ == "__main__":
    main()
