"""The away-from-the-wall study of docs/recovery.md §7: what the away stage can give at best.

    python -m sitl.studies.away_study --trials 200 --distance 0.10 --tilt 0.25 --truth

Flies the first ``--trials`` trials of ``crp montecarlo --campaign full`` (Table 5–2 draws of
``--seed``, our IMU noise unless ``--perfect``) with the release law's away stage on
(``away_distance``, ``away_tilt``, ``away_rebound`` of params/pipeline.toml replaced), and prints
the campaign's headline figures. With ``--truth`` the away stage is told the *true* distance the
CM has moved along the true wall normal since first contact (the simulator's, exactly what the
campaign's ``drift_away_from_wall`` measures at completion) instead of its IMU-only lower bound
(crp_onboard.away): an oracle no sensor gives, which bounds what any estimate of the distance
could achieve with the same manoeuvre (tilt toward ê_N until the distance is reached, then
upright).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from crp_onboard.away import AwayFromWall
from crp_onboard.params import load_params
from sitl.runner import Workers, run_map
from sitl.studies.montecarlo import draw_trials, run_full_trial, summarize


class TrueAway(AwayFromWall):
    """The away stage's distance, from the simulator: the CM's displacement (m) along the true
    wall normal since the first sample in contact (as ``run_full_trial`` measures the drift
    away from the wall)."""

    def __init__(self, server, imu_position):
        super().__init__(imu_position)
        self.server = server
        self.start: np.ndarray | None = None  # the CM (NED, m) at the first contact's sample
        server.after_step.append(self._note_contact)

    def _note_contact(self, server) -> None:
        if self.start is None and server.sim.contacts:
            self.start = np.array(server.sim.state.position, dtype=float)

    def reset(self, s, e_n) -> None:
        self.e_n = np.asarray(e_n, dtype=float)  # the setpoint's tilt still goes along ê_N

    def update(self, s) -> float:
        if self.start is not None:
            normal = np.asarray(self.server.sim.walls[0].normal, dtype=float)
            self.x = float((np.array(self.server.sim.state.position) - self.start) @ normal)
        return self.x


def _truth_hook(core, server) -> None:
    node = core.pipeline.reorientation
    node.away = TrueAway(server, node.away.r_s)


@dataclass(frozen=True)
class Task:
    trial: object
    distance: float
    tilt: float
    rebound: float
    truth: bool


def run_task(task: Task) -> dict:
    params = load_params()
    r = params.reorientation
    r.away_distance, r.away_tilt, r.away_rebound = task.distance, task.tilt, task.rebound
    hook = _truth_hook if task.truth else None
    return run_full_trial(task.trial, params=params, companion_hook=hook)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200, help="[200]")
    ap.add_argument("--seed", type=int, default=1, help="[1]")
    ap.add_argument("--distance", type=float, default=0.10, help="away_distance, m [0.10]")
    ap.add_argument("--tilt", type=float, default=0.25, help="away_tilt, rad [0.25]")
    ap.add_argument("--rebound", type=float, default=0.5, help="away_rebound [0.5]")
    ap.add_argument("--truth", action="store_true", help="the true distance (oracle)")
    ap.add_argument("--perfect", action="store_true", help="perfect sensing (no IMU noise)")
    ap.add_argument("--no-characterization", action="store_true")
    ap.add_argument("--jobs", type=int, default=1, help="[1]")
    a = ap.parse_args(argv)
    trials = draw_trials(a.trials, a.seed, "full", noise=not a.perfect,
                         characterization=not a.no_characterization)  # fmt: skip
    tasks = [Task(t, a.distance, a.tilt, a.rebound, a.truth) for t in trials]
    rows = run_map(run_task, tasks, "away study", Workers(a.jobs), progress=False)
    s = summarize(rows)
    print(f"away_distance {a.distance} m, tilt {a.tilt} rad, "
          f"{'true distance' if a.truth else f'IMU bound (rebound {a.rebound})'}")  # fmt: skip
    for k in ("success_rate", "median_recovery_time_s", "median_horizontal_drift_m",
              "min_drift_away_from_wall_m", "median_height_loss_m"):  # fmt: skip
        print(f"  {k}: {s[k]:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
