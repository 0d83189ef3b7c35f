"""The noise model checked (issue 27): log sets flown with an IMU noisier and quieter than the
vehicle file's read their σ ratios within the reported intervals, the diagnosis flies its noise
replicas at the measured levels and names no effect; too few replicas are refused.

Five trials each, one cheap candidate, four replicas: the smallest set that exercises the check.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl.gap.diagnose import diagnose
from sitl.gap.noise import measure, min_replicas
from sitl.gap.resim import Cache, TrialSetup
from sitl.gap.synthetic import generate


@pytest.fixture(scope="module")
def cache() -> Cache:
    return Cache()


@pytest.mark.slow  # ~1 min each on 2 cores: the diagnosis end to end (the check itself: below)
@pytest.mark.parametrize("scale", [(1.5, 1.5), (0.6, 0.6)], ids=["noisier", "quieter"])
def test_a_mismatched_imu_noise_is_measured_and_names_no_effect(tmp_path, cache, scale):
    folder = generate(tmp_path / "logs", None, n=5, seed=1, noise_scale=scale)
    rep, _ = diagnose(folder, effects=["airframe-drag"], replicas=4, progress=False,
                      forward=False, cache=cache)  # fmt: skip
    noise = rep["noise"]
    for sensor, true in zip(("accel", "gyro"), scale, strict=True):
        r = noise["sensors"][sensor]
        assert r["ci95"][0] <= true <= r["ci95"][1], (sensor, r)
        assert not r["ci95"][0] <= 1.0 <= r["ci95"][1]  # the file's level is ruled out
        assert noise["used"][sensor] == pytest.approx(r["ratio"])
        # the replicas re-flown at the measured level read the logs' noise as their own
        after = noise["after"][sensor]
        assert after["ci95"][0] <= 1.0 <= after["ci95"][1], (sensor, after)
    assert rep["verdict"] is None and rep["status"] == "no effect needed", rep["explanation"]


@pytest.mark.slow
def test_the_files_noise_is_kept_and_too_few_replicas_are_refused(tmp_path, cache):
    folder = generate(tmp_path / "logs", None, n=5, seed=1)
    rep, _ = diagnose(folder, effects=["airframe-drag"], replicas=4, progress=False,
                      forward=False, cache=cache)  # fmt: skip
    for sensor in ("accel", "gyro"):
        r = rep["noise"]["sensors"][sensor]
        assert r["ci95"][0] <= 1.0 <= r["ci95"][1], (sensor, r)
        assert rep["noise"]["used"][sensor] == 1.0
    assert "after" not in rep["noise"]
    need = min_replicas()
    assert need == 4  # t(K − 1) · √(1 + 1/K) within twice the normal's 1.96 from K = 4
    with pytest.raises(ValueError, match=f"at least {need} noise replicas"):
        diagnose(folder, replicas=need - 1, progress=False)


def test_cli_refuses_too_few_replicas_in_one_line(tmp_path, capsys):
    from bridge.cli import main

    assert main(["gap", str(tmp_path), "--replicas", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--replicas 0" in err and "at least 4" in err and "\n" not in err


def test_the_noise_level_keys_only_noisy_re_simulations():
    setup = TrialSetup("t", "navi", (-1.0, 0.0, 0.0), (1.5, 0.0, 0.0), "attitude", 0.0, 1.0,
                       (0.0, 0.0, -2.0), (2.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                       None, 2.0, None, True, None)  # fmt: skip
    louder = replace(setup, noise_scale=(1.5, 1.0))
    assert louder.key([], None) == setup.key([], None)  # noise-free: the level flies nothing
    assert louder.key([], 7) != setup.key([], 7)


class _Log:
    """What the check reads of a trial log: IMU stamps (s) and FRD samples."""

    def __init__(self, rng, n: int, accel_sigma: float, gyro_sigma: float, smooth: int = 1):
        self.imu_t = np.arange(n) * 0.005
        a = rng.normal(0.0, accel_sigma, (n + smooth - 1, 3))
        g = rng.normal(0.0, gyro_sigma, (n + smooth - 1, 3))
        if smooth > 1:  # a moving average: coloured noise of the same variance
            k = np.ones(smooth) / math.sqrt(smooth)
            a = np.stack([np.convolve(a[:, i], k, "valid") for i in range(3)], axis=1)
            g = np.stack([np.convolve(g[:, i], k, "valid") for i in range(3)], axis=1)
        self.accel, self.gyro = a, g


@pytest.mark.parametrize("true", [1.5, 0.6])
def test_the_check_reads_a_white_noise_ratio_within_its_interval(true):
    """The statistic on its own, on white noise we draw (no simulator): a log whose accel and
    gyro noise is ``true`` × the replicas' reads that ratio within its 95 % interval, and the
    interval leaves 1 out, so the measured level is used."""
    rng = np.random.default_rng(7)
    n, trials, k = 400, 5, 4
    logs = [_Log(rng, n, 1.13 * true, 0.01 * true) for _ in range(trials)]
    replicas = [[_Log(rng, n, 1.13, 0.01) for _ in range(k)] for _ in range(trials)]
    windows = [(0.0, n * 0.005)] * trials
    out = measure(windows, logs, replicas)
    for sensor in ("accel", "gyro"):
        r = out["sensors"][sensor]
        assert r["ci95"][0] <= true <= r["ci95"][1], (sensor, r)
        assert not r["ci95"][0] <= 1.0 <= r["ci95"][1], (sensor, r)
        assert out["used"][sensor] == pytest.approx(r["ratio"])


def test_coloured_noise_is_not_taken_for_a_level():
    """Filtered noise of the file's variance reads as another level by its differences, but its
    sample-to-sample correlation gives it away: the file's level is kept and said."""
    rng = np.random.default_rng(8)
    n, trials, k = 400, 5, 4
    logs = [_Log(rng, n, 1.13, 0.01, smooth=4) for _ in range(trials)]
    replicas = [[_Log(rng, n, 1.13, 0.01) for _ in range(k)] for _ in range(trials)]
    out = measure([(0.0, n * 0.005)] * trials, logs, replicas)
    for sensor in ("accel", "gyro"):
        assert out["used"][sensor] == 1.0
    assert "correlation" in out["explanation"]
