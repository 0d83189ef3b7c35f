"""crp gap's shortcuts that save re-simulations: shared nominal runs and early stopping.

Each must leave the diagnosis's numbers as they were: a family's nominal point is the vehicle
without it bit for bit (so one re-simulation serves every family's), and the continuous fit of
a candidate stops after its first stage only when nothing simulated helps it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sitl.gap import fit
from sitl.gap.candidates import LIBRARY
from sitl.gap.diagnose import Resimulations, load_trials
from sitl.gap.manifest import load_manifest
from sitl.gap.resim import resimulate
from sitl.gap.synthetic import generate
from sitl.runner import Workers
from sitl.vehicle import load_vehicle


@pytest.fixture(scope="module")
def one_trial(tmp_path_factory):
    folder = generate(tmp_path_factory.mktemp("one"), None, n=3, seed=11, noise=False)
    return load_trials(load_manifest(folder))[0]


def _arrays(log) -> dict[str, np.ndarray]:
    return {
        f.name: getattr(log, f.name)
        for f in dataclasses.fields(log)
        if isinstance(getattr(log, f.name), np.ndarray)
    }


def _same(a, b) -> bool:
    x, y = _arrays(a), _arrays(b)
    return x.keys() == y.keys() and all(
        x[k].shape == y[k].shape and np.array_equal(x[k], y[k], equal_nan=True) for k in x
    )


FAST = ("contact-thrust-loss", "motor-dynamics", "imu-latency", "mass-properties")


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=() if n in FAST else pytest.mark.slow) for n in LIBRARY]
)
def test_a_family_at_its_nominal_point_flies_as_the_vehicle_without_it(name, one_trial):
    navi = load_vehicle("navi")
    plain = resimulate(one_trial.setup, (), None)
    at_nominal = resimulate(one_trial.setup, [(name, LIBRARY[name].nominal(navi))], None)
    assert _same(plain, at_nominal)
    off = dict(LIBRARY[name].grid(navi)[-1])
    assert off != LIBRARY[name].nominal(navi)


def test_nominal_points_share_one_resimulation(one_trial):
    navi = load_vehicle("navi")
    s = one_trial.setup
    with Resimulations(Workers(1, None), None, progress=False) as runner:
        tasks = [(s, [(n, LIBRARY[n].nominal(navi))], None) for n in FAST]
        logs = runner.run(tasks, "nominal points")
        assert runner.simulated == 1 and all(log is logs[0] for log in logs)
        # on top of a selection the selection alone is the shared run; a point off nominal is not
        sel = ("rotor-drag", {"coefficient": 0.05})
        (a,) = runner.run([(s, [sel], None)], "selected")
        b, c = runner.run(
            [(s, [sel, ("imu-latency", LIBRARY["imu-latency"].nominal(navi))], None),
             (s, [sel, ("imu-latency", {"latency": 10.0, "filter": 0.0})], None)],
            "on top",
        )  # fmt: skip
        assert b is a and c is not a and runner.simulated == 3
        assert runner.by_stage == {"nominal points": 1, "selected": 1, "on top": 1}


def _toy(gain: float):
    """A 1-parameter candidate on 6 trials of 40 bins each, every bin's residual
    3 − 2.5·gain·exp(−(x − 1.6)²): with a small ``gain`` no point helps much, with
    ``gain`` 1 the gap is within noise (mean z² below 1) only within 0.47 of x = 1.6, between
    two grid points."""
    n, bins = 6, 40
    tau = [np.linspace(-0.2, 0.6, bins) for _ in range(n)]
    calls = []

    def z_of(x: float) -> list[np.ndarray]:
        level = 3.0 - gain * 2.5 * np.exp(-((x - 1.6) ** 2))
        return [np.full(bins, level) + 0.01 * i for i in range(n)]

    def evaluate(values):
        calls.append(values["x"])
        z = z_of(values["x"])
        return np.array([float(np.mean(zi**2)) - 1.0 for zi in z]), z

    grid = [{"x": x} for x in (0.0, 1.0, 2.0)]
    gaps = np.array([evaluate(p)[0] for p in grid])
    calls.clear()
    f = fit.leave_one_out("toy", grid, gaps, nominal=0)
    return f, evaluate, tau, calls


def test_a_hopeless_candidate_stops_after_its_first_stage():
    f, evaluate, tau, calls = _toy(gain=0.02)
    union, search = fit.optimize(f, evaluate, {"x": (0.0, 10.0)}, 10, tau)
    assert search.stopped_early and union.shrink < fit.HOPELESS_SHRINK
    stopped = len(calls)
    f, evaluate, tau, calls = _toy(gain=0.02)
    _, full = fit.optimize(f, evaluate, {"x": (0.0, 10.0)}, 10, tau, early_stop=False)
    assert not full.stopped_early and len(calls) > stopped


def test_a_candidate_that_helps_runs_every_stage():
    f, evaluate, tau, _ = _toy(gain=1.0)
    union, search = fit.optimize(f, evaluate, {"x": (0.0, 10.0)}, 10, tau)
    assert not search.stopped_early
    assert union.shrink > fit.NAME_SHRINK and union.best_values["x"] == pytest.approx(1.6, abs=0.47)


def test_the_screen_first_flies_the_span_at_half_resolution():
    from sitl.gap.diagnose import _first_points

    navi = load_vehicle("navi")
    for name, cand in LIBRARY.items():
        grid = cand.grid(navi)
        nominal = grid.index(cand.nominal(navi))
        first = _first_points(cand, navi, grid, nominal)
        assert nominal in first and first == sorted(set(first)), name
        for p in cand.parameters:
            axis = p.grid_for(navi)
            # both ends of every parameter's grid are screened first
            seen = {grid[k][p.name] for k in first}
            assert {axis[0], axis[-1]} <= seen, (name, p.name)
    thrust = LIBRARY["contact-thrust-loss"]
    grid = thrust.grid(navi)
    assert len(_first_points(thrust, navi, grid, grid.index(thrust.nominal(navi)))) < len(grid)
