"""MAVLink links from connection strings, as pymavlink and MAVProxy write them.

``udpin:HOST:PORT`` listens (replies go to the last sender), ``udpout:HOST:PORT`` sends to a
fixed peer, ``tcp:HOST:PORT`` connects, ``tcpin:HOST:PORT`` listens, and a device path with an
optional baud rate (``/dev/ttyUSB0:921600``, ``/dev/ttySAC0``) opens a serial port. Transport is
pymavlink's; parsing uses crp's dialect, with a parser per link so that interleaved streams
never mix, and robust parsing, so that a bad frame is reported and skipped rather than raised.

A listening UDP link holds its port alone: pymavlink binds with SO_REUSEADDR, with which a
second program (a MAVSDK and a ``crp onboard`` both on 14540) binds the same port too and one
of them silently gets nothing. Ours is bound without it, so whichever comes second is refused:
crp with a one-line error naming the port.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections import Counter
from collections.abc import Iterator
from typing import Protocol

from bridge.framing import FrameStream, decode_frames, encode, read_frames

LOOPBACK = ("127.", "localhost", "[::1]", "::1")
# PX4 SITL's UDP ports (its px4-rc.mavlink): the offboard API link (MAVSDK, MAVROS) sends to
# 14540, the ground-station link to 14550, the onboard link to 14030. ``crp sitl`` sends to all
# three and ``crp onboard`` listens on the onboard one, so that each program has its own port.
MAVSDK_PORT, GCS_PORT, COMPANION_PORT = 14540, 14550, 14030
COMPANION_URL = f"udpin:127.0.0.1:{COMPANION_PORT}"


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody is bound to right now (for tests, demos and benchmarks)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def host_of(url: str) -> str | None:
    """The host part of a network connection string, or None for a serial device."""
    scheme, _, rest = url.partition(":")
    if scheme not in ("udpin", "udpout", "udp", "tcp", "tcpin", "udpbcast"):
        return None
    return rest.rsplit(":", 1)[0]


READ_CHUNK = 4096  # bytes per read of a stream link
DEFAULT_BAUD = 921600  # a Pixhawk TELEM port set up for a companion computer


def serial_device(url: str) -> tuple[str | None, int]:
    """(device, baud) of a serial connection string (``/dev/ttySAC0:921600``, MAVProxy's
    ``/dev/ttyUSB0,57600``, ``COM3:115200``, or a bare device at DEFAULT_BAUD), or (None, 0)
    for a network one."""
    if host_of(url) is not None:
        return None, 0
    for sep in (",", ":"):
        device, found, baud = url.rpartition(sep)
        if found and baud.isdigit() and device:
            if not 50 <= int(baud) <= 12_000_000:
                raise ValueError(f"{url}: baud rate {baud} out of range [50, 12000000]")
            return device, int(baud)
    return url, DEFAULT_BAUD


def is_loopback(url: str) -> bool:
    host = host_of(url)
    return host is None or host.startswith(LOOPBACK)


class MavlinkLink(Protocol):
    """What the SITL server and the companion process need of a link: raw frames out, parsed
    messages in, a file descriptor to wait on (None: poll). :class:`Link` (UDP, TCP, serial),
    :class:`InProcessLink` and :class:`FaultyLink` are the three kinds."""

    def fileno(self) -> int | None: ...

    def write(self, buf: bytes) -> None: ...

    def receive(self, dropped: Counter) -> Iterator: ...

    def close(self) -> None: ...


class Link:
    """One MAVLink endpoint: raw frames out, parsed messages in."""

    def __init__(self, url: str, dialect, system: int, component: int):
        from pymavlink import mavutil

        self.url = url
        try:
            self._open(url, mavutil, system, component)
        except OSError as exc:  # no such port, in use, no permission (dialout?), bad address
            raise ValueError(f"{url}: cannot open the link: {exc}") from None
        self.parser = dialect.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser.robust_parsing = True
        self.dialect = dialect
        # message ids to decode (None: all); the others come as bridge.framing.Frame,
        # CRC-checked but not decoded
        self.wanted: set[int] | None = None
        # A UDP datagram holds whole frames: what is left of a broken one at its end must not
        # swallow the start of the next datagram (a serial stream has no such boundary).
        self.datagrams = url.split(":", 1)[0] in ("udpin", "udpout", "udp", "udpbcast")
        self._empty_length = dialect.HEADER_LEN_V1 + 2  # the parser's state with nothing held
        self._stream = None if self.datagrams else FrameStream(self.parser, dialect)
        # A listening UDP link answers every address that ever sent it a datagram (pymavlink's
        # udpin); once :meth:`pin` has named the autopilot's address, only that one.
        self._udp_server = bool(getattr(self.conn, "udp_server", False))
        self.sender: tuple | None = None  # address of the datagram being parsed (udpin)
        self.peer: tuple | None = None  # the pinned address, or None: pymavlink's choice
        # what came in: reads (datagrams on UDP) and the messages parsed from them; every read
        # ends as messages or as counts in the caller's ``dropped``
        self.reads = 0
        self.messages = 0

    def _open(self, url: str, mavutil, system: int, component: int) -> None:
        if url.split(":", 1)[0] in ("udpin", "udp"):
            _, host, port = url.rsplit(":", 2) if url.count(":") >= 2 else ("", "", "")
            probe = _exclusive_udp(url, host, int(port))  # refused here if the port is taken
            probe.close()
            self.conn = mavutil.mavlink_connection(
                url, source_system=system, source_component=component, autoreconnect=True
            )
            _hold_alone(self.conn, url, host, int(port))
            return
        device, baud = serial_device(url)
        if device is not None:
            self.conn = mavutil.mavlink_connection(
                device, baud=baud, source_system=system, source_component=component,
                autoreconnect=True,
            )  # fmt: skip
        else:
            self.conn = mavutil.mavlink_connection(
                url, source_system=system, source_component=component, autoreconnect=True
            )

    def fileno(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def pin(self, address: tuple | None) -> None:
        """Send only to ``address`` from now on (a listening UDP link; others have one peer)."""
        if self._udp_server and address is not None:
            self.peer = address

    def write(self, buf: bytes) -> None:
        # No peer yet (udpout with nobody listening) is not an error: a link must not stop the loop.
        with contextlib.suppress(OSError):
            if self.peer is not None:
                self.conn.port.sendto(buf, self.peer)
            else:
                self.conn.write(buf)

    def _recv(self) -> bytes:
        if not self._udp_server:
            return self.conn.recv(READ_CHUNK)
        try:
            data, self.sender = self.conn.port.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return b""
        if self.peer is None:
            self.conn.clients.add(self.sender)  # pymavlink's bookkeeping of whom to answer
            self.conn.clients_last_alive[self.sender] = time.time()
        return data

    def receive(self, dropped: Counter) -> Iterator:
        """Every complete message waiting on the link, as it is parsed; bad input is counted
        in ``dropped``. A generator, so that a caller can answer a message before the
        datagrams behind it are read (the lockstep round trip depends on it)."""
        while True:
            try:
                # all that is waiting (pymavlink's default reads a serial port a header at a
                # time: thousands of system calls a second at 200 Hz); datagrams come whole
                data = self._recv()
            except OSError:
                return
            if not data:
                return
            self.reads += 1
            try:
                if self.wanted is not None and self._stream is not None:
                    msgs = self._stream.read(data, self.wanted)  # a serial port's bytes
                elif self.wanted is not None:
                    msgs = read_frames(self.parser, self.dialect, data, self.wanted)
                else:
                    msgs = self.parser.parse_buffer(data) or []
            except Exception as exc:  # pymavlink raises on some malformed input
                dropped[f"unparsable ({type(exc).__name__})"] += 1
                continue
            if self.datagrams and self.parser.buf_len() > 0:
                dropped["truncated frame"] += 1
                self.parser.buf = bytearray()
                self.parser.buf_index = 0
                self.parser.expected_length = self._empty_length
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    dropped[_bad_data_reason(m)] += 1
                else:
                    self.messages += 1
                    yield m

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.close()


def _exclusive_udp(url: str, host: str, port: int):
    """A UDP socket bound to (host, port) without SO_REUSEADDR; a ValueError naming the port
    if another program holds it."""
    import errno
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise ValueError(
                f"{url}: UDP port {port} is already in use by another program (one program per "
                f"port: MAVSDK {MAVSDK_PORT}, ground station {GCS_PORT}, crp onboard "
                f"{COMPANION_PORT})"
            ) from None
        raise
    return sock


def _hold_alone(conn, url: str, host: str, port: int) -> None:
    """Put an exclusive socket (:func:`_exclusive_udp`) in place of pymavlink's listening one."""
    conn.port.close()
    sock = _exclusive_udp(url, host, port)
    sock.setblocking(False)
    conn.port = sock
    conn.fd = sock.fileno()


