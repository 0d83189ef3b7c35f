"""crp's MAVLink dialect (``crp.xml``: common.xml plus the pipeline's messages).

The Python module is built from the XML with pymavlink's own generator, mavgen, when the package
is built (``setup.py``: into the wheel, or into this folder for an editable install) as
``crp_v20.py``, whose first line records the hash of the XML it was made from. :func:`load`
imports it when that hash is the XML's; otherwise (the XML was edited since the install) it
generates the module once into ``~/.cache/crp/dialect/``, keyed by the XML and the pymavlink
version, so the module in use always matches the XML in this folder. The generated code is
self-contained: it does not depend on the pymavlink version that runs it, nor on pymavlink's
MAVLINK20 setting: crp's links frame, sign and parse with this module alone (MAVLink 2), so no
crp module sets an environment variable as a side effect of being imported.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import os
import shutil
import sys
import tempfile
from functools import cache
from importlib.metadata import version
from pathlib import Path
from types import ModuleType

XML = Path(__file__).with_name("crp.xml")
# The module made at build time, and the marker of its first line
BUILT = Path(__file__).with_name("crp_v20.py")
KEY_LINE = "# crp dialect built from crp.xml sha256 "
# Definitions crp.xml includes, taken from pymavlink's own copies.
_INCLUDES = ("common.xml", "standard.xml", "minimal.xml")


def _cache_dir() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    key = hashlib.sha256(XML.read_bytes() + version("pymavlink").encode()).hexdigest()[:16]
    return base / "crp" / "dialect" / key


def xml_key() -> str:
    return hashlib.sha256(XML.read_bytes()).hexdigest()


def build(out: Path) -> Path:
    """Generate the dialect module into ``out`` (a .py path) with mavgen; returns ``out``.
    Its first line records :func:`xml_key`."""
    import pymavlink
    from pymavlink.generator import mavgen

    src = Path(pymavlink.__file__).parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory() as tmp:
        for name in _INCLUDES:
            shutil.copy(src / name, tmp)
        shutil.copy(XML, tmp)
        opts = mavgen.Opts(output=str(out), wire_protocol="2.0", language="Python3", validate=True)
        log = io.StringIO()  # mavgen narrates every step on stdout
        with contextlib.redirect_stdout(log):
            ok = mavgen.mavgen(opts, [str(Path(tmp) / XML.name)])
        if not ok:
            raise RuntimeError(f"mavgen failed on {XML}:\n{log.getvalue()}")
    out.write_text(f"{KEY_LINE}{xml_key()}\n" + out.read_text(encoding="utf-8"), encoding="utf-8")
    return out


def built_is_current(path: Path = BUILT) -> bool:
    """Whether the build-time module exists and was made from crp.xml as it is now."""
    try:
        with path.open(encoding="utf-8") as f:
            first = f.readline().strip()
    except OSError:
        return False
    return first == f"{KEY_LINE}{xml_key()}"


@cache
def load() -> ModuleType:
    """The generated dialect module: the build-time one, or one built now and cached."""
    path = BUILT if built_is_current() else _cache_dir() / "crp.py"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.py")
        build(tmp)
        tmp.replace(path)  # atomic: parallel processes never import half a file
    spec = importlib.util.spec_from_file_location("crp_dialect", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # so that its messages pickle and introspect by name
    spec.loader.exec_module(module)
    return module
