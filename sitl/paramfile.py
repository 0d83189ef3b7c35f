"""The simulator's parameter files in ``params/``: where they are, and presets by name.

Validation is the flight code's (``crp_onboard.paramspec``: one validator for every TOML file
of crp), re-exported here for the simulator's modules.
"""

from __future__ import annotations

import os
from pathlib import Path

from crp_onboard.paramspec import (
    Field,
    ParamError,
    check_value,
    load_toml,
    read_toml,
    tomllib,
    validate,
)

__all__ = ["PARAMS_DIR", "Field", "ParamError", "check_value", "load_toml", "read_toml",
           "resolve", "tomllib", "validate"]  # fmt: skip

# The repository's params/ folder (the package is installed editable, see README); a user's own
# folder of the same layout can be named by CRP_PARAMS.
PARAMS_DIR = Path(os.environ.get("CRP_PARAMS", Path(__file__).resolve().parent.parent / "params"))


def resolve(name_or_path: str, folder: str) -> Path:
    """A preset name (``navi``) in ``params/<folder>/`` or a path to a file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    candidate = PARAMS_DIR / folder / f"{name_or_path}.toml"
    if not candidate.exists():
        known = sorted(f.stem for f in (PARAMS_DIR / folder).glob("*.toml"))
        raise ParamError(f"unknown {folder[:-1]} '{name_or_path}' (known: {', '.join(known)})")
    return candidate
