"""MAVLink forwarding between the SITL's endpoints, as PX4's ``mavlink`` module forwards.

PX4 passes on, from each MAVLink instance with forwarding on to every other one, what is not
addressed to the autopilot alone: broadcasts (no target, or target system 0) and messages for
another system or another component. So a ground station on 14550 sees the companion's
STATUSTEXT, NAMED_VALUE_FLOAT, HEARTBEAT and CRP_STATUS, and a command a ground station sends to
the companion (1:191) reaches it, while the companion's setpoints and commands for the autopilot
(1:1) stop here.

Loops: a frame is never sent back on the endpoint it came from; a frame that claims to be from
this autopilot (an echo of our own output) is never forwarded; and a frame already forwarded
(the same bytes, hence the same source, sequence number, message and content, seen again
within the last ``MEMORY`` forwarded frames, e.g. from a ground station that also forwards) is
passed on only once. A sender's next frames differ at least in the sequence number, which
wraps only after 256 of its frames.

Signing: forwarding passes the frame's bytes unchanged, signature included; with signing on
only frames that passed the endpoint's signature check get this far (everything else was
dropped on arrival), and the commands they carry are taken only from the companion's ids as
before. Nothing is re-signed, so a forwarded frame is as trustworthy as its sender's key.
"""

from __future__ import annotations

from collections import OrderedDict

MEMORY = 256  # frames remembered to recognise one that comes round again


class Router:
    def __init__(self, own: tuple[int, int]):
        self.own = own
        self._seen: OrderedDict[int, None] = OrderedDict()
        self.forwarded = 0
        self.loops = 0

    def should_forward(self, source, msg) -> bool:
        """Whether ``msg`` (received on ``source``) goes on to the other endpoints."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == self.own:
            self.loops += 1
            return False
        target_system = getattr(msg, "target_system", 0)
        target_component = getattr(msg, "target_component", 0)
        if target_system == self.own[0] and target_component == self.own[1]:
            return False  # for the autopilot alone
        key = hash(bytes(msg.get_msgbuf()))
        if key in self._seen:
            self.loops += 1
            return False
        self._seen[key] = None
        if len(self._seen) > MEMORY:
            self._seen.popitem(last=False)
        self.forwarded += 1
        return True
