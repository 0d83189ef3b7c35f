"""The compiled (numba) kernel: rigid body, rotors, bumper contact and the integrator.

numba caches compiled functions per source file, but does not notice when a function that
another file calls has changed, so an edit to ``dynamics.py`` could leave a stale compiled
``integrator.advance`` behind. The cache folder is therefore keyed by a hash of every kernel
source: any edit here compiles afresh. ``NUMBA_CACHE_DIR``, if set, is used as given.
"""

import hashlib
import os
from pathlib import Path

import numba

if not os.environ.get("NUMBA_CACHE_DIR"):
    _sources = sorted(Path(__file__).parent.glob("*.py"))
    _digest = hashlib.sha256(b"".join(p.read_bytes() for p in _sources)).hexdigest()[:16]
    _base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    numba.config.CACHE_DIR = str(_base / "crp" / "numba" / _digest)
