"""The onboard process installs on a small ARM companion computer.

``pip install crp`` pulls in only numpy and pymavlink (pyproject.toml); the simulator's
dependencies (scipy, numba, matplotlib, tqdm) and the SITL test clients (MAVSDK, MAVProxy) have
no reliable wheels for armv7/aarch64 boards, or are not wanted there. So every module of
``crp_onboard`` and ``bridge`` may import only the standard library, numpy, pymavlink and the
project's own ``crp_onboard`` and ``bridge``. This is checked two ways:

* statically: every ``import`` statement in every module, at any depth (module level,
  functions, class bodies, ``try`` and ``if TYPE_CHECKING`` blocks alike: a typing-only or
  optional import of a simulator package is still a dependency of the flight code on the
  simulator, which is the coupling this file exists to prevent), plus literal
  ``importlib.import_module("...")`` / ``__import__("...")`` calls;
* dynamically: a fresh interpreter in which the forbidden packages cannot be imported at all
  imports every module, builds the dialect and parses the onboard subcommands.

The ``crp`` command (``bridge/cli.py``) finds the simulator's subcommands through the
``crp.commands`` entry points, so it never names ``sitl`` (tests/test_layers.py checks the other
layers). The one exception: ``bridge/ulog.py`` reads PX4 ULog with pyulog, the optional extra
``crp[logs]``, imported only when a ULog is read (without it, one line says what to install).

Modules are found by walking the package directories, so modules added later are covered.
"""

from __future__ import annotations

import argparse
import ast
import json
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("crp_onboard", "bridge")
# tomli stands in for the standard library's tomllib on Python 3.10 only (a declared dependency
# there, never imported on 3.11 and later).
# fastcrc is pymavlink's own dependency: the generated dialect module (bridge/dialect/crp_v20.py)
# computes its CRCs with it when it imports.
THIRD_PARTY = frozenset({"numpy", "pymavlink", "tomli", "fastcrc"})
ALLOWED = frozenset(sys.stdlib_module_names) | THIRD_PARTY | frozenset(PACKAGES)
# module -> top-level packages it may import inside functions (never at module level)
LAZY_ONLY: dict[str, frozenset[str]] = {"bridge.ulog": frozenset({"pyulog"})}
# What the dynamic check makes unimportable: the simulator and its dependencies, the SITL test
# clients, the benchmark's comparison simulator, and fuzzy-logic packages that a CRI
# implementation might reach for.
BLOCKED = (
    "scipy",
    "numba",
    "matplotlib",
    "tqdm",
    "mavsdk",
    "MAVProxy",
    "skfuzzy",
    "simpful",
    "rotorpy",
    "sitl",
)
# The simulator package's registration of its subcommands (sitl/cli.py, argparse only) is
# installed on the companion computer with the rest of the distribution and must import there.
UNBLOCKED = ("sitl", "sitl.cli")
# Subcommands that run on the companion computer; checked when they are registered.
ONBOARD_SUBCOMMANDS = ("onboard", "replay")


@dataclass(frozen=True)
class Module:
    name: str  # dotted module name, e.g. "bridge.cli"
    path: Path  # the source file
    is_package: bool  # an __init__.py: relative imports resolve against the module itself

    @property
    def relpath(self) -> str:
        try:
            return self.path.relative_to(ROOT).as_posix()
        except ValueError:  # synthetic modules in the checker's own tests
            return self.path.as_posix()


@dataclass(frozen=True)
class Violation:
    module: str
    path: str
    line: int
    statement: str  # the import as written (unparsed)
    imported: str | None  # the absolute module name; None if it cannot be resolved
    reason: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line} ({self.module}): `{self.statement}`: {self.reason}"


def onboard_modules(root: Path = ROOT) -> list[Module]:
    """Every module of the onboard packages, from the file tree (no imports needed)."""
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            parts = path.relative_to(root).with_suffix("").parts
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            found.append(Module(".".join(parts), path, is_package))
    return found


def _resolve(module: Module, node: ast.ImportFrom) -> str | None:
    """The absolute name a ``from ... import`` refers to; None if it climbs above the root."""
    if node.level == 0:
        return node.module or ""
    package = module.name if module.is_package else module.name.rpartition(".")[0]
    parts = package.split(".") if package else []
    if node.level - 1 >= len(parts):
        return None
    base = ".".join(parts[: len(parts) - (node.level - 1)])
    return f"{base}.{node.module}" if node.module else base


