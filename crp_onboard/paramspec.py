"""Declared, validated parameters: the one TOML validator of crp (the flight code's
``params/pipeline.toml`` and the simulator's files in ``params/`` alike).

A schema is a nested dict of :class:`Field` objects mirroring a file's tables, each with its
kind, range, unit and allowed strings. :func:`validate` checks every key against it (missing
keys, unknown keys, types, shapes and ranges) and collects *all* problems; :func:`load_toml`
raises one :class:`ParamError` that names the file, each key, the value and what is allowed.
Nothing is returned unless the whole file is valid, so a caller never sees half a vehicle.
Standard library and numpy only: it runs on the companion computer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10 (an ODROID's Ubuntu 22.04): the same parser, from PyPI
    import tomli as tomllib


class ParamError(ValueError):
    """A parameter file or value is invalid; the message lists every problem found."""


@dataclass(frozen=True)
class Field:
    """One expected key.

    Args:
        kind: ``"float"``, ``"int"``, ``"bool"``, ``"str"`` or ``"array"``.
        shape: for arrays, the required shape, e.g. ``(4, 3)``.
        low, high: inclusive bounds for numbers (every element of an array).
        low_open: if True the lower bound is exclusive (``> low``).
        choices: allowed strings.
        unit: shown in error messages.
        optional: the key may be absent (then ``default`` is used).
        description: what the parameter is (for listings and docs).
    """

    kind: str
    shape: tuple[int, ...] | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] | None = None
    unit: str = ""
    optional: bool = False
    default: Any = None
    description: str = ""

    def describe(self) -> str:
        """What values are allowed, for error messages."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        bracket = "(" if self.low_open else "["
        rng = f"{bracket}{lo}, {hi}]"
        what = {"float": "a number", "int": "an integer", "bool": "true or false"}.get(
            self.kind, self.kind
        )
        if self.kind == "array":
            what = f"an array of shape {self.shape} of numbers"
        if self.kind in ("float", "int", "array"):
            what += f" in {rng}" + (f" {self.unit}" if self.unit else "")
        return what


def _check_number(x: float, field: Field) -> bool:
    if not math.isfinite(x):
        return False
    if field.low is not None and (x <= field.low if field.low_open else x < field.low):
        return False
    return not (field.high is not None and x > field.high)


def check_value(value: Any, field: Field) -> tuple[Any, str | None]:
    """Validate and convert one value; returns ``(converted, problem-or-None)``."""
    if field.kind == "bool":
        if not isinstance(value, bool):
            return None, f"got {value!r}, expected {field.describe()}"
        return value, None
    if field.kind == "str":
        if not isinstance(value, str) or (field.choices and value not in field.choices):
            return None, f"got {value!r}, expected {field.describe()}"
        return value, None
    if field.kind in ("float", "int"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None, f"got {value!r} ({type(value).__name__}), expected {field.describe()}"
        if field.kind == "int" and not isinstance(value, int):
            return None, f"got {value!r}, expected {field.describe()}"
        if not _check_number(float(value), field):
            return None, f"got {value!r}, expected {field.describe()}"
        return (int(value) if field.kind == "int" else float(value)), None
    if field.kind == "array":
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            return None, f"got {value!r}, expected {field.describe()}"
        if field.shape is not None and arr.shape != field.shape:
            return None, f"has shape {arr.shape}, expected {field.describe()}"
        bad = [x for x in arr.ravel() if not _check_number(float(x), field)]
        if bad:
            return None, f"element {bad[0]!r} out of range, expected {field.describe()}"
        return arr, None
    raise AssertionError(f"unknown field kind {field.kind}")


def validate(data: dict, schema: dict, where: str, prefix: str = "") -> tuple[dict, list[str]]:
    """Check ``data`` against ``schema``; returns the converted dict and a list of problems."""
    out: dict = {}
    problems: list[str] = []
    for key in data:
        if key not in schema:
            allowed = ", ".join(sorted(schema))
            problems.append(f"{where}: unknown key '{prefix}{key}' (allowed here: {allowed})")
    for key, spec in schema.items():
        name = f"{prefix}{key}"
        if isinstance(spec, dict):
            sub = data.get(key)
            if not isinstance(sub, dict):
                problems.append(f"{where}: missing table [{name}]")
                continue
            out[key], sub_problems = validate(sub, spec, where, name + ".")
            problems += sub_problems
            continue
        if key not in data:
            if spec.optional:
                out[key] = spec.default
            else:
                problems.append(f"{where}: missing key '{name}' ({spec.describe()})")
            continue
        value, problem = check_value(data[key], spec)
        if problem:
            problems.append(f"{where}: '{name}' {problem}")
        out[key] = value
    return out, problems


def read_toml(path: Path | str, what: str = "parameter file") -> dict:
    """The TOML of ``path`` as a dict; ParamError if it is missing or not TOML."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ParamError(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise ParamError(f"{path}: a folder, not a {what}") from None
    except UnicodeDecodeError as exc:
        raise ParamError(f"{path}: not UTF-8 text (byte {exc.start}): a {what} is TOML, "
                         "which is UTF-8") from None  # fmt: skip
    except tomllib.TOMLDecodeError as exc:
        raise ParamError(f"{path}: not valid TOML: {exc}") from None


def load_toml(path: Path | str, schema: dict) -> dict:
    """Read and validate a TOML file; raise ParamError listing every problem."""
    values, problems = validate(read_toml(path), schema, str(path))
    if problems:
        raise ParamError("\n".join(problems))
    return values