def _bad_data_reason(msg) -> str:
    reason = str(getattr(msg, "reason", "bad data"))
    if "signature" in reason.lower():
        return "bad or missing signature"
    if "CRC" in reason:
        return "bad CRC"
    if "unknown" in reason.lower():
        return "unknown message id"
    return "malformed frame"


def open_link(url: str, dialect, system: int, component: int, quiet: bool = False) -> Link:
    """Open ``url``; says so on stderr when it listens beyond this machine."""
    if not is_loopback(url) and not quiet:
        print(f"[link] {url}: not a loopback address, reachable from the network", file=sys.stderr)
    return Link(url, dialect, system, component)


class InProcessLink:
    """A link to a peer in this process, for deterministic runs without sockets.

    ``peer`` is anything with a ``mav`` (a dialect MAVLink object to pack with) and a
    ``handle(message) -> list of messages`` (``bridge.companion.OnboardCore`` is one). Frames
    written to the link are parsed as a socket's would be and handed to the peer at once; its
    replies are packed, and come back, parsed, from :meth:`receive`. Every value therefore
    crosses the same float32 fields as over UDP, so a run over this link and a lockstep run
    over UDP see the same numbers.
    """

    url = "in-process"

    def __init__(self, peer, dialect):
        self.peer = peer
        self._dialect = dialect
        self._to_peer = dialect.MAVLink(None)
        self._to_peer.robust_parsing = True
        self._from_peer = dialect.MAVLink(None)
        self._from_peer.robust_parsing = True
        self._inbox = bytearray()

    def fileno(self) -> None:
        return None

    def write(self, buf: bytes) -> None:
        # A write holds whole frames, as a datagram does: read as the onboard process reads its
        # UDP link, decoding only what the peer reads (bridge.framing; the same numbers)
        wanted = getattr(self.peer, "wanted_ids", None)
        if wanted is not None:
            msgs = read_frames(self._to_peer, self._dialect, buf, wanted)
        else:
            msgs = self._to_peer.parse_buffer(buf) or []
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            for reply in self.peer.handle(msg):
                self._inbox += encode(reply, self.peer.mav)

    def receive(self, dropped: Counter) -> Iterator:
        data, self._inbox = bytes(self._inbox), bytearray()
        if not data:
            return
        for m in decode_frames(self._from_peer, self._dialect, data):
            if m.get_type() == "BAD_DATA":
                dropped[_bad_data_reason(m)] += 1
            else:
                yield m

    def close(self) -> None:
        pass


