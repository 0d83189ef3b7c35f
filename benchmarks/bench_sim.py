"""Speed benchmark of the simulator core (not a test: it prints its figures).

Measures, on one core, simulated seconds per wall-clock second for
  1. a 3 s collision trial (the §3.5 Figure 3–5 scenario: Navi at 2 m/s, ψ = 45°, ζ = 25°,
     with friction, which has a sequence of impacts and sliding contacts; controllers at
     200 Hz, recorded at 200 Hz, classification included), and
  2. 10 s of closed-loop hover at 200 Hz (no recording),
and, in the same run, RotorPy (PyPI ``rotorpy``, ``pip install -e .[bench]``) on 10 s of hover
at 200 Hz with its own SE3 controller, started exactly at the hover point, both through its
``Environment.run`` and through a bare ``Multirotor.step`` loop (its fastest use). Targets
(issue 26): the collision trial ≥ 150× real time; our hover ≥ 300× real time and ≥ 100×
RotorPy's.

Each figure is the best of ``--repeat`` runs, both in wall-clock time and in CPU time (the
process's, which a shared machine's load disturbs far less), with the load average beside it.
The trajectory fingerprint (a SHA-256 of every recorded sample's bytes, of the collision trial
and of the hover) is checked against FINGERPRINTS, what the code gave before the kernel was
made faster: the same figures to the last bit. ``--profile`` adds where the time goes (cProfile
over one collision trial and one hover in CPU time, own time grouped by part).

Usage: python benchmarks/bench_sim.py [--repeat N] [--profile] [--out FILE]
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import os
import platform
import pstats
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

# SHA-256 (first 16 hex digits) of the recorded trajectories on x86-64 Linux, from the code as
# it was before issue 26's changes (3dd3445): they must not change.
FINGERPRINTS = {"collision": "5f1e552fe0a21afb", "hover": "bb1a6d339d430784"}


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def _best_of(fn, repeat: int) -> tuple[float, float]:
    """(best wall-clock s, best CPU s) of ``repeat`` runs of ``fn``."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def _fingerprint(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def _collision_setup():
    from sitl.scenario import load_scenario
    from sitl.trial import run_trial
    from sitl.vehicle import load_vehicle

    name, sc, _ = load_scenario("fig3-5")
    vehicle = load_vehicle(name)
    sc = replace(sc, duration=3.0)
    return lambda: run_trial(vehicle, sc, record_dt=0.005)


def bench_collision(repeat: int) -> tuple[float, float, dict, str]:
    """(× real time wall, × real time CPU, integrator stats, fingerprint)."""
    trial = _collision_setup()
    result = trial()  # warm-up: compile / load the cache
    simulated = result.t[-1] - result.t[0]  # the whole 3 s: this run does not stop at a crash
    wall, cpu = _best_of(trial, repeat)
    stats = result.integrator | {"contacts": len(result.contacts), "simulated_s": simulated}
    r = result
    fp = _fingerprint(r.t, r.position, r.velocity, r.quaternion, r.rates, r.rotor_speeds,
                      r.normal_force, r.friction)  # fmt: skip
    return simulated / wall, simulated / cpu, stats, fp


def _hover_run():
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
        states = np.empty((2000, 17))
        for k in range(2000):
            sim.step(0.005, pilot.update())
            states[k] = sim.y
        return states

    return run


def bench_hover(repeat: int) -> tuple[float, float, str]:
    """(× real time wall, × real time CPU, fingerprint)."""
    run = _hover_run()
    states = run()
    wall, cpu = _best_of(run, repeat)
    return 10.0 / wall, 10.0 / cpu, _fingerprint(states)


# where the time goes: own time (cProfile's tottime) of each function, grouped by part
PARTS = (
    ("physics kernel (compiled)", ("sitl/physics/",)),
    ("controllers (sitl/control)", ("sitl/control/",)),
    ("simulator, Python side", ("sitl/simulator.py", "sitl/effects.py")),
    ("trial loop and summary", ("sitl/trial.py", "sitl/classify.py", "sitl/rotations.py")),
    ("numpy", ("numpy/",)),
)


