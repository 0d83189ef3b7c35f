"""A stateful protocol fuzzer for the SITL server: several clients at once send random valid and
invalid sequences of commands, mode changes, mission and parameter transactions, setpoints,
stream requests and garbage bytes to a real ``SitlServer`` (PX4 or ArduCopter personality, free
clock, in-process links through pymavlink's codec), and every reply is checked against what the
protocol says it must be given the server's state when the message was sent:

* every COMMAND_LONG / COMMAND_INT gets exactly one COMMAND_ACK, addressed to its sender, for
  its command, with a MAV_RESULT (UNSUPPORTED for a command no handler knows); SET_MODE gets one
  COMMAND_ACK naming message 11;
* PARAM_REQUEST_READ of a known name or index and PARAM_SET of a known name get one PARAM_VALUE
  of that parameter carrying the value now in force; an unknown one gets none;
  PARAM_REQUEST_LIST gets every parameter once, indices 0 … count − 1;
* MISSION_REQUEST_LIST gets MISSION_COUNT of the plan; MISSION_COUNT starts an upload
  (MISSION_REQUEST_INT 0), empties the plan (0 items), or is refused (NO_SPACE; DENIED while
  another client uploads); an item of one's own upload moves it on or ends it with MISSION_ACK,
  an item with no upload is answered MISSION_ERROR; MISSION_CLEAR_ALL is ACCEPTED and, in
  Mission mode, the vehicle holds (PX4's Hold);
* MISSION_SET_CURRENT of an item that exists is answered with MISSION_CURRENT of it;
* throughout: the server never raises, records no internal fault, its state stays finite, and
  it keeps sending HEARTBEAT.

Every random draw comes from ``random.Random(seed)``: a sequence is replayed by its seed.
"""

from __future__ import annotations

import math
import random
import struct
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from sitl.server import telemetry as tm
from sitl.server.command_protocol import CommandProtocol
from sitl.server.mission import MAX_ITEMS
from sitl.server.server import personality
from tests.test_sitl_px4_protocol import DIALECT, Endpoint, make_server

M = DIALECT
FLOATS = (0.0, 1.0, -1.0, 0.5, 2.0, 10.0, -2.0, 1e9, -1e9, math.nan, math.inf, -math.inf, 21196.0)
KNOWN_COMMANDS = sorted(CommandProtocol.HANDLERS)


class FuzzError(AssertionError):
    """A reply that breaks the protocol, or a server that broke; the message says which."""


@dataclass
class Stats:
    sequences: int = 0
    messages: int = 0
    ticks: int = 0
    exits: int = 0  # server.step() raised: the SITL would have ended
    kinds: Counter = field(default_factory=Counter)


class Client(Endpoint):
    def __init__(self, system: int, component: int):
        super().__init__(system, component)
        self.ids = (system, component)


def _ack_for(inbox, ids, command) -> list:
    return [m for m in inbox if m.get_type() == "COMMAND_ACK" and m.command == command
            and (m.target_system, m.target_component) == ids]  # fmt: skip