def _literal_import_call(node: ast.Call) -> str | None:
    """The module named by ``importlib.import_module("x")`` or ``__import__("x")``, if literal."""
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
    if name not in ("import_module", "__import__") or not node.args:
        return None
    first = node.args[0]
    if isinstance(first, ast.Constant) and isinstance(first.value, str):
        return first.value
    return None


def _imports(module: Module, tree: ast.AST) -> Iterator[tuple[ast.AST, str | None, bool]]:
    """(node, absolute module name or None if unresolvable, inside a function?) for every
    import in ``tree``, at any depth."""

    def walk(node: ast.AST, in_function: bool) -> Iterator[tuple[ast.AST, str | None, bool]]:
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node, alias.name, in_function
        elif isinstance(node, ast.ImportFrom):
            yield node, _resolve(module, node), in_function
        elif isinstance(node, ast.Call):
            name = _literal_import_call(node)
            if name is not None:
                yield node, name, in_function
        inner = in_function or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
        for child in ast.iter_child_nodes(node):
            yield from walk(child, inner)

    yield from walk(tree, False)


def check_module(module: Module, source: str | None = None) -> list[Violation]:
    """The imports of ``module`` that would not be satisfied on the companion computer."""
    if source is None:
        source = module.path.read_text(encoding="utf-8")
    tree = ast.parse(source, filename=str(module.path))
    lazy_only = LAZY_ONLY.get(module.name, frozenset())
    found = []
    for node, name, in_function in _imports(module, tree):
        statement = ast.unparse(node)
        if name is None:
            reason = "relative import climbs above the top-level package"
        else:
            top = name.partition(".")[0]
            if top in ALLOWED or (top in lazy_only and in_function):
                continue
            if top in lazy_only:
                reason = (
                    f"{top} may be imported only inside a function (a simulator subcommand), "
                    "not at module level: `crp onboard` would then need the simulator"
                )
            else:
                reason = (
                    f"forbidden import of {name}: {top} is not in the standard library, "
                    f"numpy or pymavlink (the onboard dependencies)"
                )
        found.append(Violation(module.name, module.relpath, node.lineno, statement, name, reason))
    return found


MODULES = onboard_modules()


def test_the_walk_finds_the_onboard_modules():
    """Guards the parametrized tests below against silently checking nothing."""
    names = {m.name for m in MODULES}
    assert {"crp_onboard", "bridge", "bridge.cli", "bridge.dialect", "bridge.links"} <= names
    assert all(m.path.is_file() for m in MODULES)


@pytest.mark.parametrize("module", MODULES, ids=[m.name for m in MODULES])
def test_module_imports_only_onboard_dependencies(module: Module):
    violations = check_module(module)
    assert not violations, "imports the companion computer cannot satisfy:\n" + "\n".join(
        map(str, violations)
    )


# The checker's own tests: each source must produce exactly the listed (line, top-level name)
# violations, so that a checker that accepts everything fails here.
CHECKER_CASES = {
    "stdlib, numpy, pymavlink and own packages pass": (
        "crp_onboard.x",
        """\
        import os, sys
        import numpy as np
        from pymavlink import mavutil
        from bridge.dialect import load
        from . import sibling
        from .sub import thing
        """,
        [],
    ),
    "module- and function-level third-party imports": (
        "crp_onboard.x",
        """\
        import scipy.signal
        def f():
            from numba import njit
            import matplotlib.pyplot as plt
        """,
        [(1, "scipy"), (3, "numba"), (4, "matplotlib")],
    ),
    "optional and typing-only imports are still dependencies": (
        "bridge.x",
        """\
        from typing import TYPE_CHECKING
        try:
            import skfuzzy
        except ImportError:
            skfuzzy = None
        if TYPE_CHECKING:
            from sitl.vehicle import Vehicle
        """,
        [(3, "skfuzzy"), (7, "sitl")],
    ),
    "literal dynamic imports": (
        "bridge.x",
        """\
        import importlib
        tqdm = importlib.import_module("tqdm")
        mavsdk = __import__("mavsdk")
        """,
        [(2, "tqdm"), (3, "mavsdk")],
    ),
    "sitl in bridge, even lazily": (
        "bridge.echo",
        """\
        def f():
            from sitl.studies.commands import simulate
        """,
        [(2, "sitl")],
    ),
    "bridge.cli: sitl nowhere": (
        "bridge.cli",
        """\
        import sitl
        class C:
            from sitl import chapter3
        def main():
            from sitl.studies.commands import simulate
            import scipy
        """,
        [(1, "sitl"), (3, "sitl"), (5, "sitl"), (6, "scipy")],
    ),
    "relative import above the root": (
        "bridge",
        "from .. import sitl\n",
        [(1, None)],
    ),
}