class FaultyLink:
    """Puts a lossy, jittery network between the SITL and an in-process peer, reproducibly.

    Wraps an :class:`InProcessLink`. Each datagram the SITL writes is dropped with probability
    ``drop``, else delivered after a delay drawn uniformly from [0, ``jitter``] samples of the
    simulated clock (``now()`` gives the current sample index), so that datagrams also overtake
    each other; with ``reorder`` > 0, that share of datagrams is held back one extra sample, in
    bursts. The peer's replies cross the same faults on the way back. Every draw comes from
    ``numpy.random.default_rng(seed)``.
    """

    url = "in-process (faulty)"

    def __init__(self, inner: InProcessLink, now, drop: float = 0.0, jitter: int = 0,
                 reorder: float = 0.0, seed: int = 0):  # fmt: skip
        import numpy as np

        if not 0.0 <= drop < 1.0 or jitter < 0 or not 0.0 <= reorder < 1.0:
            raise ValueError(f"faults: drop {drop} must be in [0, 1), jitter {jitter} samples "
                             f">= 0, reorder {reorder} in [0, 1)")  # fmt: skip
        self.inner = inner
        self.now = now
        self.drop, self.jitter, self.reorder = drop, jitter, reorder
        self.rng = np.random.default_rng(seed)
        self._to_peer: list[tuple[int, int, bytes]] = []  # (due sample, order, datagram)
        self._to_sitl: list[tuple[int, int, bytes]] = []
        self._order = 0
        self.counts: Counter = Counter()

    def fileno(self) -> None:
        return None

    def _schedule(self, queue: list, buf: bytes, direction: str) -> None:
        if self.rng.random() < self.drop:
            self.counts[f"dropped {direction}"] += 1
            return
        delay = int(self.rng.integers(0, self.jitter + 1)) if self.jitter else 0
        if self.reorder and self.rng.random() < self.reorder:
            delay += 1
            self.counts[f"held back {direction}"] += 1
        self._order += 1
        queue.append((self.now() + delay, self._order, buf))

    def _due(self, queue: list) -> list[bytes]:
        now = self.now()
        ready = sorted(item for item in queue if item[0] <= now)
        queue[:] = [item for item in queue if item[0] > now]
        return [buf for _, _, buf in ready]

    def write(self, buf: bytes) -> None:
        self._schedule(self._to_peer, buf, "to companion")
        self._deliver()

    def _deliver(self) -> None:
        for buf in self._due(self._to_peer):
            self.inner.write(buf)
            reply, self.inner._inbox = bytes(self.inner._inbox), bytearray()
            if reply:
                self._schedule(self._to_sitl, reply, "to SITL")

    def receive(self, dropped: Counter) -> Iterator:
        self._deliver()
        for buf in self._due(self._to_sitl):
            self.inner._inbox += buf
        yield from self.inner.receive(dropped)

    def close(self) -> None:
        pass
