"""crp's links: the `crp` command, the companion process, UDP/serial links, MAVLink signing, the
dialect, and flight-log reading, writing and replay.

Imports only the standard library, numpy, pymavlink and crp_onboard, so that it installs on a
small ARM companion computer.
"""