class Fuzzer:
    """One SITL server and ``clients`` clients; :meth:`sequence` runs one random sequence."""

    def __init__(self, seed: int, autopilot: str = "px4", clients: int = 3):
        self.rng = random.Random(seed)
        self.seed = seed
        self.autopilot = autopilot
        self.server, _ = make_server(endpoints=0, personality=personality(autopilot))
        # the upload's re-requests on the simulated clock: a run is its seed's, whatever the load
        self.server.mission.clock = lambda: self.server.sim.t
        self.clients = [Client(250 + i, 190 + i) for i in range(clients)]
        for c in self.clients:
            self.server.attach(c)
        self.stats = Stats()
        self._upload_items: dict[tuple[int, int], int] = {}  # client ids → items it announced
        self._last_heartbeat = 0.0

    # ----- driving ------------------------------------------------------------------------
    def sequence(self, length: int) -> None:
        """``length`` ticks of random messages from random clients, checked one tick at a time,
        with the vehicle flying a random number of samples in between."""
        for _ in range(length):
            if self.rng.random() < 0.05:
                self._flight()
                continue
            sends = [(self.rng.choice(self.clients), self._message())
                     for _ in range(self.rng.randint(1, 4))]  # fmt: skip
            self._tick(sends)
            self._fly(self.rng.choice((0, 0, 1, 5, 20, 100)))
        self.stats.sequences += 1

    def _flight(self) -> None:
        """The valid path into the states random messages rarely reach: arm, take off, upload a
        mission, fly it, and clear it (or not) part way, from random clients."""
        r, c = self.rng, self.rng.choice(self.clients)
        ardu = self.autopilot == "ardupilot"

        def command(cmd, *p):
            p = list(p) + [0.0] * (7 - len(p))
            self._tick([(c, M.MAVLink_command_long_message(1, 1, cmd, 0, *p))])

        if ardu:
            command(176, 1, 4)  # GUIDED
        command(400, 1)
        command(22, 0, 0, 0, 0, 0, 0, 2.0)
        self._fly(r.choice((0, 200, 600)))
        n = r.randint(1, 4)
        self._tick([(c, M.MAVLink_mission_count_message(1, 1, n + ardu, 0))])
        for seq in range(n + ardu):
            self._tick([(c, self._item(seq))])
        if ardu:
            command(176, 1, 3)  # AUTO
        else:
            command(300, 0, n - 1)  # MISSION_START
        self._fly(r.choice((0, 100, 400, 1200)))
        if r.random() < 0.7:
            self._tick([(r.choice(self.clients), M.MAVLink_mission_clear_all_message(1, 1, 0))])

    def _tick(self, sends) -> None:
        for c in self.clients:
            c.take()
        self._later = []  # checks that need one more sample (a mode change by the commander)
        # All of a tick's messages arrive within one sample of the simulated clock; each is
        # handled (the server's poll) and its replies checked before the next is sent, so that
        # each expectation is that of the state the message met.
        for client, msg in sends:
            for c in self.clients:
                c.take()
            if isinstance(msg, bytes):  # garbage on the wire, then enough zeros (no frame
                # starts with 0) to end any frame it began: a frame the garbage swallows is
                # lost on a real link as well, but its reply could not be checked
                client.outbox += msg + bytes(300)
                self.stats.kinds["garbage"] += 1
                check = None
            else:
                check = self._expect(client, msg)
                client.send(msg)
                self.stats.kinds[msg.get_type()] += 1
            self.stats.messages += 1
            self._poll()
            if check is not None:
                check()
        self._step()
        if self._later:
            self._fly(1)
            for check in self._later:
                check()
        self._invariants()
        self.stats.ticks += 1

    def _poll(self) -> None:
        try:
            self.server.poll(0.0)
        except Exception as exc:
            self.stats.exits += 1
            raise FuzzError(f"seed {self.seed}: the server raised {exc!r}") from exc

    def _step(self) -> None:
        try:
            self.server.step()
        except Exception as exc:
            self.stats.exits += 1
            raise FuzzError(f"seed {self.seed}: the server raised {exc!r}") from exc
        if any(m.get_type() == "HEARTBEAT" for m in self.clients[0].inbox):
            self._last_heartbeat = self.server.sim.t

    def _fly(self, samples: int) -> None:
        for _ in range(samples):
            self._step()
            self._answer_mission_requests()
            for c in self.clients:
                c.take()
        if samples:  # the last answers are handled now: their replies are not the next tick's
            self._poll()
            for c in self.clients:
                c.take()
        self._invariants()

    def _answer_mission_requests(self) -> None:
        """A client whose upload the server asks on answers with valid items, most times."""
        for c in self.clients:
            for req in c.take("MISSION_REQUEST_INT"):
                if (req.target_system, req.target_component) == c.ids and self.rng.random() < 0.8:
                    c.send(self._item(req.seq, valid=self.rng.random() < 0.9))

    def _invariants(self) -> None:
        s = self.server
        if s.faults:
            raise FuzzError(f"seed {self.seed}: internal faults {dict(s.faults)}")
        if not np.all(np.isfinite(s.sim.y)):
            raise FuzzError(f"seed {self.seed}: the state is not finite: {s.sim.y}")
        if s.sim.t - self._last_heartbeat > 1.5:
            raise FuzzError(
                f"seed {self.seed}: no HEARTBEAT for {s.sim.t - self._last_heartbeat} s"
            )

    # ----- messages -----------------------------------------------------------------------
    def _f(self) -> float:
        r = self.rng
        return r.choice(FLOATS) if r.random() < 0.5 else r.uniform(-50.0, 50.0)

    def _mode_params(self) -> tuple[float, float, float]:
        r = self.rng
        if self.autopilot == "px4":
            return 1.0, float(r.choice((1, 2, 3, 4, 5, 6, 7, 8, r.randint(0, 300)))), float(
                r.randint(0, 9))  # fmt: skip
        return float(r.choice((1, 0, 129))), float(r.choice((*range(0, 29), 99, -1))), 0.0

    def _item(self, seq: int, valid: bool = True):
        r = self.rng
        north, east = r.uniform(-4, 0.5), r.uniform(-3, 3)
        lat, lon = tm.ned_to_geodetic((north, east, 0.0))[:2]
        command = r.choice((16, 16, 16, 22, 21, 20, 19, 178, 189)) if valid else r.randint(0, 400)
        frame = r.choice((6, 3, 5, 0)) if valid else r.randint(0, 20)
        z = r.uniform(1.0, 4.0) if valid else self._f()
        return M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, r.choice(
            (0.0, 1.0, -1.0)), 0.0, 0.0, math.nan, lat, lon, z, 0)  # fmt: skip

    def _message(self):
        r = self.rng
        kind = r.choices(
            ("command", "mode", "set_mode", "param_read", "param_set", "param_list",
             "mission_count", "mission_item", "mission_list", "mission_request", "mission_clear",
             "mission_current", "attitude", "position", "global", "interval", "garbage"),
            weights=(10, 5, 2, 3, 4, 0.3, 3, 3, 2, 2, 2, 2, 2, 3, 1, 3, 1))[0]  # fmt: skip
        if kind == "command":
            cmd = r.choice(KNOWN_COMMANDS) if r.random() < 0.9 else r.randint(0, 65535)
            p = [self._f() for _ in range(7)]
            if cmd == 400:
                p[0] = r.choice((0.0, 1.0, 1.0))
            if cmd == 22:
                p[6] = r.choice((2.0, 3.0, p[6]))
            if r.random() < 0.5:
                return M.MAVLink_command_long_message(1, r.choice((1, 1, 0, 7)), cmd, 0, *p)
            frame = r.choice((0, 3, 5, 6, 1))
            lat, lon = tm.ned_to_geodetic((r.uniform(-3, 0.5), r.uniform(-3, 3), 0.0))[:2]
            x, y = (lat, lon) if r.random() < 0.8 else (r.randint(-(2**31), 2**31 - 1), 0)
            return M.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, *p[:4], x, y, p[6])
        if kind == "mode":
            return M.MAVLink_command_long_message(1, 1, 176, 0, *self._mode_params(), 0, 0, 0, 0)
        if kind == "set_mode":
            base, custom, _ = self._mode_params()
            custom = int(custom) if math.isfinite(custom) and 0 <= custom < 2**16 else 0
            return M.MAVLink_set_mode_message(1, int(base) & 0xFF, custom)
        names = list(self.server.params)
        if kind == "param_read":
            name = r.choice(names) if r.random() < 0.7 else "NOT_A_PARAM"
            index = -1 if r.random() < 0.6 else r.randint(-1, len(names) + 3)
            return M.MAVLink_param_request_read_message(1, 1, name.encode(), index)
        if kind == "param_set":
            name = r.choice(names) if r.random() < 0.8 else "NO_SUCH_PARAM"
            own = name in self.server.params and r.random() < 0.8
            ptype = self.server.params[name].kind if own else r.randint(1, 10)
            return M.MAVLink_param_set_message(1, 1, name.encode(), self._f(), ptype)
        if kind == "param_list":
            return M.MAVLink_param_request_list_message(1, 1)
        if kind == "mission_count":
            count = r.choice((0, 1, 2, 3, 4, MAX_ITEMS + 1, r.randint(0, 65535)))
            return M.MAVLink_mission_count_message(1, 1, count, r.choice((0, 0, 0, 1, 2)))
        if kind == "mission_item":
            return self._item(r.randint(0, 5), valid=r.random() < 0.7)
        if kind == "mission_list":
            return M.MAVLink_mission_request_list_message(1, 1, r.choice((0, 0, 1)))
        if kind == "mission_request":
            return M.MAVLink_mission_request_int_message(1, 1, r.randint(0, 6), 0)
        if kind == "mission_clear":
            return M.MAVLink_mission_clear_all_message(1, 1, r.choice((0, 0, 2)))
        if kind == "mission_current":
            return M.MAVLink_mission_set_current_message(1, 1, r.randint(0, 6))
        if kind == "attitude":
            q = [self._f() for _ in range(4)] if r.random() < 0.3 else [1.0, 0.0, 0.0, 0.0]
            return M.MAVLink_set_attitude_target_message(0, 1, 1, r.randint(0, 255), q,
                                                         *(self._f() for _ in range(3)),
                                                         r.uniform(0.3, 0.8))  # fmt: skip
        if kind == "position":
            mask = r.choice((3576, 3527, 3135, 3520, 2559, 0, r.randint(0, 65535)))
            frame = r.choice((1, 7, 8, 9, r.randint(0, 21)))
            vals = [r.uniform(-1.0, 1.0) if r.random() < 0.8 else self._f() for _ in range(11)]
            return M.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, *vals)
        if kind == "global":
            lat, lon = tm.ned_to_geodetic((r.uniform(-3, 0.5), r.uniform(-3, 3), 0.0))[:2]
            return M.MAVLink_set_position_target_global_int_message(
                0, 1, 1, r.choice((0, 3, 5, 6, 10, 11, 99 % 256)), r.choice((3576, 3527, 0)),
                lat, lon, r.uniform(0, 5), *(r.uniform(-1, 1) for _ in range(8)))  # fmt: skip
        if kind == "interval":
            msg_id = r.choice((30, 31, 32, 33, 105, 24, 0, 147, r.randint(0, 400)))
            cmd = r.choice((511, 512, 512))
            p1 = float(msg_id)
            p2 = r.choice((-1.0, 0.0, 1e6, 1e5, 1e3, 100.0, math.nan))
            return M.MAVLink_command_long_message(1, 1, cmd, 0, p1, p2, 0, 0, 0, 0, 0)
        return bytes(r.randint(0, 255) for _ in range(r.randint(1, 60)))

    # ----- the oracle ---------------------------------------------------------------------
    def _expect(self, client: Client, msg):
        """A check of the replies to ``msg`` (run after the step that handled it), from the
        server's state now."""
        s, ids, kind = self.server, client.ids, msg.get_type()
        fail = self._fail
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if msg.target_component not in (0, 1):
                return lambda: _ack_for(client.inbox, ids, msg.command) and fail(
                    "a command for another component was answered", msg)  # fmt: skip
            known = msg.command in CommandProtocol.HANDLERS or (
                getattr(s.personality, "command_handler", lambda c: None)(msg.command)
                is not None)  # fmt: skip

            def check_command():
                acks = _ack_for(client.inbox, ids, msg.command)
                if len(acks) != 1:
                    fail(f"{len(acks)} COMMAND_ACKs", msg)
                if not known and acks[0].result != M.MAV_RESULT_UNSUPPORTED:
                    fail(f"unknown command answered {acks[0].result}", msg)
                if acks[0].result not in (0, 1, 2, 3, 4):
                    fail(f"MAV_RESULT {acks[0].result}", msg)

            return check_command
        if kind == "SET_MODE":
            return lambda: len(_ack_for(client.inbox, ids, 11)) >= 1 or fail("no COMMAND_ACK", msg)
        if kind == "PARAM_REQUEST_READ":
            names = list(s.params)
            pid = msg.param_id
            if msg.param_index >= 0:
                name = names[msg.param_index] if msg.param_index < len(names) else None
            else:
                name = pid if pid in s.params else None
            return lambda: self._check_param(client, name, msg)
        if kind == "PARAM_SET":
            name = msg.param_id if msg.param_id in s.params else None
            return lambda: self._check_param(client, name, msg)
        if kind == "PARAM_REQUEST_LIST":
            count = len(s.params)

            def check_list():
                got = [m for m in client.inbox if m.get_type() == "PARAM_VALUE"]
                if sorted(m.param_index for m in got) != list(range(count)):
                    fail(f"PARAM_REQUEST_LIST answered {len(got)} of {count}", msg)

            return check_list
        if kind == "MISSION_REQUEST_LIST":
            count = len(s.mission.items) if msg.mission_type == 0 else 0
            return lambda: self._check_one(client, "MISSION_COUNT", msg,
                                           lambda m: m.count == count)  # fmt: skip
        if kind == "MISSION_COUNT":
            busy = s.mission._upload is not None and s.mission._peer != ids
            if msg.mission_type != 0:
                want = M.MAV_MISSION_UNSUPPORTED
            elif msg.count > MAX_ITEMS:
                want = M.MAV_MISSION_NO_SPACE
            elif busy:
                want = M.MAV_MISSION_DENIED
            elif msg.count == 0:
                want = M.MAV_MISSION_ACCEPTED
            else:
                return lambda: self._check_one(client, "MISSION_REQUEST_INT", msg,
                                               lambda m: m.seq == 0)  # fmt: skip
            return lambda: self._check_one(client, "MISSION_ACK", msg, lambda m: m.type == want)
        if kind == "MISSION_ITEM_INT":
            if s.mission._upload is None:
                return lambda: self._check_one(client, "MISSION_ACK", msg,
                                               lambda m: m.type == M.MAV_MISSION_ERROR)  # fmt: skip
            if s.mission._peer != ids:
                return lambda: [m for m in client.inbox if m.get_type() == "MISSION_ACK"
                                and (m.target_system, m.target_component) == ids] and fail(
                                    "another client's upload answered this item", msg)  # fmt: skip

            def check_item():
                replies = [m for m in client.inbox
                           if m.get_type() in ("MISSION_ACK", "MISSION_REQUEST_INT")
                           and (m.target_system, m.target_component) == ids]  # fmt: skip
                if not replies:
                    fail("an item of one's own upload unanswered", msg)

            return check_item
        if kind == "MISSION_CLEAR_ALL":
            in_mission = s.cmd.mode.name == "MISSION"

            def check_clear():
                self._check_one(client, "MISSION_ACK", msg, lambda m: m.type == 0)
                if msg.mission_type == 0:
                    if s.mission.items:
                        fail("the plan is not empty after MISSION_CLEAR_ALL", msg)
                    if in_mission:
                        self._later.append(lambda: s.cmd.mode.name != "MISSION" or fail(
                            "still in Mission mode with no mission", msg))  # fmt: skip

            return check_clear
        if kind == "MISSION_SET_CURRENT":
            exists = 0 <= msg.seq < len(s.mission.items)
            if exists:

                def check_current():
                    self._check_one(client, "MISSION_CURRENT", msg, lambda m: m.seq == msg.seq,
                                    addressed=False)  # fmt: skip

                return check_current
        return None

    def _check_param(self, client, name, msg) -> None:
        got = [m for m in client.inbox if m.get_type() == "PARAM_VALUE"]
        if name is None:
            if any(m.param_id == msg.param_id for m in got):
                self._fail("an unknown parameter was answered", msg)
            return
        mine = [m for m in got if m.param_id == name]
        if not mine:
            self._fail(f"no PARAM_VALUE of {name}", msg)
        p = self.server.params[name]
        want = p.encode()
        have = mine[-1].param_value
        if struct.pack("<f", have) != struct.pack("<f", want):  # the same four bytes
            self._fail(f"PARAM_VALUE {name} = {have}, in force {want}", msg)

    def _check_one(self, client, kind, msg, ok, addressed=True) -> None:
        got = [m for m in client.inbox if m.get_type() == kind and (not addressed or (
            m.target_system, m.target_component) == client.ids)]  # fmt: skip
        if not got or not any(ok(m) for m in got):
            self._fail(f"wanted {kind}, got {[str(m) for m in got]}", msg)

    def _fail(self, what: str, msg) -> None:
        s = self.server
        raise FuzzError(f"seed {self.seed}, t = {s.sim.t:.3f} s, mode {s.cmd.mode.name}: "
                          f"{what}; after {msg}; faults {dict(s.faults)}")  # fmt: skip

    def run(self, sequences: int, length: int) -> Stats:
        for _ in range(sequences):
            self.sequence(length)
        return self.stats
