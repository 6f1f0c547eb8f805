"""Imports go one way: protocol <- algos <- actors <- learner <- launch <- zenrl's API <- the CLI.

Every module of the package is read with ``ast`` (imports inside functions included), and a module
may import only from its own layer or one below it. A module's package alone decides its layer.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# zenrl.<package> -> its folder in the source tree
PACKAGES = {"protocol": "protocol", "algos": "algos", "actors": "actors", "learner": "learner", "launch": "launch",
            "": "zenrl", "cli": "cli"}
LAYERS = ("protocol", "algos", "actors", "learner", "launch", "api", "cli")


def layer_of(module: str) -> int:
    """The layer of a zenrl module name (zenrl.cli.commands, zenrl.api, zenrl.protocol.codec ...): its package's.
    A package's ``__main__`` (``python -m zenrl``) is what ``-m`` runs, never imported: the command line."""
    parts = module.split(".")
    if parts[-1] == "__main__":
        return LAYERS.index("cli")
    if len(parts) > 1 and parts[1] in PACKAGES and parts[1]:
        return LAYERS.index(parts[1])
    return LAYERS.index("api")  # zenrl itself, zenrl.api, zenrl.plots, zenrl.notebook


def modules() -> dict[str, Path]:
    found = {}
    for package, folder in PACKAGES.items():
        for path in sorted((ROOT / folder).glob("*.py")):
            name = "zenrl" + (f".{package}" if package else "")
            found[name if path.stem == "__init__" else f"{name}.{path.stem}"] = path
    return found


def zenrl_imports(module: str, path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import of a zenrl module in ``path``, relative ones resolved."""
    package = module if path.stem == "__init__" else module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # ``from zenrl import plots`` imports the module zenrl.plots
            found += [(node.lineno, f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules() else base)
                      for alias in node.names]
        elif isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", "")) == \
                "import_module" and node.args and isinstance(node.args[0], ast.Constant):
            found.append((node.lineno, node.args[0].value))
    return [(line, name) for line, name in found if name == "zenrl" or name.startswith("zenrl.")]


def test_the_walk_sees_every_package_and_resolves_relative_imports():
    found = modules()
    assert {"zenrl.protocol.codec", "zenrl.algos.base", "zenrl.actors.actor", "zenrl.learner.learner",
            "zenrl.launch.train", "zenrl.api", "zenrl.cli.commands"} <= set(found)
    relative = dict((name, line) for line, name in zenrl_imports("zenrl.algos.ppo", found["zenrl.algos.ppo"]))
    assert "zenrl.algos.base" in relative and "zenrl.algos.ppo_config" in relative


def test_an_upward_import_is_caught(tmp_path):
    """The check itself: learner importing the CLI, even lazily, is an upward import."""
    path = tmp_path / "learner_x.py"
    path.write_text("def f():\n    from zenrl.cli.commands import main\n    from ..cli import commands\n")
    imports = zenrl_imports("zenrl.learner.learner_x", path)
    assert [name for _, name in imports] == ["zenrl.cli.commands", "zenrl.cli.commands"]
    assert all(layer_of(name) > layer_of("zenrl.learner.learner_x") for _, name in imports)


@pytest.mark.parametrize("module", sorted(modules()))
def test_imports_go_one_way(module):
    path = modules()[module]
    upward = [f"{path.relative_to(ROOT)}:{line} imports {name} ({LAYERS[layer_of(name)]})"
              for line, name in zenrl_imports(module, path)
              if name != "zenrl" and layer_of(name) > layer_of(module)]
    assert not upward, f"{module} is in layer {LAYERS[layer_of(module)]}: " + "; ".join(upward)


def import_graph() -> dict[str, set[str]]:
    """Each zenrl module -> the zenrl modules it imports, at the top, inside functions or under TYPE_CHECKING."""
    found = modules()
    return {module: {name for _, name in zenrl_imports(module, path) if name in found and name != module}
            for module, path in found.items()}


def import_cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The sets of modules that import each other, directly or through others: the strongly connected
    components of ``graph`` of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[set[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for imported in sorted(graph.get(module, ())):
            if imported not in index:
                visit(imported)
                low[module] = min(low[module], low[imported])
            elif imported in stack:
                low[module] = min(low[module], index[imported])
        if low[module] == index[module]:
            component = set()
            while not component or module not in component:
                component.add(stack.pop())
            if len(component) > 1:
                cycles.append(component)

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return cycles


def test_the_cycle_check_sees_lazy_and_type_checking_imports(tmp_path):
    """The check itself: two modules that import each other only inside a function and under
    TYPE_CHECKING are a cycle."""
    first, second = tmp_path / "first.py", tmp_path / "second.py"
    first.write_text("def f():\n    from zenrl.algos.second import g\n")
    second.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .first import f\n")
    graph = {module: {name for _, name in zenrl_imports(module, path)}
             for module, path in (("zenrl.algos.first", first), ("zenrl.algos.second", second))}
    assert import_cycles(graph) == [{"zenrl.algos.first", "zenrl.algos.second"}]
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_zenrl_modules_import_each_other():
    cycles = import_cycles(import_graph())
    assert not cycles, "modules that import each other: " + "; ".join(" <-> ".join(sorted(c)) for c in cycles)
