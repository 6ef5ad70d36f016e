"""The package layout: subpackages import one way (no cycle), and the 0.1.0 import paths still
lead to the moved modules.

The import graph is read from the source with :mod:`ast` (no import is executed), so the test
sees imports inside functions too: a function-level import that would close a cycle counts as
one.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import eha_design
from eha_design._moved import CALLABLE, MOVED, MOVED_NAMES

PKG = Path(eha_design.__file__).resolve().parent

#: Modules outside the layering: the package facade (lazy re-exports of everything) and the
#: alias table of the 0.1.0 paths. Nothing inside the package may import them.
FACADE = {"eha_design", "eha_design._moved", "eha_design.__main__"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST, module: str, is_package: bool, module_level_only: bool):
    """Absolute names imported by one module (``from x import y`` yields ``x`` and ``x.y``)."""
    base = module.split(".") if is_package else module.split(".")[:-1]

    def walk(node, top):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                continue  # annotations only: never executed
            inner = isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if inner and module_level_only:
                continue
            if isinstance(child, ast.Import):
                for alias in child.names:
                    yield child.lineno, alias.name
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    parent = base[: len(base) - child.level + 1]
                    src = ".".join(parent + ([child.module] if child.module else []))
                else:
                    src = child.module or ""
                yield child.lineno, src
                for alias in child.names:
                    yield child.lineno, f"{src}.{alias.name}"
            yield from walk(child, top and not inner)

    yield from walk(tree, True)


def _unit(name: str) -> str:
    """The layer a module belongs to: its subpackage (or top-level module) below eha_design."""
    parts = name.split(".")
    return ".".join(parts[:2])


def _graph(module_level_only: bool):
    """{importing module: {(line, imported eha_design module)}} for every module of the package."""
    modules = {_module_name(p): p for p in PKG.rglob("*.py")}
    known = set(modules) | set(MOVED)
    edges = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        found = set()
        for line, target in _imports(tree, name, path.name == "__init__.py", module_level_only):
            if target in known:
                found.add((line, target))
        edges[name] = found
    return edges


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of a directed graph as a list of nodes, or None (iterative DFS, colours)."""
    colour = dict.fromkeys(graph, 0)
    for start in graph:
        if colour[start]:
            continue
        stack = [(start, iter(sorted(graph[start])))]
        path = [start]
        colour[start] = 1
        while stack:
            node, children = stack[-1]
            for child in children:
                if colour.get(child, 0) == 1:
                    return path[path.index(child):] + [child]
                if colour.get(child, 0) == 0 and child in graph:
                    colour[child] = 1
                    path.append(child)
                    stack.append((child, iter(sorted(graph[child]))))
                    break
            else:
                colour[node] = 2
                path.pop()
                stack.pop()
    return None


def test_cycle_finder_finds_a_known_cycle():
    # The finder itself must be able to fail: a hand-made graph with one cycle a -> b -> c -> a.
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


@pytest.mark.parametrize("module_level_only", [True, False])
def test_subpackages_import_one_way(module_level_only):
    edges = _graph(module_level_only)
    units: dict[str, set[str]] = {}
    where: dict[tuple[str, str], str] = {}
    for src, targets in edges.items():
        if src in FACADE:
            continue
        for line, tgt in targets:
            a, b = _unit(src), _unit(MOVED.get(tgt, tgt))
            if a != b and b not in ("eha_design.errors", "eha_design._version"):
                units.setdefault(a, set()).add(b)
                where.setdefault((a, b), f"{src}:{line} imports {tgt}")
        units.setdefault(_unit(src), set())
    cycle = _find_cycle(units)
    assert cycle is None, "import cycle between subpackages: " + " -> ".join(cycle) + "\n" + (
        "\n".join(where[(a, b)] for a, b in zip(cycle, cycle[1:], strict=False)))


