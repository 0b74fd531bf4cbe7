"""The layer rule of ``docs/ARCHITECTURE.md``, read from the source with :mod:`ast`.

The data flows one way, stage by stage (thesis Algorithm 4): a stage imports only from itself and
the layers before it, never a later stage nor the CLI, and no module of ``src/lifelike`` is part of
an import cycle. Every import counts, at the top of a module and inside a function alike (a
function-level import still ties the two modules together); only the imports under
``if TYPE_CHECKING:`` are left out, since they never run.

:data:`LAYERS` is the stage order. It follows the data flow of ``ARCHITECTURE.md``; the helpers that
every stage uses (the rasteriser, the file formats, the cache) come first, where the stages need them.
"""

from __future__ import annotations

import ast
import tomllib
from fnmatch import fnmatch
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: The stages in order, each a tuple of units (a top-level module or a package of ``lifelike``).
#: A unit may import its own modules and the units of earlier layers only: neither a later layer nor a
#: sibling of its own layer (``hair`` and ``detail`` both follow the lighting; neither needs the other).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("lifelike", "errors"),  # ``lifelike`` itself for ``__version__``; the errors every stage raises
    ("types", "vectors"),  # the shared types and vector helpers
    ("render",),  # rasteriser, SH shading, textures: what every stage draws with
    ("io",),  # the file formats: the photo's loader and the mesh / scene readers and writers
    ("cache", "limits", "worker"),  # arrays kept on disk; the stage time and memory limits; the second thread
    ("face",),  # landmarks, regions, glasses, coarse and pixel-aligned mesh
    ("lighting",),  # Eq. (2.1)
    ("hair", "detail"),  # chapter 3 (detection and growth) and chapter 2 (wrinkles)
    ("rig",),  # chapter 4: expression transfer, strand deltas (Eq. 5.1)
    ("head",),  # the whole head around the face, with the rig's shapes
    ("video",),  # performance capture: rest shape, weights per frame, animation files
    ("pictures", "viewer"),  # pictures of the stage results; report.html and ``lifelike view``
    ("output_maps",),  # the maps and pictures OUTDIR holds, drawn from a ``Character``'s stage results
    ("outputs",),  # a ``Character`` -> OUTDIR
    ("pipeline",),  # orchestration: ``reconstruct`` runs the stages into a ``Character`` (``save`` writes it)
    ("jobs",),  # ``refine``, ``transfer``, ``animate``, each written through ``outputs``
    ("batch",),  # many photos through ``pipeline`` and ``outputs``
    ("terminal",),  # the CLI's progress displays
    ("cli",),  # the typer commands: nothing but ``python -m lifelike`` imports them
    ("__main__",),
)

#: Synthetic scenes with known ground truth (tests and benchmarks): no product module imports them.
TESTING = "testing"