def profile(fn) -> str:
    """Own time of one run of ``fn`` by part (a share of the profiled total) and its top five
    functions."""
    prof = cProfile.Profile(time.process_time)  # CPU time: what the load's preemptions leave out
    prof.enable()
    fn()
    prof.disable()
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())
    by_part = dict.fromkeys([p for p, _ in PARTS] + ["other (builtins, Python)"], 0.0)
    rows = []
    for (path, line, name), v in st.stats.items():
        part = next((p for p, keys in PARTS if any(k in path for k in keys)),
                    "other (builtins, Python)")  # fmt: skip
        by_part[part] += v[2]
        rows.append((v[2], v[0], f"{Path(path).name}:{line}({name})"))
    out = [f"    {part:<28} {100 * t / total:5.1f} %" for part, t in by_part.items()]
    out.append("    top functions by own time (calls):")
    for t, calls, where in sorted(rows, reverse=True)[:5]:
        out.append(f"      {100 * t / total:5.1f} %  {where} ({calls})")
    return "\n".join(out)


def bench_rotorpy(repeat: int) -> dict[str, tuple[float, float]] | None:
    """Per way of running RotorPy: (best wall s, best CPU s) of 10 s of hover."""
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
        "Environment.run": _best_of(environment, repeat),
        "Multirotor.step loop": _best_of(bare_loop, repeat),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per figure; the best is kept")
    ap.add_argument("--profile", action="store_true", help="also print where the time goes")
    ap.add_argument("--out", help="also write the output to this file")
    args = ap.parse_args()
    lines: list[str] = []

    def say(text: str) -> None:
        print(text, flush=True)
        lines.append(text)

    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    machine = platform.processor() or platform.machine()
    say(f"machine: {machine}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"best of {args.repeat}; {_load()} at the start")  # fmt: skip
    collision, collision_cpu, stats, fp_c = bench_collision(args.repeat)
    say(f"collision trial, 3 s (fig3-5, 200 Hz):  {collision:7.1f}x real time wall, "
        f"{collision_cpu:7.1f}x CPU ({3e3 / collision_cpu:.1f} ms CPU a trial)   "
        f"(target >= 150x; {_load()})")  # fmt: skip
    say(f"  integrator: {stats}")
    hover, hover_cpu, fp_h = bench_hover(args.repeat)
    say(f"hover, 10 s closed loop at 200 Hz:      {hover:7.1f}x real time wall, "
        f"{hover_cpu:7.1f}x CPU ({1e4 / hover_cpu:.1f} ms CPU a run)   "
        f"(target >= 300x; {_load()})")  # fmt: skip
    for what, fp in (("collision", fp_c), ("hover", fp_h)):
        verdict = "the same as before" if fp == FINGERPRINTS[what] else (
            f"DIFFERS from {FINGERPRINTS[what]}")  # fmt: skip
        say(f"trajectory fingerprint, {what}: {fp} ({verdict})")
    if args.profile:
        say("where the time goes, own time by part (cProfile, one run):")
        say("  collision trial:")
        say(profile(_collision_setup()))
        say("  hover:")
        say(profile(_hover_run()))
    rotorpy = bench_rotorpy(max(1, args.repeat // 2))
    if rotorpy is None:
        say("RotorPy not installed (pip install -e .[bench]): no comparison")
    else:
        from importlib.metadata import version

        say(f"RotorPy {version('rotorpy')}, 10 s hover at 200 Hz, SE3Control ({_load()}):")
        for how, (wall, cpu) in rotorpy.items():
            say(f"  {how:<22} {10.0 / wall:6.2f}x real time wall, {10.0 / cpu:6.2f}x CPU   "
                f"ours/RotorPy = {hover * wall / 10.0:6.1f}x wall, {hover_cpu * cpu / 10.0:6.1f}x "
                "CPU   (target >= 100x)")  # fmt: skip
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")
    if any(fp != FINGERPRINTS[w] for w, fp in (("collision", fp_c), ("hover", fp_h))):
        sys.exit(1)


if __name__ == "__main__":
    main()
