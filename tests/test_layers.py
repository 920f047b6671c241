"""The package's layout holds: imports run only downhill through the floors below, and no modules import each
other in a circle. Read from the source (every import statement, inside functions and `TYPE_CHECKING` blocks
too), so nothing is imported here."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "python" / "morphik"

FLOORS = [
    ("morphik.errors", "morphik._files", "morphik._threads", "morphik._core", "morphik._defaults"),  # the ground
    ("morphik.robot",),     # one chain: poses, URDF/Pinocchio import, Chain, importers, symmetry
    ("morphik.robots",),    # many robots: the real catalogue, the zoo, dataset metrics
    ("morphik.learn",),     # networks, checkpoints, training, distillation, fine-tuning (torch)
    ("morphik.solve",),     # seed sources, polish, select, Solver
    ("morphik.bench",),     # the paper's tables and the other measurements
    ("morphik.viewer",),    # `morphik view`
    ("morphik.commands",),  # the subcommands
    ("morphik.cli",),       # the `morphik` command
    ("morphik", "morphik.zoo"),  # the public face (`morphik.zoo`: the zoo under its first name)
]
"""Lowest first. A module lives on the floor of the longest name here that it starts with, and may import
modules on its own floor or below."""


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return out


MODULES = _modules()
KNOWN = set(MODULES) | {"morphik._core"}


def floor(module: str) -> int:
    best, level = -1, None
    for i, names in enumerate(FLOORS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and len(name) > best:
                best, level = len(name), i
    assert level is not None, f"{module} is on no floor: add it to FLOORS"
    return level


def imports(module: str) -> set[str]:
    """The morphik modules that `module` imports (`from x import y` counts y where y is a module, else x)."""
    path, is_package = MODULES[module]
    package = module if is_package else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "morphik"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "morphik":
                continue
            subs = {f"{target}.{a.name}" for a in node.names} & KNOWN
            if subs:
                out |= subs
            if len(subs) < len(node.names):
                out.add(target)
    out.discard(module)
    return out


GRAPH = {m: imports(m) for m in MODULES}


def test_every_module_is_on_a_floor_and_imports_only_downhill():
    uphill = [f"{m} (floor {floor(m)}) imports {d} (floor {floor(d)})"
              for m, deps in sorted(GRAPH.items()) for d in sorted(deps) if floor(d) > floor(m)]
    assert not uphill, "imports that run back up:\n" + "\n".join(uphill)


def test_the_ground_imports_nothing_of_morphik_but_the_extension():
    ground = [m for m in MODULES if floor(m) == 0]
    assert all(GRAPH[m] <= {"morphik._core"} for m in ground), {m: GRAPH[m] for m in ground}


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_modules_import_each_other_in_a_circle():
    assert _circles(GRAPH) == []


@pytest.mark.parametrize("graph, expected", [
    ({"a": {"b"}, "b": {"a"}, "c": {"a"}}, [["a", "b"]]),
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
])
def test_the_circle_finder_finds_circles(graph, expected):
    assert _circles(graph) == expected


def test_an_uphill_import_is_seen():
    """The reader resolves relative imports: the solver's `from ..robot.chain import ...` is an edge to
    `morphik.robot.chain`, and an edge from robot to solve would count as uphill."""
    assert "morphik.robot.chain" in GRAPH["morphik.solve.solver"]
    assert floor("morphik.solve.solver") > floor("morphik.robot.chain")


def test_every_global_name_a_function_reads_is_defined():
    """A module-level name that a function reads exists in its module (an import lost in a move shows here,
    on paths no other test runs)."""
    import builtins
    import symtable

    known = set(dir(builtins)) | {"__file__", "__name__", "__doc__", "__spec__", "__path__", "__all__"}
    missing = []
    for module, (path, _) in sorted(MODULES.items()):
        top = symtable.symtable(path.read_text(), str(path), "exec")
        defined = {s.get_name() for s in top.get_symbols() if s.is_assigned() or s.is_imported()} | known
        todo = list(top.get_children())
        while todo:
            table = todo.pop()
            todo += table.get_children()
            missing += [f"{module}: {table.get_name()} reads {s.get_name()}" for s in table.get_symbols()
                        if s.is_global() and s.is_referenced() and s.get_name() not in defined]
    assert not missing, "\n".join(missing)
