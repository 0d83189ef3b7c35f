"""The packages' layers point one way: the flight code at the bottom, the links on it, the
simulator on both, and the studies on the simulator.

    crp_onboard  <-  bridge  <-  sitl (model, autopilot, server)  <-  sitl.studies, sitl.gap

Checked on every import statement at any depth (module level, functions, class bodies, ``try``
and ``TYPE_CHECKING`` blocks): a lazy import is still a dependency. Modules are found by walking
the package folders, so new modules are covered.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# (importing module prefix, imported module prefixes it must not reach, why)
RULES = (
    ("crp_onboard", ("bridge", "sitl"), "the flight code depends on nothing of ours"),
    ("bridge", ("sitl",), "the links never import the simulator"),
    ("sitl", ("sitl.studies", "sitl.gap"), "the model and the server do not import the studies"),
)
# sitl's own study folders and its command-line registration sit above the rule above
ABOVE_THE_MODEL = ("sitl.studies", "sitl.gap", "sitl.cli")


def _modules() -> list[tuple[str, Path]]:
    out = []
    for pkg in ("crp_onboard", "bridge", "sitl"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.append((".".join(parts), path))
    return out


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def imported_names(module: str, path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file."""
    is_package = path.name == "__init__.py"
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            found.append((node.lineno, name))
            # ``from sitl import studies`` reaches sitl.studies
            found += [(node.lineno, f"{name}.{a.name}") for a in node.names]
    return found


def violations(module: str, path: Path) -> list[str]:
    """One line per import statement that reaches a forbidden layer."""
    out: dict[int, str] = {}
    for prefix, forbidden, why in RULES:
        if not _within(module, prefix):
            continue
        if prefix == "sitl" and any(_within(module, a) for a in ABOVE_THE_MODEL):
            continue
        for line, name in imported_names(module, path):
            if line not in out and any(_within(name, f) for f in forbidden):
                out[line] = f"{path.name}:{line}: {module} imports {name} ({why})"
    return list(out.values())


MODULES = _modules()


def test_the_walk_finds_every_layer():
    names = {m for m, _ in MODULES}
    assert {"crp_onboard.pipeline", "bridge.onboard", "sitl.server.server", "sitl.studies.demo",
            "sitl.gap.diagnose", "sitl.physics.integrator"} <= names  # fmt: skip


@pytest.mark.parametrize(("module", "path"), MODULES, ids=[m for m, _ in MODULES])
def test_imports_point_down_the_layers(module: str, path: Path):
    assert violations(module, path) == []


@pytest.mark.parametrize(
    ("module", "source", "expected"),
    [
        ("crp_onboard.x", "def f():\n    from bridge.links import Link\n", 1),
        ("crp_onboard.x", "from sitl.vehicle import Vehicle\n", 1),
        ("bridge.x", "try:\n    import sitl.server\nexcept ImportError:\n    pass\n", 1),
        ("bridge.x", "from crp_onboard.bus import Bus\n", 0),
        ("sitl.server.x", "from sitl import studies\n", 1),
        ("sitl.server.x", "from ..studies.flight import fly\n", 1),
        ("sitl.server.x", "from sitl.physics import model\n", 0),
        ("sitl.studies.x", "from sitl.gap import events\n", 0),
    ],
)
def test_the_checker_sees_violations(module, source, expected, tmp_path):
    path = tmp_path / (module.split(".")[-1] + ".py")
    path.write_text(source)
    found = violations(module, path)
    assert len(found) == expected, found
