"""The planner is a one-way stack: each module imports only modules below it.

The imports are read from the source (``ast``), every one of them: at the top of a module,
inside functions (lazy imports) and under ``TYPE_CHECKING``. ``LAYERS`` is the stack as
``docs/architecture.md`` draws it, bottom first; a module missing from it, an import of a
module in the same or a higher layer, or any cycle fails.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

from tests import ROOT

PLANNER = ROOT / "planner"

#: bottom first; a module may import only modules in earlier layers
LAYERS: list[list[str]] = [
    ["errors", "units", "io", "pool"],
    ["budget"],
    ["io.files", "io.mesh", "polygon", "sheets", "winding"],
    ["convex"],
    ["part"],
    ["target", "workspace", "trees", "silhouette", "windows", "prisms"],
    ["scenes"],
    ["booleans", "subdivide"],
    ["csg"],
    ["faces"],
    ["occlusion"],
    ["window_regions", "cells"],
    ["plan"],
    ["region"],
    ["camera"],
    ["viewpoints", "render"],
    ["io.gltf"],
    ["coverage"],
    ["exchange"],
    [""],  # the package itself: planner/__init__.py re-exports the public API
]
RANK = {name: k for k, layer in enumerate(LAYERS) for name in layer}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PLANNER).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PLANNER.rglob("*.py"))}


def _planner_imports(path: Path, known: set[str]) -> set[str]:
    """The planner modules (names relative to ``planner``, "" for the package) that the
    file imports anywhere in its body."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "planner" or alias.name.startswith("planner."):
                    out.add(alias.name.removeprefix("planner").lstrip("."))
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module is not None:
            if node.module != "planner" and not node.module.startswith("planner."):
                continue
            base = node.module.removeprefix("planner").lstrip(".")
            for alias in node.names:
                sub = f"{base}.{alias.name}" if base else alias.name
                # ``from planner import windows`` imports a module; ``from planner import Part``
                # goes through the package itself
                out.add(sub if sub in known else base)
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            raise AssertionError(f"{path}: relative import; use the absolute planner.* name")
    return out


def _graph() -> nx.DiGraph:
    mods = _modules()
    g = nx.DiGraph()
    g.add_nodes_from(mods)
    for name, path in mods.items():
        for dep in _planner_imports(path, set(mods)):
            g.add_edge(name, dep)
    return g


def test_every_planner_module_has_a_layer() -> None:
    missing = sorted(set(_modules()) - set(RANK))
    assert not missing, f"place these modules in LAYERS (and docs/architecture.md): {missing}"


def test_planner_imports_have_no_cycle() -> None:
    g = _graph()
    cycles = list(nx.simple_cycles(g))
    assert not cycles, f"import cycles in planner/: {cycles}"


@pytest.mark.parametrize("module", sorted(_modules()))
def test_planner_module_imports_only_lower_layers(module: str) -> None:
    g = _graph()
    up = sorted(dep for dep in g.successors(module) if RANK.get(dep, len(LAYERS)) >= RANK[module])
    assert not up, f"planner.{module} (layer {RANK[module]}) imports modules at or above its layer: {up}"


def test_the_checker_sees_lazy_and_type_checking_imports(tmp_path: Path) -> None:
    """The import reader finds imports inside functions and under TYPE_CHECKING, and tells a
    module imported from the package from a name re-exported by it."""
    src = tmp_path / "m.py"
    src.write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from planner.region import Plan\n"
        "def f():\n    from planner.viewpoints import plan_viewpoints\n    import planner.render\n"
        "from planner import windows, Part\n"
    )
    got = _planner_imports(src, set(_modules()))
    assert got == {"region", "viewpoints", "render", "windows", ""}


def test_planner_imports_no_service_or_robot_code() -> None:
    """Pure geometry: nothing in planner/ imports the service, the robot adapter or HTTP."""
    banned = ("service", "robot_adapter", "fastapi", "httpx", "sqlalchemy", "uvicorn")
    bad = []
    for name, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            bad += [f"planner.{name}: {n}" for n in names if n.split(".")[0] in banned]
    assert not bad, bad