def test_no_module_imports_the_facade_or_an_old_path():
    # The package's own modules use the new paths; the old ones are for users, for one release.
    offenders = [f"{src}:{line} imports {tgt}"
                 for src, targets in _graph(False).items() if src not in FACADE
                 for line, tgt in targets if tgt in MOVED or tgt in FACADE]
    assert offenders == []


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_import_path_is_the_moved_module(old):
    module, new = importlib.import_module(old), importlib.import_module(MOVED[old])
    if old not in MOVED_NAMES and old not in CALLABLE:
        assert module is new
        return
    # A forwarding module: every name of the new module, and the names that moved elsewhere.
    assert module is not new
    for name in [n for n in dir(new) if not n.startswith("__")]:
        assert getattr(module, name) is getattr(new, name)
    for name, source in MOVED_NAMES.get(old, {}).items():
        assert getattr(module, name) is getattr(importlib.import_module(source), name)


def test_package_api_is_lazy_and_survives_the_old_module_path():
    import subprocess
    import sys

    # `import eha_design` loads no heavy dependency; the everyday names load on first use.
    code = ("import sys, eha_design; heavy = [m for m in ('casadi', 'sympy', 'control', "
            "'matplotlib') if m in sys.modules]; print(heavy); "
            "from eha_design import load_model, Design, simulate, check_design, tuning, optimise; "
            "print(simulate.__module__, tuning.__name__, optimise.__name__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["[]", "eha_design.sim.run eha_design.tuning "
                                                  "eha_design.optimise"]
    # The old module path eha_design.simulate binds a module on the package; it is callable
    # as the function, so `from eha_design import simulate` works whichever was imported first.
    import eha_design.simulate as old
    from eha_design import simulate
    from eha_design.sim.run import simulate as function

    assert callable(simulate) and old.simulate is function and old.prepare is not None
    assert eha_design.__getattr__("simulate") is function


def test_the_global_state_check_can_fail():
    # conftest.global_state_unchanged compares these snapshots; a leaked filter shows.
    import warnings

    import conftest

    before = conftest._global_state()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert conftest._global_state() != before
    assert conftest._global_state() == before


#: Modules whose __all__ is left to their owner's rewrite in progress (the closed-loop graph's
#: named inputs and outputs).
ALL_PENDING = {"eha_design.sim.graph"}


def test_every_module_declares_its_public_names():
    missing, wrong = [], []
    for path in sorted(PKG.rglob("*.py")):
        name = _module_name(path)
        if name in ALL_PENDING or name == "eha_design.__main__":
            continue
        module = importlib.import_module(name)
        if "__all__" not in vars(module):
            missing.append(name)
            continue
        wrong += [f"{name}.{n}" for n in module.__all__ if not hasattr(module, n)]
    assert missing == [] and wrong == []


#: Names that moved into the SymPy-free modules and stay importable where they were:
#: new module -> (old module, names).
SYMPY_FREE = {
    "eha_design.model.numeric": ("eha_design.model.plant", (
        "DYNAMIC_KEYS", "STATE_NAMES", "STATE_UNITS", "OperatingPoint", "equilibrium",
        "parameter_vector")),
    "eha_design.controller.numeric": ("eha_design.controller.laws", (
        "LAW_KINDS", "controller_coefficients", "gain_vector", "model_coefficients")),
}
CASCADE_NAMES = ("HORIZON", "MAX_HORIZON", "KALMAN_LABELS", "KALMAN_UNITS", "KALMAN_IDX", "NK",
                 "MEASUREMENTS", "PREDICTED", "data_layout", "data_size")


def test_moved_numeric_names_are_the_same_objects_at_their_old_place():
    from eha_design.controller import cascade_law, laws
    from eha_design.controller import numeric as cn

    for new, (old, names) in SYMPY_FREE.items():
        a, b = importlib.import_module(new), importlib.import_module(old)
        assert all(getattr(a, n) is getattr(b, n) for n in names), (new, old)
    assert all(getattr(cn, n) is getattr(cascade_law, n) for n in CASCADE_NAMES)
    # the SymPy-free gain order is the order of the laws' symbols
    assert cn.LAW_GAIN_NAMES == {k: tuple(s.name for s in v) for k, v in laws.GAINS.items()}


def test_numeric_modules_import_no_sympy():
    # a fresh interpreter: what importing the simulator's numeric side loads
    import subprocess
    import sys

    code = ("import sys, eha_design.model.numeric, eha_design.controller.numeric, "
            "eha_design.sim.run, eha_design.tuning.defaults; print('sympy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False"]
