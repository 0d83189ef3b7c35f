"""Sim-to-real gap diagnosis from flight logs (``crp gap LOGDIR``).

Pipeline, one module per step:

``manifest``   the trial folder's manifest (vehicle, wall, set-up, per-trial logs)
``flightlog``  a trial log (tlog or in-memory messages) as arrays on the 200 Hz IMU clock
``events``     first contact from the accelerometer spike, pre-impact state, event features
``resim``      closed-loop re-simulation: the SITL with the same set-up and the onboard core
``residuals``  real − simulated, aligned at first contact, per signal, window and bin
``candidates`` the library of unmodelled effects, each with physically bounded parameters
``fit``        grid fits, leave-one-out held-out gaps, ranking, forward selection, verdict
``where``      which signals, windows and features disagree systematically, and the subsystem
``report``     ``OUT/report.json`` and the self-contained ``OUT/report.html``
``synthetic``  flight logs with a withheld effect, for tests and benchmarks
"""
