"""Which implementation of the physics kernel the simulator calls: compiled, or interpreted.

The kernel (``sitl.physics``) is written for numba, which compiles it on its first use and
caches the result; on a fresh install that compile takes 20–30 s. A real-time SITL cannot make
its user wait that long for a vehicle, so ``crp sitl`` starts on the *same functions run by the
Python interpreter* (numba's decorators left off: identical source, identical arithmetic, about
a hundred times slower, which real time still allows outside a collision) while a separate
process compiles the kernel into the cache, and then changes over (:class:`BackgroundCompile`).

:data:`active` is the kernel every :class:`sitl.simulator.Simulator` calls; :func:`use`
changes it for all of them at once, between two steps.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

# the kernel's modules, in dependency order (each imports only the ones before it)
MODULES = ("quat", "model", "contact", "dynamics", "integrator")


@dataclass(frozen=True)
class Kernel:
    """The entry points the simulator calls, from one implementation."""

    name: str  # "compiled" or "interpreted"
    advance_io: Callable
    derivatives_io: Callable
    contact_outputs_io: Callable


def _from_modules(name: str, dynamics: ModuleType, integrator: ModuleType) -> Kernel:
    return Kernel(name, integrator.advance_io, dynamics.derivatives_io,
                  dynamics.contact_outputs_io)  # fmt: skip


def compiled() -> Kernel:
    """The numba kernel (compiled, or loaded from numba's cache, at its first call)."""
    from sitl.physics import dynamics, integrator

    return _from_modules("compiled", dynamics, integrator)


def cache_is_warm() -> bool:
    """Whether numba's cache holds every entry point compiled from this source (so loading it
    takes a second, not a compile): read from numba's own cache index, an internal API, so
    False when it cannot tell."""
    try:
        from sitl.physics import dynamics, integrator

        entries = (integrator.advance_io, dynamics.derivatives_io, dynamics.contact_outputs_io)
        return all(len(d._cache._cache_file._load_index()) > 0 for d in entries)
    except Exception:
        return False


_INTERPRETED: Kernel | None = None


def interpreted() -> Kernel:
    """The kernel's own functions without numba: a second copy of ``sitl.physics``'s modules
    imported with ``numba.config.DISABLE_JIT`` on (numba then leaves the functions as they
    are), so that they call one another uncompiled. The compiled modules are untouched."""
    global _INTERPRETED
    if _INTERPRETED is not None:
        return _INTERPRETED
    from numba.core import config

    import sitl.physics as package

    names = [f"sitl.physics.{m}" for m in MODULES]
    saved = {n: sys.modules.pop(n) for n in names if n in sys.modules}
    saved_attrs = {m: getattr(package, m) for m in MODULES if hasattr(package, m)}
    disabled = config.DISABLE_JIT
    config.DISABLE_JIT = True
    try:
        loaded = {n: importlib.import_module(n) for n in names}
    finally:
        config.DISABLE_JIT = disabled
        for n in names:  # the compiled modules back in place, for everyone else
            sys.modules.pop(n, None)
        sys.modules.update(saved)
        for m in MODULES:
            if m in saved_attrs:
                setattr(package, m, saved_attrs[m])
            elif hasattr(package, m):
                delattr(package, m)
    _INTERPRETED = _from_modules(
        "interpreted", loaded["sitl.physics.dynamics"], loaded["sitl.physics.integrator"]
    )
    return _INTERPRETED


active: Kernel | None = None  # None: the compiled one, looked up at first use


def current() -> Kernel:
    """The kernel simulators call now."""
    global active
    if active is None:
        active = compiled()
    return active


def use(kernel: Kernel) -> None:
    """Make every simulator call ``kernel`` from its next step on."""
    global active
    active = kernel


# What the compiling process runs: every entry point once, so that numba writes each to its
# cache (sitl.server.server._warm_kernel, on the thesis's vehicle and wall: the types, and so
# the compiled code, are the same for every vehicle and wall).
_COMPILE = (
    "import os; os.nice(10); "
    "from sitl.server.server import _warm_kernel; from sitl.simulator import Wall; "
    "from sitl.vehicle import load_vehicle; _warm_kernel(load_vehicle('navi'), Wall.thesis())"
)


class BackgroundCompile:
    """Compile the kernel into numba's cache in another process, while this one runs the
    interpreted kernel; then load it here, on a thread, and change over.

    :meth:`poll`, called once per sample by the real-time loop, costs a dictionary look-up
    until the compiled kernel is ready, and changes :data:`active` over then (between two
    steps, so that no step mixes the two). ``state`` is "compiling", "loading", "compiled"
    or "failed" (the interpreted kernel then stays, and ``error`` says why).
    """

    def __init__(self) -> None:
        self.state = "compiling"
        self.error = ""
        self._ready: Kernel | None = None
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _COMPILE],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env=dict(os.environ),
        )
        use(interpreted())

    def poll(self) -> str:
        """Advance the change-over if its next stage is due; returns ``state``."""
        if self.state == "compiling":
            code = self._proc.poll()
            if code is None:
                return self.state
            if code != 0:
                err = self._proc.stderr.read().decode(errors="replace").strip().splitlines()
                self.state, self.error = "failed", (err[-1] if err else f"exit code {code}")
                return self.state
            self._proc.stderr.close()
            self.state = "loading"
            threading.Thread(target=self._load, name="crp-kernel-load", daemon=True).start()
        elif self.state == "loading" and self._ready is not None:
            use(self._ready)
            self.state = "compiled"
        return self.state

    def _load(self) -> None:
        """Load every compiled entry point from the cache the other process wrote (the first
        call of each does it), on a throw-away simulator."""
        from sitl.server.server import _warm_kernel
        from sitl.simulator import Wall
        from sitl.vehicle import load_vehicle

        try:
            _warm_kernel(load_vehicle("navi"), Wall.thesis(), compiled())
        except Exception as exc:  # a broken compile must not stop the SITL
            self.state, self.error = "failed", f"{type(exc).__name__}: {exc}"
            return
        self._ready = compiled()

    def close(self) -> None:
        if self._proc.poll() is None:
            self._proc.terminate()
            self._proc.wait(timeout=10)
