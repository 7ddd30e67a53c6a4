"""The import graph under src/vmfcontact: no cycle, and the simulator imports nothing above it.

Every module is parsed with ``ast`` (nothing is imported); its edges are the vmfcontact modules it imports
anywhere (module level, inside functions, under ``TYPE_CHECKING``), relative imports resolved against its
package. ``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "vmfcontact"

# what vmfcontact.sim may import: the low modules (file formats, geometry, grasps, ops, I/O); each of them
# imports only modules of this set itself (checked below), so nothing above the simulator comes in sideways
LOW = {
    "vmfcontact",  # the package root: its version
    "vmfcontact.cloud_io",
    "vmfcontact.data.scene",  # the scene file format
    "vmfcontact.distributions",
    "vmfcontact.distributions.natpn",
    "vmfcontact.distributions.posterior",
    "vmfcontact.distributions.vmf",
    "vmfcontact.geometry",
    "vmfcontact.geometry.collision",
    "vmfcontact.geometry.descriptors",
    "vmfcontact.geometry.frames",
    "vmfcontact.geometry.normals",
    "vmfcontact.geometry.support",
    "vmfcontact.grasp",
    "vmfcontact.gripper",
    "vmfcontact.io",
    "vmfcontact.ops",
    "vmfcontact.ops._checks",
    "vmfcontact.ops.grouping",
    "vmfcontact.ops.interpolate",
    "vmfcontact.ops.sampling",
}


def _modules() -> dict[str, tuple[Path, bool]]:
    """Module name -> (file, is a package ``__init__``)."""
    mods = {}
    for path in sorted((SRC / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return mods


MODULES = _modules()


def _owner(name: str) -> str:
    """The longest prefix of a dotted name that is a module of the package."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name


def _imports(module: str) -> set[str]:
    """The vmfcontact modules ``module`` imports (at any depth of its code)."""
    path, is_pkg = MODULES[module]
    package = module if is_pkg else module.rpartition(".")[0]
    deps = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            deps |= {_owner(a.name) for a in node.names if a.name.split(".")[0] == PACKAGE}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                full = ".".join(base + ([node.module] if node.module else []))
            else:
                full = node.module or ""
            if full.split(".")[0] != PACKAGE:
                continue
            for a in node.names:
                sub = f"{full}.{a.name}"
                deps.add(sub if sub in MODULES else _owner(full))
    deps.discard(module)
    deps.discard("")
    return deps


GRAPH = {m: _imports(m) for m in MODULES}


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle ``[a, b, ..., a]`` of the directed graph, or None (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for root in sorted(graph):
        if state.get(root):
            continue
        path, stack = [root], [iter(sorted(graph[root]))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph.get(nxt, ()))))
    return None


def test_the_graph_covers_the_package():
    assert {"vmfcontact.sim.clearing", "vmfcontact.predict", "vmfcontact.grasp"} <= set(GRAPH)


def test_the_parser_sees_function_level_and_relative_imports():
    assert "vmfcontact.viz" in GRAPH["vmfcontact.predict"]  # imported inside main()
    assert "vmfcontact.grasp" in GRAPH["vmfcontact.sim.gripper"]  # from ..grasp import ...


def test_the_cycle_finder_finds_a_cycle():
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]


def test_no_import_cycle():
    cycle = _find_cycle(GRAPH)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_low_modules_exist():
    assert LOW - set(MODULES) == set()


def test_the_low_modules_import_only_low_modules():
    above = {m: sorted(GRAPH[m] - LOW) for m in sorted(LOW & set(MODULES)) if GRAPH[m] - LOW}
    assert above == {}


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("vmfcontact.sim")))
def test_sim_imports_nothing_above_it(module):
    above = sorted(d for d in GRAPH[module] if not d.startswith("vmfcontact.sim") and d not in LOW)
    assert above == []


def test_the_simulator_does_not_import_the_predictor():
    assert "vmfcontact.predict" not in GRAPH["vmfcontact.sim.clearing"]


def _reachable(module: str) -> set[str]:
    """Every module ``module`` imports, directly or through others."""
    seen, todo = set(), [module]
    while todo:
        for d in GRAPH[todo.pop()] - seen:
            seen.add(d)
            todo.append(d)
    return seen


def test_predict_does_not_load_checkpoints_through_training():
    training = {"vmfcontact.evaluate", "vmfcontact.train", "vmfcontact.lit", "vmfcontact.lit.module"}
    assert _reachable("vmfcontact.predict") & training == set()


def test_spotr_borrows_nothing_from_pointnext():
    assert "vmfcontact.nn.encoders.pointnext" not in GRAPH["vmfcontact.nn.encoders.spotr"]
