"""The packages' layers point one way, bottom first:

    crp_onboard  <-  bridge  <-  sitl.physics  <-  the model's parts (sitl.vehicle, .kernel,
    .effects, .state, …)  <-  sitl.sensors, sitl.control, sitl.unmodelled  <-  sitl.simulator
    (and its trials)  <-  sitl.server  <-  sitl.studies, sitl.gap, sitl.cli

A module imports only its own layer and those below (:data:`LAYERS`): the flight code depends
on nothing of ours, the links never import the simulator, the sensors and the autopilot read
the simulator through ``sitl.state`` and never import it, the studies sit above the server.
Checked on every import statement at any depth (module level, functions, class bodies, ``try``
and ``TYPE_CHECKING`` blocks): a lazy import is still a dependency. Modules are found by walking
the package folders, so a new module is covered, and one no layer names fails until it is
placed. Separately, no import cycle runs between folders (:func:`folder_cycles`; a module at a
package's root, beside the folders, counts as its own).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# (layer, module prefixes in it), bottom first; a module is in the layer of its longest prefix
LAYERS = (
    ("the flight code", ("crp_onboard",)),
    ("the links", ("bridge",)),
    ("the physics kernel", ("sitl.physics",)),
    ("the model's parts", ("sitl", "sitl.paramfile", "sitl.rotations", "sitl.vehicle",
                           "sitl.effects", "sitl.state", "sitl.classify", "sitl.progress",
                           "sitl.runner", "sitl.kernel")),
    ("the sensors, effects and autopilot, below the simulator",
     ("sitl.sensors", "sitl.unmodelled", "sitl.control")),
    ("the simulator and its trials", ("sitl.simulator", "sitl.scenario", "sitl.trial")),
    ("the server", ("sitl.server",)),
    ("the studies", ("sitl.studies", "sitl.gap", "sitl.cli")),
)  # fmt: skip
# Known and not yet mended (each must still occur, so that a mended one is taken off):
# sitl.kernel's BackgroundCompile loads the compiled kernel by warming it on a throw-away
# simulator (sitl.server.server._warm_kernel), lazily, on a thread; it belongs with the server.
KNOWN_UPWARD = {("sitl.kernel", "sitl.server.server"), ("sitl.kernel", "sitl.simulator")}
# The gap's diagnosis flies the studies' flights and campaigns while the studies load the gap's
# fitted model (sitl.gap.model); and the kernel's lazy imports above.
KNOWN_FOLDER_CYCLES = (
    {"sitl.gap", "sitl.studies"},
    {"sitl.kernel", "sitl.scenario", "sitl.server", "sitl.simulator"},
)


def layer_of(name: str) -> int | None:
    """Index in :data:`LAYERS` of a module of ours (None: not ours, e.g. numpy).

    ``sitl`` alone is the package's ``__init__``: its submodules are placed one by one."""
    best, found = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            exact = p == "sitl"
            if (name == p or (not exact and name.startswith(p + "."))) and len(p) > best:
                best, found = len(p), i
    return found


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


def violations(module: str, path: Path, known=frozenset()) -> list[str]:
    """One line per import statement that reaches a higher layer (or a module no layer has),
    but the (module, imported module prefix) pairs in ``known``."""
    here = layer_of(module)
    if here is None:
        return [f"{path.name}: {module} is in no layer of LAYERS (place it)"]
    out: dict[int, str] = {}
    for line, name in imported_names(module, path):
        there = layer_of(name)
        if any(m == module and _within(name, n) for m, n in known):
            continue
        if line not in out and there is not None and there > here:
            out[line] = (f"{path.name}:{line}: {module} imports {name} "
                         f"({LAYERS[here][0]} is below {LAYERS[there][0]})")  # fmt: skip
    return list(out.values())


def _unit(module: str, path: Path) -> str:
    """What a cycle is counted between: a sub-folder (its modules together), or a module that
    sits at a package's root beside the folders (sitl/simulator.py, bridge/links.py)."""
    parts = module.split(".")
    folder = module if path.name == "__init__.py" else ".".join(parts[:-1])
    return module if "." not in folder else folder


