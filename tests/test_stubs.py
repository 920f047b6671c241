"""`_core.pyi` against the built extension: the same names (functions, classes, their methods and properties,
private ones included) and, for every callable, the same parameter names in the same order, overloads
included. pybind11 writes each signature on the first line of its docstring; the stub is parsed with `ast`.
A binding added, removed or re-signed without its stub fails here."""
import ast
import inspect
import re
from pathlib import Path

import pytest

from morphik import _core

STUB = Path(_core.__file__).with_name("_core.pyi")
if not STUB.exists():  # an installed wheel carries the stub beside the module; a checkout has it in python/
    STUB = Path(__file__).resolve().parents[1] / "python" / "morphik" / "_core.pyi"


def _stub_tree() -> dict:
    """{name: [param-name tuples]} for module functions, {Class: {member: [...] or 'property'}}."""
    tree = ast.parse(STUB.read_text())
    out: dict = {}

    def params(fn: ast.FunctionDef) -> tuple:
        a = fn.args
        names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
        return tuple(n for n in names if n != "self")

    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            out.setdefault(node.name, []).append(params(node))
        elif isinstance(node, ast.ClassDef) and not any(getattr(b, "id", "") == "TypedDict" for b in node.bases):
            members: dict = {}
            for m in node.body:
                if isinstance(m, ast.FunctionDef):
                    if any(getattr(d, "id", "") == "property" for d in m.decorator_list):
                        members[m.name] = "property"
                    else:
                        members.setdefault(m.name, []).append(params(m))
            out[node.name] = members
    return out


_SIG = re.compile(r"^(?:\d+\. )?(\w+)\((.*)\) ->", re.M)


def _split_top(text: str) -> list[str]:
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    if cur.strip():
        parts.append(cur)
    return parts


def _built_params(obj) -> list[tuple]:
    """Parameter names of every overload pybind11 documents for `obj`."""
    sigs = []
    for m in _SIG.finditer(obj.__doc__ or ""):
        names = []
        for part in _split_top(m.group(2)):
            name = part.split(":")[0].split("=")[0].strip().lstrip("*")
            if name and name != "self":
                names.append(name)
        sigs.append(tuple(names))
    return sigs


def _public(obj) -> list[str]:
    return sorted(n for n in vars(obj) if n == "__init__" or not (n.startswith("__") and n.endswith("__"))
                  and n != "_pybind11_conduit_v1_")


def test_stub_names_the_module_as_built():
    stub = _stub_tree()
    built = _public(_core)
    assert sorted(stub) == built


@pytest.mark.parametrize("name", _public(_core))
def test_stub_signatures_match_the_built_module(name):
    stub = _stub_tree()[name]
    obj = getattr(_core, name)
    if inspect.isclass(obj):
        members = _public(obj)
        assert sorted(stub) == members, name
        for m in members:
            attr = inspect.getattr_static(obj, m)
            if isinstance(attr, property):
                assert stub[m] == "property", f"{name}.{m} is a property"
            else:
                assert stub[m] != "property", f"{name}.{m} is not a property"
                built = _built_params(getattr(obj, m))
                assert sorted(set(built)) == sorted(set(stub[m])), f"{name}.{m}"
    else:
        assert sorted(set(_built_params(obj))) == sorted(set(stub)), name
