"""MAVLink's parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET, each
answered with PARAM_VALUE (the value in force, with its index and the count), as PX4 answers
QGroundControl, MAVProxy and MAVSDK. The parameters themselves are ``sitl.server.parameters``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from sitl.server.parameters import apply_set


def _param_id(msg) -> str:
    pid = msg.param_id
    return pid.rstrip("\x00") if isinstance(pid, str) else pid


class ParameterProtocol:
    def __init__(self, params: dict, mav, send: Callable, statustext: Callable,
                 dropped: Counter):  # fmt: skip
        self.params = params
        self.mav = mav
        self.send = send
        self.statustext = statustext
        self.dropped = dropped

    def request_list(self, msg) -> None:
        for i, name in enumerate(self.params):
            self.value(name, i)

    def request_read(self, msg) -> None:
        names = list(self.params)
        pid = _param_id(msg)
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self.value(names[msg.param_index], msg.param_index)
            else:
                self.dropped["param index out of range"] += 1
        elif pid in self.params:
            self.value(pid)
        else:
            self.dropped["unknown parameter"] += 1
            self.statustext(4, f"unknown parameter {pid}")

    def set(self, msg) -> None:
        param, problem = apply_set(self.params, _param_id(msg), msg.param_value, msg.param_type)
        if problem:
            self.dropped["invalid PARAM_SET"] += 1
            self.statustext(4, problem)
        if param is not None:
            self.value(param.name)  # the value now in force, changed or not

    def value(self, name: str, index: int | None = None) -> None:
        """PARAM_VALUE of ``name``."""
        p = self.params[name]
        i = list(self.params).index(name) if index is None else index
        self.send(
            self.mav.param_value_encode(name.encode(), p.encode(), p.kind, len(self.params), i)
        )
