"""The layers of the layout (issue 12): who may import whom, and no import cycles.

agent/ and sim/ import nothing of services/, experiments/ or clients/; services/ imports nothing of
experiments/ and, of clients/, only the wire format (its benchmarks, which play a deployment's
users, also the clients); clients/ imports only the wire format of enact, except its examples
(clients/examples/), which are the SDK's users: they import the SDK and nothing else of enact, and
the raw-Zenoh one imports nothing of enact at all.
Imports are read from the source (every `import` and `from ... import`, also inside functions).
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agent", "sim", "services", "clients", "experiments")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """The enact modules `path` imports (absolute names; relative imports resolved)."""
    tree = ast.parse(path.read_text())
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            # `from a import b`: module a.b if there is one, else a (resolved in `graph`)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return {name for name in found if name.split(".")[0] in PACKAGES}


def graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}
    edges: dict[str, set[str]] = defaultdict(set)
    for name, path in modules.items():
        for target in imports_of(path):
            while target and target not in modules:  # `from a.b import c`: c may be a name, not a module
                target = target.rpartition(".")[0]
            if target and target != name:
                edges[name].add(target)
    return {name: edges[name] for name in modules}


def test_lower_layers_never_import_higher_ones():
    bad = []
    for module, targets in graph().items():
        top = module.split(".")[0]
        for target in targets:
            other = target.split(".")[0]
            if top in ("agent", "sim") and other in ("services", "experiments", "clients"):
                bad.append((module, target))
            # the benchmarks play the users of a deployed stack, so they may drive it with the clients
            client_ok = target == "clients.wire" or module.startswith("services.bench")
            if top == "services" and (other == "experiments" or (other == "clients" and not client_ok)):
                bad.append((module, target))
            if top == "clients" and other != "clients":
                bad.append((module, target))
            sdk = ("clients", "clients.wire") + (("clients.robot", "clients.rest") if module.startswith("clients.examples.") else ())
            if top == "clients" and other == "clients" and target not in sdk:
                bad.append((module, target))
    assert bad == []


def test_the_raw_zenoh_example_imports_nothing_of_enact():
    assert graph()["clients.examples.raw_zenoh_robot"] == set()


def test_there_are_no_import_cycles():
    edges = graph()
    cycles, state = [], {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = "open"
        for target in sorted(edges.get(node, ())):
            if target.startswith(node + ".") or node.startswith(target + "."):
                continue  # a package and its own modules
            if state.get(target) == "open":
                cycles.append(stack[stack.index(target):] + [target] if target in stack else [node, target])
            elif target not in state:
                visit(target, stack + [target])
        state[node] = "done"

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    assert cycles == []


def test_no_module_says_a_part_has_not_landed():
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text().lower()
            assert "not landed" not in text and "notlanded" not in text, path
