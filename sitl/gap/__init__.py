"""Sim-to-real gap diagnosis from flight logs (``crp gap LOGDIR``).

Pipeline, one module per step (docs/gap.md has the method, docs/gap-effects.md the plug-ins):

``manifest``   the trial folder's manifest (vehicle, wall, set-up, per-trial logs)
``flightlog``  a trial log (tlog or in-memory messages) as arrays on the 200 Hz IMU clock
``events``     first contact from the accelerometer spike, pre-impact state, event features
``resim``      closed-loop re-simulation: the SITL with the same set-up and the onboard core
``residuals``  real − simulated, aligned at first contact, per signal, window and bin
``candidates`` the library of unmodelled effects, each with physically bounded parameters
``fit``        leave-one-out held-out gaps, refinement, confidence, verdict
``diagnose``   the whole diagnosis: simulations in worker processes, ranking, forward
               selection, and *where* (which signals, windows and features disagree
               systematically, and the subsystem)
``report``     ``OUT/report.json`` and the self-contained ``OUT/report.html``
``cli``        ``crp gap`` (log folders, ``crp gap effects``, the features-only mode)
``synthetic``  flight logs with a withheld effect, for tests and benchmarks
"""
