"""The ``crp`` command: one entry point; each package registers its own subcommands.

A package declares a ``crp.commands`` entry point (``pyproject.toml``) naming a
``register(subparsers)`` function. It adds its subparsers with :func:`command`, each naming its
implementation as a ``"module:function"`` string, imported only when that subcommand runs: so
``crp`` starts on a companion computer with only the onboard dependencies, and the links package
never imports the simulator.

Every user error ends as one line, ``crp COMMAND: error: ...`` on stderr with exit status 2:
argument values are checked by the types below as argparse parses them, and what can only be
found later (a file that cannot be written, a missing optional package, a bad parameter file)
is caught here.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import re
import sys
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path

ENTRY_POINT_GROUP = "crp.commands"

# Optional packages and the extra that brings each (pyproject.toml's optional-dependencies).
_OPTIONAL = {
    "numba": "sim",
    "llvmlite": "sim",
    "scipy": "sim",
    "matplotlib": "sim",
    "tqdm": "sim",
    "pyulog": "logs",
    "dask": "cluster",
    "distributed": "cluster",
}


class UsageError(ValueError):
    """Bad user input found after parsing; its text is the whole message."""


# ---- argument types shared by every package's subcommands ---------------------------------


def floats(text: str) -> tuple[float, ...]:
    """``"0.5,1,1.5"`` (commas or spaces) as a tuple of floats."""
    try:
        return tuple(float(x) for x in text.replace(",", " ").split())
    except ValueError:
        msg = f"expected numbers separated by commas, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def number(low: float, high: float, unit: str = "", *, low_open: bool = False,
           what: str = "a number") -> Callable[[str], float]:  # fmt: skip
    """A finite number in [low, high] (``low_open``: (low, high]) as an argparse type: NaN,
    infinities and values outside are refused as the argument is parsed, before any work."""
    unit_text = f" {unit}" if unit else ""
    allowed = f"{'(' if low_open else '['}{low:g}, {high:g}]{unit_text}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            msg = f"expected {what} in {allowed}, got {text!r}"
            raise argparse.ArgumentTypeError(msg) from None
        below = value <= low if low_open else value < low
        if not math.isfinite(value) or below or value > high:
            raise argparse.ArgumentTypeError(f"must be {what} in {allowed}, got {text!r}")
        return value

    parse.__name__ = "number"  # argparse names the type in its messages
    return parse


def whole(low: int, high: int, what: str = "a whole number") -> Callable[[str], int]:
    """An integer in [low, high] as an argparse type (the range said in one line, never the
    list of every allowed value)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {what} in [{low}, {high}], got {text!r}"
            ) from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be {what} in [{low}, {high}], got {value}")
        return value

    parse.__name__ = "whole"
    return parse


# A seed is whatever numpy's SeedSequence takes, kept to 32 bits so that it prints short
seed = whole(0, 2**32 - 1, "a seed")
# MAVLink system and component ids (0 is the broadcast address, never one's own)
mavlink_id = whole(1, 255, "a MAVLink id")


def local_jobs(text: str) -> int:
    """Local worker processes: at least 1 and at most this machine's cores (more processes
    than cores only slow a CPU-bound study; a cluster is sized by its workers, --scheduler)."""
    cores = os.cpu_count() or 1
    return whole(1, cores, f"a number of processes (this machine has {cores} cores)")(text)


_NETWORK = re.compile(r"^(udpin|udpout|udp|udpbcast|tcp|tcpin):(?P<host>[^:]*):(?P<port>[^:]*)$")
_ALLOWED_URLS = ("udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial "
                 "device such as /dev/ttyUSB0:921600")  # fmt: skip


def mavlink_url(text: str) -> str:
    """A pymavlink connection string, checked before anything is opened."""
    m = _NETWORK.match(text)
    if m:
        port = m.group("port")
        if not port.isdigit() or not 1 <= int(port) <= 65535:
            raise argparse.ArgumentTypeError(
                f"{text!r}: port {port!r} must be a number in [1, 65535]"
            )
        if not m.group("host"):
            raise argparse.ArgumentTypeError(f"{text!r}: no host (e.g. 127.0.0.1)")
        return text
    device, _, baud = text.partition(":") if not text.upper().startswith("COM") else (text, "", "")
    if device.startswith("/dev/") or re.fullmatch(r"COM\d+", device, flags=re.I):
        if baud and not (baud.isdigit() and 50 <= int(baud) <= 12_000_000):
            raise argparse.ArgumentTypeError(
                f"{text!r}: baud rate {baud!r} must be a number in [50, 12000000]"
            )
        return text
    raise argparse.ArgumentTypeError(f"{text!r} is not a MAVLink connection string; use "
                                     f"{_ALLOWED_URLS}")  # fmt: skip