def _modules() -> dict[str, Path]:
    """Every module of the package by dotted name (a package by its ``__init__``)."""
    modules = {}
    for path in sorted((SRC / "lifelike").rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
    return modules


MODULES = _modules()


def _type_checking_only(tree: ast.Module) -> set[int]:
    """``id`` of every node inside the body of an ``if TYPE_CHECKING:`` (its ``else`` runs)."""
    nodes = set()
    for node in ast.walk(tree):
        test = node.test if isinstance(node, ast.If) else None
        if (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
                isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"):
            nodes.update(id(inner) for statement in node.body for inner in ast.walk(statement))
    return nodes


def _lazy_getattr(tree: ast.Module) -> ast.FunctionDef | None:
    """A module's ``__getattr__`` (PEP 562), whose imports run only when a user asks for a name."""
    return next((node for node in tree.body if isinstance(node, ast.FunctionDef) and node.name == "__getattr__"),
                None)


def imports_in(source: str, module: str, *, package: bool, modules) -> list[tuple[str, int]]:
    """``(imported module, line)`` for every import of one of ``modules`` that ``module`` runs.

    ``package``: the source is the module's ``__init__.py`` (relative imports start from it). The
    imports of the package root's ``__getattr__`` are left out:
    :func:`test_the_package_root_lends_its_modules_only_its_own_names` checks that no module reaches them.
    """
    tree = ast.parse(source)
    skip = _type_checking_only(tree)
    lazy = _lazy_getattr(tree) if module == "lifelike" else None
    if lazy is not None:
        skip.update(id(node) for node in ast.walk(lazy))
    found = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package that holds ``module``
                parts = module.split(".") if package else module.split(".")[:-1]
                parts = parts[:len(parts) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            for alias in node.names:  # ``from lifelike.detail import maps`` imports a module
                name = f"{base}.{alias.name}"
                found.append((name if name in modules else base, node.lineno))
    return [(name, line) for name, line in found if name in modules and name != module]


GRAPH = {module: imports_in(path.read_text(encoding="utf-8"), module, package=path.name == "__init__.py",
                            modules=MODULES) for module, path in MODULES.items()}


def _unit(module: str) -> str:
    """The top-level module or package a module belongs to (``lifelike.io.gltf`` -> ``io``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _cycles(graph: dict[str, list[tuple[str, int]]]) -> list[list[str]]:
    """The import cycles of ``graph``: every strongly connected set of two or more modules (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for target, _ in graph[module]:
            if target not in index:
                visit(target)
                low[module] = min(low[module], low[target])
            elif target in stack:
                low[module] = min(low[module], index[target])
        if low[module] == index[module]:
            component = []
            while not component or component[-1] != module:
                component.append(stack.pop())
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in graph:
        if module not in index:
            visit(module)
    return cycles


def _lazy_names() -> set[str]:
    """The names ``lifelike/__init__.py`` imports on first use in its ``__getattr__`` (the pipeline)."""
    lazy = _lazy_getattr(ast.parse(MODULES["lifelike"].read_text(encoding="utf-8")))
    return {element.value for node in ast.walk(lazy) if isinstance(node, ast.Compare)
            for element in ast.walk(node) if isinstance(element, ast.Constant) and isinstance(element.value, str)}


LAYER_OF = {unit: rank for rank, units in enumerate(LAYERS) for unit in units}
UNITS = sorted({_unit(module) for module in MODULES})


def test_the_reader_finds_every_import_that_runs():
    """Top-level, relative, function-level and conditional imports count; TYPE_CHECKING ones do not."""
    source = """
from __future__ import annotations
import typing
from typing import TYPE_CHECKING
import lifelike.io.gltf
from lifelike.types import Mesh
from . import sh
from .sh import shade
from .. import vectors
if TYPE_CHECKING:
    from lifelike.pipeline import Character
if typing.TYPE_CHECKING:
    from lifelike.cli import app
else:
    from lifelike.io import obj
def f():
    from lifelike.face.landmarks import detect_landmarks
    try:
        import lifelike.detail
    except ImportError:
        pass
"""
    modules = {"lifelike", "lifelike.io", "lifelike.io.gltf", "lifelike.io.obj", "lifelike.types",
               "lifelike.render", "lifelike.render.raster", "lifelike.render.sh", "lifelike.vectors",
               "lifelike.pipeline", "lifelike.cli", "lifelike.face", "lifelike.face.landmarks", "lifelike.detail"}
    found = imports_in(source, "lifelike.render.raster", package=False, modules=modules)
    assert sorted(found) == [("lifelike.detail", 19), ("lifelike.face.landmarks", 17), ("lifelike.io.gltf", 5),
                             ("lifelike.io.obj", 15), ("lifelike.render.sh", 7), ("lifelike.render.sh", 8),
                             ("lifelike.types", 6), ("lifelike.vectors", 9)]
    # In a package's __init__, one dot is the package itself.
    assert imports_in("from . import sh\n", "lifelike.render", package=True, modules=modules) == [
        ("lifelike.render.sh", 1)]
    # The root's lazy __getattr__ is left out, and only the root's.
    lazy = "def __getattr__(name):\n    from lifelike import pipeline\n"
    assert imports_in(lazy, "lifelike", package=True, modules=modules) == []
    assert imports_in(lazy, "lifelike.io", package=True, modules=modules) == [("lifelike.pipeline", 2)]


def test_the_cycle_finder_finds_each_cycle_and_nothing_else():
    graph = {"lifelike.a": [("lifelike.b", 1)], "lifelike.b": [("lifelike.c", 3)], "lifelike.c": [("lifelike.a", 9)],
             "lifelike.d": [("lifelike.a", 1), ("lifelike.e", 2)], "lifelike.e": [("lifelike.d", 5)],
             "lifelike.f": [("lifelike.d", 1)]}
    assert sorted(_cycles(graph)) == [["lifelike.a", "lifelike.b", "lifelike.c"], ["lifelike.d", "lifelike.e"]]


def test_every_module_belongs_to_a_layer():
    unplaced = sorted(unit for unit in UNITS if unit not in LAYER_OF and unit != TESTING)
    assert not unplaced, f"place {unplaced} in LAYERS (tests/test_layers.py) where the data flow puts them"


@pytest.mark.parametrize("unit", UNITS)
def test_no_import_cycle_runs_through(unit):
    through = [cycle for cycle in _cycles(GRAPH) if any(_unit(module) == unit for module in cycle)]
    assert not through, "import cycles: " + "; ".join(" <-> ".join(cycle) for cycle in through)


@pytest.mark.parametrize("unit", [unit for unit in UNITS if unit != TESTING])
def test_no_stage_imports_a_later_stage_or_a_sibling(unit):
    wrong = [f"{module} -> {target} (line {line})"
             for module, imports in GRAPH.items() if _unit(module) == unit
             for target, line in imports
             if _unit(target) != unit and (_unit(target) == TESTING or LAYER_OF.get(_unit(target), -1)
                                           >= LAYER_OF[unit])]
    assert not wrong, f"{unit} (layer {LAYER_OF[unit]}) imports later or sibling stages: {wrong}"


def test_no_product_module_imports_testing():
    wrong = [f"{module} -> {target} (line {line})" for module, imports in GRAPH.items() if _unit(module) != TESTING
             for target, line in imports if _unit(target) == TESTING]
    assert not wrong


def test_nothing_imports_the_cli():
    wrong = [f"{module} -> {target} (line {line})" for module, imports in GRAPH.items()
             if _unit(module) not in ("cli", "__main__") for target, line in imports if _unit(target) == "cli"]
    assert not wrong


def test_the_package_root_lends_its_modules_only_its_own_names():
    """``lifelike`` is the first layer for ``__version__``; its lazy names (the pipeline) are for users.

    Its ``__getattr__`` imports :mod:`lifelike.pipeline` on first use of ``lifelike.reconstruct``: a
    module of the package that took one of those names would import the pipeline through the root.
    """
    lazy = _lazy_names()
    assert {"reconstruct", "Character"} <= lazy
    wrong = []
    for module, path in MODULES.items():
        if module == "lifelike":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module == "lifelike" and not node.level:
                wrong += [f"{module}: {alias.name} (line {node.lineno})" for alias in node.names
                          if alias.name in lazy]
    assert not wrong


def test_testing_ships_in_the_wheel():
    """Package discovery (pyproject's ``packages.find``) takes ``lifelike.testing``: tests of a wheel use it."""
    pyproject = tomllib.loads((SRC.parent / "pyproject.toml").read_text(encoding="utf-8"))
    find = pyproject["tool"]["setuptools"]["packages"]["find"]
    assert [SRC.parent / where for where in find["where"]] == [SRC]
    assert (SRC / "lifelike" / TESTING / "__init__.py").is_file()  # a regular package, as discovery needs
    assert not any(fnmatch("lifelike.testing", pattern) for pattern in find.get("exclude", []))
    assert any(fnmatch("lifelike.testing", pattern) for pattern in find.get("include", ["*"]))