@pytest.mark.parametrize(
    ("name", "source", "expected"), CHECKER_CASES.values(), ids=list(CHECKER_CASES)
)
def test_checker(name: str, source: str, expected: list[tuple[int, str | None]]):
    is_package = name in PACKAGES
    module = Module(name, Path(name.replace(".", "/") + ".py"), is_package)
    violations = check_module(module, textwrap.dedent(source))
    for v in violations:  # the message names the file, the line and the import
        assert str(v).startswith(f"{v.path}:{v.line} ") and v.statement in str(v)
    got = [(v.line, v.imported and v.imported.partition(".")[0]) for v in violations]
    assert got == expected


# Runs in a fresh interpreter, so that nothing this test process imported (conftest imports the
# simulator) can satisfy an import. argv[1] is a JSON config; prints a JSON report.
PROBE = r"""
import argparse, contextlib, importlib, importlib.abc, io, json, os, sys, traceback

cfg = json.loads(sys.argv[1])
blocked = set(cfg["blocked"])
unblocked = set(cfg["unblocked"])
roots = tuple(cfg["roots"])
report = {"problems": [], "imported": [], "subcommands": []}
problems = report["problems"]

# A blocked package already loaded at start-up (by a .pth file, say) would bypass the finder.
preloaded = sorted(m for m in sys.modules if m.partition(".")[0] in blocked)
if preloaded:
    problems.append(f"already imported at interpreter start-up: {preloaded}")


def where():
    # The innermost frame outside the import machinery is the import statement; name the
    # project's frame too when the import came through a third-party module.
    stack = [
        f for f in traceback.extract_stack()[:-2]
        if not f.filename.startswith("<frozen") and not f.filename.endswith("importlib/__init__.py")
    ]
    own = [f for f in stack if f.filename.startswith(roots)]
    text = f"{rel(stack[-1].filename)}:{stack[-1].lineno}" if stack else "?"
    if own and own[-1] is not stack[-1]:
        text += f" (reached from {rel(own[-1].filename)}:{own[-1].lineno})"
    return text


def rel(filename):
    return filename.removeprefix(cfg["root"] + "/")


class Blocker(importlib.abc.MetaPathFinder):
    # Makes the packages not installed on the companion computer unimportable, and records
    # every attempt, including ones the importer catches (an optional import still changes
    # what the flight code does on the board).
    attempts = []

    def find_spec(self, fullname, path=None, target=None):
        if fullname.partition(".")[0] not in blocked or fullname in unblocked:
            return None
        self.attempts.append(f"{where()}: forbidden import of {fullname}")
        raise ModuleNotFoundError(f"No module named {fullname!r} (blocked)", name=fullname)


sys.meta_path.insert(0, Blocker())

# The blocker must work, or the rest proves nothing.
for name in ("scipy.linalg", "sitl.studies.commands"):
    try:
        importlib.import_module(name)
    except ImportError:
        pass
    else:
        problems.append(f"the blocker let {name} through")
Blocker.attempts.clear()

for name in cfg["modules"]:
    try:
        importlib.import_module(name)
    except BaseException as exc:
        tb = traceback.extract_tb(exc.__traceback__)
        own = [f for f in tb if f.filename.startswith(roots)]
        at = f" at {rel(own[-1].filename)}:{own[-1].lineno}" if own else ""
        problems.append(f"import {name} failed{at}: {type(exc).__name__}: {exc}")
    else:
        report["imported"].append(name)

# The onboard process builds the dialect at start-up (mavgen, in pymavlink): do it from scratch.
os.environ["XDG_CACHE_HOME"] = cfg["cache"]
try:
    import bridge.dialect
    if not hasattr(bridge.dialect.load(), "MAVLink_crp_status_message"):
        problems.append("the dialect has no CRP_STATUS")
except BaseException as exc:
    problems.append(f"building the dialect failed: {type(exc).__name__}: {exc}")


def run_cli(argv):
    # argparse exits after --help; 0 means the parser was built and parsed.
    from bridge.cli import main
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            main(argv)
    except SystemExit as exc:
        if exc.code not in (0, None):
            problems.append(f"crp {' '.join(argv)} exited {exc.code}: {out.getvalue()}")
    except BaseException as exc:
        problems.append(f"crp {' '.join(argv)} raised {type(exc).__name__}: {exc}")
    else:
        problems.append(f"crp {' '.join(argv)} did not exit after printing help")
    return out.getvalue()


try:
    from bridge.cli import build_parser
    parser = build_parser()
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    registered = set(actions[0].choices) if actions else set()
    run_cli(["--help"])
    for cmd in cfg["subcommands"]:
        if cmd in registered:
            if f"crp {cmd}" not in run_cli([cmd, "--help"]):
                problems.append(f"crp {cmd} --help printed no usage line")
            report["subcommands"].append(cmd)
except BaseException as exc:
    problems.append(f"building the crp parser failed: {type(exc).__name__}: {exc}")

problems.extend(Blocker.attempts)
print(json.dumps(report))
"""