def _creatable(path: Path, what: str) -> None:
    """Raise ArgumentTypeError unless ``path`` could be created (its first existing ancestor
    is a writable folder)."""
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"cannot create {what} {str(path)!r}: "
                                         f"{str(parent)!r} is a file, not a folder")  # fmt: skip
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot create {what} {str(path)!r}: "
                                         f"no permission to write in {str(parent)!r}")  # fmt: skip


def out_dir(text: str) -> str:
    """An output folder: an existing folder or one that can be created."""
    path = Path(text)
    if path.exists():
        if not path.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} exists and is not a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"no permission to write in {text!r}")
        return text
    _creatable(path, "the folder")
    return text


def out_file(text: str) -> str:
    """An output file that can be written (its folder is created if needed)."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file name")
    if path.exists():
        if not os.access(path, os.W_OK):
            raise argparse.ArgumentTypeError(f"no permission to overwrite {text!r}")
        return text
    _creatable(path, "the file")
    return text


def out_file_or_dir(text: str) -> str:
    """An output file, or an existing folder to put a dated file in."""
    return out_dir(text) if Path(text).is_dir() else out_file(text)


def in_file(text: str) -> str:
    """An input file that exists and can be read."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text!r}: no such file")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder, not a file")
    if not os.access(path, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text!r}: no permission to read it")
    return text


def add_signing(p: argparse.ArgumentParser, default_link: int) -> None:
    """MAVLink 2 signing options, the same on every process that talks MAVLink."""
    p.add_argument("--signing-key", metavar="FILE", type=in_file,
                   help="MAVLink 2 signing: a key file readable only by its owner (64 hex "
                   "digits, or a passphrase as MAVProxy takes it); then nothing unsigned is "
                   "accepted")  # fmt: skip
    p.add_argument("--signing-link-id", type=int, default=default_link, choices=range(256),
                   metavar="0-255",
                   help=f"this end's signing link id [{default_link}]")  # fmt: skip


def command(sub, name: str, handler: str, **kwargs) -> argparse.ArgumentParser:
    """Add subcommand ``name`` whose implementation is ``handler``: "module:function", called
    with the parsed arguments and returning the exit status."""
    p = sub.add_parser(name, **kwargs)
    p.set_defaults(handler=handler)
    return p


# ---- the command ---------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line naming the argument (and where to find help),
    not the whole usage text; subcommand parsers are of this class too."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _registrars() -> list[Callable]:
    """Every package's ``register``, the links package's first. A package whose registration
    cannot be imported is left out with a warning, so that ``crp onboard`` still runs."""
    eps = sorted(
        entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: (ep.name != "bridge", ep.name)
    )
    if not eps:  # running from a source tree that was never installed
        from bridge import commands

        return [commands.register]
    out = []
    for ep in eps:
        try:
            out.append(ep.load())
        except ImportError as exc:
            print(f"crp: the {ep.name!r} commands are unavailable: {exc}", file=sys.stderr)
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="crp",
        description="crp: collision recovery for bumper-protected quadrotors.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in _registrars():
        register(sub)
    return parser


def _missing_package(exc: ModuleNotFoundError) -> str | None:
    """The one-line message for a missing optional package, or None if it is not one."""
    top = (exc.name or "").split(".")[0]
    if top not in _OPTIONAL:
        return None
    extra = _OPTIONAL[top]
    return f"needs the Python package {top!r}, which is not installed: pip install 'crp[{extra}]'"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    name = f"crp {args.command}"
    try:
        module, _, function = args.handler.partition(":")
        handler = getattr(importlib.import_module(module), function)
        return int(handler(args) or 0)
    except ModuleNotFoundError as exc:
        text = _missing_package(exc)
        if text is None:
            raise
        print(f"{name}: error: {text}", file=sys.stderr)
    except OSError as exc:  # a file or port that cannot be opened, written or created
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"{name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
    except ValueError as exc:  # UsageError, ParamError, LogError: bad input, not a crash
        print(f"{name}: error: {exc}", file=sys.stderr)
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
