"""The export model, the JSON conversion and the layout of :mod:`lifelike.io` (one module per
format, no import cycle, no reader borrowing another's private helpers)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import lifelike.io
from lifelike.io.formats import _READERS, MESH_SUFFIXES
from lifelike.io.jsondata import jsonable
from lifelike.io.scene import CharacterExport, MorphTargets

IO = Path(lifelike.io.__file__).parent


@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.float64])
def test_result_json_rounds_every_float_and_drops_nan(dtype):
    value = {"a": dtype(1.23456789), 2: [dtype(np.nan), (dtype(np.inf), 0.5)], "arr": np.array([[0.1234567]], dtype)}
    out = jsonable(value, digits=6, strict=False)
    assert set(out) == {"a", "2", "arr"}  # keys become strings
    assert out["a"] == round(float(dtype(1.23456789)), 6) and isinstance(out["a"], float)
    assert out["2"] == [None, [None, 0.5]]  # tuples become lists, non-finite numbers None
    assert out["arr"] == [[round(float(dtype(0.1234567)), 6)]]


@pytest.mark.parametrize("dtype", [np.int8, np.uint16, np.int32, np.int64])
def test_integers_and_booleans_become_python_values(dtype):
    out = jsonable({"n": dtype(7), "b": np.bool_(True), "s": np.str_("x")})
    assert out == {"n": 7, "b": True, "s": "x"}
    assert type(out["n"]) is int and type(out["b"]) is bool


def test_strict_refuses_what_json_cannot_hold_and_lenient_passes_it():
    marker = object()
    with pytest.raises(ValueError, match="JSON data"):
        jsonable({"x": marker})
    assert jsonable({"x": marker}, strict=False)["x"] is marker
    assert jsonable(np.float64(np.nan)) is None  # a numpy NaN too: JSON has no NaN
    assert jsonable(1.0 / 3.0) == 1.0 / 3.0  # no digits: kept exactly


@pytest.mark.parametrize("k, n", [(0, 5), (1, 5), (4, 17)])
def test_morph_targets_keep_names_and_order(k, n):
    rng = np.random.default_rng(k)
    mapping = {f"shape_{i}": rng.normal(size=(n, 3)) for i in reversed(range(k))}
    targets = MorphTargets.of(mapping, n)
    assert targets.names == tuple(mapping) and targets.deltas.shape == (k, n, 3)
    export = CharacterExport(None, rig=targets, strand_deltas=rng.normal(size=(k, 2, 3)))
    assert list(export.targets()) == list(mapping) == list(export.strand_targets())
    for name, delta in export.targets().items():
        assert np.array_equal(delta, mapping[name])
    assert CharacterExport(None).targets() == {} and CharacterExport(None).strand_targets() == {}


def test_every_mesh_suffix_has_one_reader():
    assert MESH_SUFFIXES == (".obj", ".ply", ".glb", ".gltf", ".usd", ".usda", ".usdc", ".usdz")
    assert all(callable(_READERS[s]) for s in MESH_SUFFIXES)


def _io_imports() -> dict[str, set[str]]:
    """``{module: {lifelike.io modules it imports when it runs}}``; also checks that no module
    imports a private name from another format's module."""
    graph = {}
    for path in IO.rglob("*.py"):
        parts = path.relative_to(IO.parent.parent).with_suffix("").parts
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        graph[module] = set()
        tree = ast.parse(path.read_text())
        typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                       and getattr(block.test, "id", None) == "TYPE_CHECKING" for n in ast.walk(block)}
        for node in ast.walk(tree):
            if id(node) in typing_only:  # annotations only: not imported when the code runs
                continue
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("lifelike.io"):
                graph[module].add(node.module)
                shared = node.module == "lifelike.io._validate" or node.module.startswith(module + ".")
                private = [a.name for a in node.names if a.name.startswith("_")]
                assert shared or not private, f"{module} imports {private} from {node.module}"
    return graph


def test_io_has_no_import_cycle():
    graph = _io_imports()
    assert "lifelike.io.meshfile" not in graph
    state: dict[str, int] = {}

    def visit(module, trail):
        if state.get(module) == 1:
            pytest.fail(f"import cycle: {' -> '.join(trail + [module])}")
        if state.get(module) == 2:
            return
        state[module] = 1
        # a package's __init__ may import its own submodules; a submodule importing the package
        # back (or another format) would be the cycle
        for target in graph.get(module, ()):
            if not target.startswith(module + "."):
                visit(target, trail + [module])
        state[module] = 2

    for module in graph:
        visit(module, [])