def run_probe(
    tmp_path: Path, root: Path, modules: list[str], packages: tuple[str, ...] = PACKAGES
) -> dict:
    """Run PROBE in a fresh interpreter on ``modules`` (of ``packages`` under ``root``)."""
    cfg = {
        "blocked": BLOCKED,
        "unblocked": UNBLOCKED,
        "root": str(root),
        "roots": [str(root / p) + "/" for p in packages],
        "modules": modules,
        "cache": str(tmp_path / "cache"),  # build the dialect from scratch, as on a new board
        "subcommands": ONBOARD_SUBCOMMANDS,
    }
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(cfg)],
        capture_output=True,
        text=True,
        # Not the checkout: the packages come from the installed distribution (the editable
        # install maps them to this tree), and cwd is first on sys.path for the probe's own test.
        cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode == 0, f"the probe crashed:\n{proc.stdout}\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_onboard_modules_import_without_simulator_packages(tmp_path: Path):
    """Every onboard module imports, the dialect builds and ``crp onboard --help`` /
    ``crp replay --help`` (once registered) parse, with the forbidden packages unimportable."""
    modules = [m.name for m in MODULES]
    report = run_probe(tmp_path, ROOT, modules)
    assert not report["problems"], "on a companion computer without the simulator:\n" + "\n".join(
        report["problems"]
    )
    assert report["imported"] == modules
    # Every onboard subcommand registered now was parsed in the probe, none skipped.
    from bridge.cli import build_parser

    actions = build_parser()._actions
    (subparsers,) = [a for a in actions if isinstance(a, argparse._SubParsersAction)]
    registered = [c for c in ONBOARD_SUBCOMMANDS if c in subparsers.choices]
    assert report["subcommands"] == registered


def test_probe_reports_forbidden_imports(tmp_path: Path):
    """The probe itself: a module that imports scipy (even optionally) and one that imports
    sitl at module level are both reported with file, line and name."""
    pkg = tmp_path / "fakepkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "optional.py").write_text(
        "try:\n    import scipy.signal\nexcept ImportError:\n    scipy = None\n"
    )
    (pkg / "eager.py").write_text('"""doc"""\nfrom sitl.vehicle import load_vehicle\n')
    modules = ["fakepkg", "fakepkg.optional", "fakepkg.eager"]
    report = run_probe(tmp_path, tmp_path, modules, packages=("fakepkg",))
    assert report["imported"] == ["fakepkg", "fakepkg.optional"]
    problems = "\n".join(report["problems"])
    assert "fakepkg/optional.py:2: forbidden import of scipy" in problems
    assert "fakepkg/eager.py:2: forbidden import of sitl" in problems
    assert "import fakepkg.eager failed at fakepkg/eager.py:2: ModuleNotFoundError" in problems
