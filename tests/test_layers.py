"""The layer order of convoy/ (README, "Architecture"), enforced on every import in the tree.

A module imports only from its own layer or below; sub-packages never import each other in a
circle, nor do modules; and an import inside a function is only ever one of the heavy third-party
libraries that a light command (``convoy shore``, ``--help``) must not pay for.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "convoy"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("types", "settings", "vocab", "summary", "files", "process", "progress"),
    ("wire",),
    ("transport", "membership"),
    ("perception", "control", "sim"),
    ("agent", "config"),
    ("data", "train", "eval", "bench"),
    ("shore",),
    ("cli",),
)
"""Bottom first. The unit is the first name under ``convoy.`` (a sub-package or a top-level module)."""

LAZY = {
    "cv2": "OpenCV takes ~0.2 s to import; the shore and --help never need it",
    "torch": "seconds to import and ~300 MB; only detectors and training need it",
    "onnx": "only exporting a model needs it",
    "onnxruntime": "only the ONNX backend needs it",
    "zenoh": "only a networked node needs it; configs, the codec and the simulation do not",
    "rich": "only the dashboards and progress bars need it",
    "matplotlib": "only plots need it",
    "ray": "seconds to import and a cluster to start; only convoy sweep needs it",
    "cryptography": "only making a fleet's keys and a secured node's start check certificates",
    "foxglove": "a native extension (~25 ms to import); only the viewable channels (recording, live view) need it",
    "filterpy": "its package imports scipy.stats, ~1.5 s of every agent's start; a Kalman tracker imports it when built",
    "scipy": "~0.3 s more; only the filter's matrix exponential needs it",
}
"""The only libraries that may be imported inside a function, each for its reason."""

LAYER_OF = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def module_name(path: Path, root: Path = PACKAGE) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def imports(path: Path, root: Path = PACKAGE) -> list[tuple[str, int, bool]]:
    """``(imported module, line, inside a function)`` for every import statement of a file."""
    tree = ast.parse(path.read_text(), str(path))
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    top = {id(n) for n in tree.body}
    for node in tree.body:  # `if TYPE_CHECKING:` and `try:` blocks at module level count as module level
        if isinstance(node, (ast.If, ast.Try)):
            top |= {id(n) for n in ast.walk(node)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                names = [".".join([*base, node.module] if node.module else base)]
            else:
                names = [node.module or ""]
        else:
            continue
        out += [(n, node.lineno, id(node) not in top) for n in names]
    return out


def graph() -> dict[str, list[tuple[str, int, bool]]]:
    modules = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
    out = {}
    for name, path in modules.items():
        edges = []
        for target, line, nested in imports(path):
            if target == "convoy" or target.startswith("convoy."):
                while target not in modules and "." in target:  # `from convoy.x import name`
                    target = target.rpartition(".")[0]
            edges.append((target, line, nested))
        out[name] = edges
    return out


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One cycle of a directed graph as a list of nodes (first = last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state and (found := visit(node)):
            return found
    return None


GRAPH = graph()


def own(edges):
    return [(t, line, nested) for t, line, nested in edges if t == "convoy" or t.startswith("convoy.")]


def test_every_unit_has_a_layer() -> None:
    units = {unit(m) for m in GRAPH} - {""}
    assert units <= set(LAYER_OF), (
        f"not in LAYERS (add them to the README's picture too): {sorted(units - set(LAYER_OF))}"
    )


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_go_down_the_layers(module: str) -> None:
    if unit(module) == "":
        return
    mine = LAYER_OF[unit(module)]
    upward = [
        f"{module} (layer {mine}: {unit(module)}) imports {target} (layer {LAYER_OF[unit(target)]}: {unit(target)}) "
        f"at line {line}"
        for target, line, _ in own(GRAPH[module])
        if unit(target) in LAYER_OF and LAYER_OF[unit(target)] > mine
    ]
    assert not upward, "; ".join(upward)


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_functions_import_only_heavy_libraries(module: str) -> None:
    nested = [
        f"{module} imports {target} inside a function at line {line}"
        for target, line, inside in GRAPH[module]
        if inside and target.split(".")[0] not in LAZY
    ]
    assert not nested, "; ".join(nested) + f" (only {', '.join(sorted(LAZY))} may be imported lazily)"


def test_no_module_cycle() -> None:
    edges = {m: {t for t, _, _ in own(e) if t in GRAPH and t != m} for m, e in GRAPH.items()}
    cycle = find_cycle(edges)
    assert cycle is None, "import cycle: " + " → ".join(cycle)


def test_no_package_cycle() -> None:
    edges: dict[str, set[str]] = {}
    for m, e in GRAPH.items():
        for t, _, _ in own(e):
            if unit(t) and unit(m) and unit(t) != unit(m):
                edges.setdefault(unit(m), set()).add(unit(t))
    cycle = find_cycle(edges)
    assert cycle is None, "sub-packages import each other in a circle: " + " → ".join(cycle)


def test_the_checker_sees_an_upward_import(tmp_path: Path) -> None:
    """The rules themselves can fail: an upward, nested import in a module is found and named."""
    fake = tmp_path / "convoy" / "wire" / "bad.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("def f():\n    from convoy.agent.core import AgentCore\n    return AgentCore\n")
    assert imports(fake, tmp_path / "convoy") == [("convoy.agent.core", 2, True)]
    assert LAYER_OF[unit("convoy.agent.core")] > LAYER_OF[unit("convoy.wire.bad")]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
