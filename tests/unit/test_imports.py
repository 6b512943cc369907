"""The tree's imports run one way: no module of quadctl, plant or bridge reaches itself
through imports, function-local ones included (the command line once did: its option
helpers lived in the module that imported the subcommands)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]
PACKAGES = ("quadctl", "plant", "bridge")


def modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            found[name] = path
    return found


def imports(path: Path, known: dict[str, Path]) -> set[str]:
    """The project's modules `path` imports, anywhere in it."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from package import module` imports the module; `from m import name`, m
            names = [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            while name and name not in known:
                name = name.rpartition(".")[0]
            if name:
                out.add(name)
    return out


def test_no_module_imports_itself_through_others():
    known = modules()
    graph = {name: imports(path, known) - {name} for name, path in known.items()}
    cycles = []
    state: dict[str, int] = {}  # 1 on the path, 2 done
    path: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append([*path[path.index(nxt) :], nxt])
            elif nxt not in state:
                visit(nxt)
        path.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert not cycles, "\n".join(" → ".join(c) for c in cycles)


def reach(start: str, graph: dict[str, set[str]]) -> set[str]:
    """Every module `start` imports, directly or through others."""
    seen, todo = set(), [start]
    while todo:
        for nxt in graph[todo.pop()] - seen:
            seen.add(nxt)
            todo.append(nxt)
    return seen


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports(path, known) - {name} for name, path in known.items()}


def under(name: str, *packages: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in packages)


# (who, what they must not reach, why): the arrows between packages run one way
RULES = [
    (("quadctl.control", "quadctl.model"),
     ("quadctl.flight", "bridge", "quadctl.cli", "quadctl.offline", "quadctl.campaign", "plant"),
     "the laws and the model are pure: nothing above them"),
    (("bridge",), ("quadctl.flight", "quadctl.control", "quadctl.cli", "plant"),
     "the wire knows no flight"),
    (("plant",), ("quadctl.control", "quadctl.flight"), "the plant process flies no law"),
    (("plant.daemon", "quadctl.flight.daemon"), ("quadctl.offline", "quadctl.campaign"),
     "a daemon does no offline work"),
]  # fmt: skip


@pytest.mark.parametrize(("sources", "forbidden", "why"), RULES, ids=[r[2] for r in RULES])
def test_imports_run_one_way_between_packages(sources, forbidden, why):
    g = graph()
    broken = {
        f"{name} → {target}"
        for name in g
        if under(name, *sources)
        for target in reach(name, g)
        if under(target, *forbidden)
    }
    assert not broken, f"{why}:\n" + "\n".join(sorted(broken))
