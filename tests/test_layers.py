"""The package's layers: every import goes down (or sideways), and no modules import each other.

Read from the source with `ast`, lazy imports inside functions included, so a shortcut
taken inside a function body is caught too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "stp"

# Bottom to top; a module may import from its own layer or any layer below it.
LAYERS: list[tuple[str, ...]] = [
    ("stp.atomic", "stp.device", "stp.storage", "stp.threads"),
    ("stp.envs",),
    ("stp.tasks",),
    ("stp.data",),
    ("stp.models", "stp.objectives"),
    ("stp.runs",),
    ("stp.training", "stp.planning"),
    ("stp.evaluation",),
    ("stp", "stp.cli", "stp.__main__"),  # the package's face: stp.load_policy
]


def layer_of(module: str) -> int:
    """Index in LAYERS of the longest prefix naming `module` or a package holding it."""
    best, level = -1, -1
    for index, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and len(name) > best:
                best, level = len(name), index
    assert level >= 0, f"{module} is in no layer; add it to LAYERS"
    return level


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """The stp modules `path` imports, at any depth of its code."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
    return {name for name in found if name == "stp" or name.startswith("stp.")}


def package_imports() -> dict[str, set[str]]:
    return {module_name(p): imports_of(p) for p in sorted(PACKAGE.rglob("*.py"))}


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    return sorted(
        f"{module} (layer {layer_of(module)}) imports {target} (layer {layer_of(target)})"
        for module, targets in graph.items()
        for target in targets
        if layer_of(target) > layer_of(module)
    )


def import_cycles(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """Pairs of modules that reach each other through imports (a package's own
    `__init__` is not counted as reaching its submodules)."""
    modules = set(graph)

    def reach(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for target in graph.get(todo.pop(), set()) & modules:
                if target not in seen:
                    seen.add(target)
                    todo.append(target)
        return seen

    reachable = {m: reach(m) for m in modules}
    return sorted((a, b) for a in modules for b in reachable[a] if a < b and a in reachable[b])


def test_imports_only_go_down() -> None:
    assert upward_imports(package_imports()) == []


def test_no_two_modules_import_each_other() -> None:
    assert import_cycles(package_imports()) == []


def test_every_module_has_a_layer() -> None:
    for module in package_imports():
        layer_of(module)


def test_the_checks_catch_an_upward_import_and_a_cycle() -> None:
    assert upward_imports({"stp.envs.maze": {"stp.runs.config"}}) == [
        "stp.envs.maze (layer 1) imports stp.runs.config (layer 5)"
    ]
    graph = {"stp.data.a": {"stp.data.b"}, "stp.data.b": {"stp.data.a"}}
    assert import_cycles(graph) == [("stp.data.a", "stp.data.b")]
    with pytest.raises(AssertionError, match="in no layer"):
        layer_of("stp_other.module")


def test_inference_does_not_import_the_training_package():
    """Planning and evaluation read runs through stp.runs; they run without the trainer."""
    readers = {
        name: imports
        for name, imports in package_imports().items()
        if name.startswith(("stp.planning", "stp.evaluation", "stp.runs"))
    }
    assert readers
    offending = sorted(
        f"{name} imports {target}"
        for name, imports in readers.items()
        for target in imports
        if target == "stp.training" or target.startswith("stp.training.")
    )
    assert not offending, offending
