"""The noise model checked (issue 27): log sets flown with an IMU noisier and quieter than the
vehicle file's read their σ ratios within the reported intervals, the diagnosis flies its noise
replicas at the measured levels and names no effect; too few replicas are refused.

Five trials each, one cheap candidate, four replicas: the smallest set that exercises the check.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from sitl.gap.diagnose import diagnose
from sitl.gap.noise import min_replicas
from sitl.gap.resim import Cache, TrialSetup
from sitl.gap.synthetic import generate


@pytest.fixture(scope="module")
def cache() -> Cache:
    return Cache()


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