def _parent(unit: str) -> str:
    return unit.rpartition(".")[0] or unit


def folder_cycles(modules: list[tuple[str, Path]]) -> list[set[str]]:
    """The import cycles between folders: strongly connected components of the graph of
    :func:`_unit` (an import of a package counting for its folder), except those among the
    modules of one folder (two files importing each other lazily, in one package)."""
    units = {m: _unit(m, p) for m, p in modules}
    files = {m for m, p in modules if units[m] == m and p.name != "__init__.py"}
    edges: dict[str, set[str]] = {u: set() for u in units.values()}
    for m, p in modules:
        for _, name in imported_names(m, p):
            while name and name not in units:  # ``from a.b import name`` reaches a.b
                name = name.rpartition(".")[0]
            if name and units[name] != units[m]:
                edges[units[m]].add(units[name])
    # Tarjan's algorithm, iteratively
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    x = stack.pop()
                    on_stack.discard(x)
                    comp.add(x)
                    if x == v:
                        break
                if len(comp) > 1 and not (comp <= files and len({_parent(u) for u in comp}) == 1):
                    cycles.append(comp)
    return cycles


MODULES = _modules()


def test_the_walk_finds_every_layer():
    names = {m for m, _ in MODULES}
    assert {"crp_onboard.pipeline", "bridge.onboard", "sitl.server.server", "sitl.studies.demo",
            "sitl.gap.diagnose", "sitl.physics.integrator"} <= names  # fmt: skip


@pytest.mark.parametrize(("module", "path"), MODULES, ids=[m for m, _ in MODULES])
def test_imports_point_down_the_layers(module: str, path: Path):
    assert violations(module, path, KNOWN_UPWARD) == []


def test_every_known_upward_import_still_occurs():
    paths = dict(MODULES)
    for module, name in sorted(KNOWN_UPWARD):
        assert any(name in v for v in violations(module, paths[module])), (module, name)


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
        ("sitl.sensors.x", "from sitl.simulator import Simulator\n", 1),
        ("sitl.sensors.x", "from sitl.state import StateView\n", 0),
        ("sitl.control.x", "if TYPE_CHECKING:\n    from sitl.simulator import Simulator\n", 1),
        ("sitl.physics.x", "from sitl.vehicle import Vehicle\n", 1),
        ("sitl.simulator", "from sitl.sensors.imu import Imu\n", 0),
        ("sitl.x", "from sitl.server.server import SitlServer\n", 1),
        ("sitl.newfolder.x", "import math\n", 1),  # in no layer
    ],
)
def test_the_checker_sees_violations(module, source, expected, tmp_path):
    path = tmp_path / (module.split(".")[-1] + ".py")
    path.write_text(source)
    found = violations(module, path)
    assert len(found) == expected, found


def test_the_folders_import_graph_has_no_cycle_but_the_known_ones():
    found = sorted(sorted(c) for c in folder_cycles(MODULES))
    assert found == sorted(sorted(c) for c in KNOWN_FOLDER_CYCLES)


def test_the_cycle_check_finds_cycles_between_folders_only(tmp_path):
    files = {
        "p/__init__.py": "",
        "p/a/__init__.py": "",
        "p/a/x.py": "from p.b.y import f\n",
        "p/b/__init__.py": "",
        "p/b/y.py": "def f():\n    from p.a import x\n",  # lazy: still a cycle a <-> b
        "p/c/__init__.py": "",
        "p/c/z.py": "import p.top\n",
        "p/top.py": "from p.c import z\n",  # a root module and a folder: a cycle
        "p/m.py": "import p.n\n",
        "p/n.py": "def g():\n    import p.m\n",  # two files of one folder: not between folders
        "p/d/__init__.py": "",
        "p/d/w.py": "import p.a.x\n",  # one way only
    }
    mods = []
    for name, source in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(source)
        mods.append((name.removesuffix(".py").removesuffix("/__init__").replace("/", "."),
                     tmp_path / name))  # fmt: skip
    found = sorted(sorted(c) for c in folder_cycles(mods))
    assert found == [["p.a", "p.b"], ["p.c", "p.top"]]
