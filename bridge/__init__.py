"""crp's links and process wrappers: the `crp` command line, and (later) UDP, serial and tlog I/O.

Imports only numpy and pymavlink at module level; subcommands import what they need lazily.
"""
