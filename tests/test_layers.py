"""The package's layers: imports point one way, down, and no module imports itself round.

Layers, lowest first: scenario, kernel, analysis, pipeline, storage, batch, bench, report, cli. A
module may import its own layer (no cycle) or one below it, never one above.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "gyrocli"
LAYERS = ("scenario", "kernel", "analysis", "pipeline", "storage", "batch", "bench", "report", "cli")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path) -> set[str]:
    """Every gyrocli module ``path`` imports, at module level or inside a function."""
    return imports_of(path.read_text(), module_name(path), path.name == "__init__.py")


def imports_of(source: str, name: str, is_package: bool = False) -> set[str]:
    package = name if is_package else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("gyrocli")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("gyrocli"):
                continue
            # "from pkg import mod" imports the module pkg.mod when there is one.
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if module_path(sub) else target)
    found.discard(name)
    return found


def module_path(name: str) -> Path | None:
    rel = Path(*name.split(".")[1:])
    for candidate in (
        PACKAGE / rel.with_suffix(".py"),
        PACKAGE / rel / "__init__.py",
        PACKAGE / rel.with_suffix(".pyx"),
    ):
        if candidate.is_file():
            return candidate
    return None


def layer(name: str) -> int | None:
    parts = name.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


def graph() -> dict[str, set[str]]:
    return {module_name(p): imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def test_every_module_lives_in_a_layer():
    loose = [m for m in graph() if layer(m) is None and m not in ("gyrocli", "gyrocli.__main__")]
    assert not loose, f"modules outside the layers {LAYERS}: {loose}"


def test_no_upward_import():
    upward = [
        f"{m} ({LAYERS[layer(m)]}) imports {t} ({LAYERS[layer(t)]})"
        for m, targets in graph().items()
        for t in targets
        if layer(m) is not None and layer(t) is not None and layer(t) > layer(m)
    ]
    assert not upward, "\n".join(upward)


def test_no_import_cycle():
    g = graph()
    # A package's __init__ re-exporting its modules is not a cycle back from them.
    edges = {
        m: {t for t in ts if t in g and not (t.count(".") < m.count(".") and m.startswith(t + "."))}
        for m, ts in g.items()
    }
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for t in sorted(edges[m]):
            if state.get(t) == 1:
                return stack[stack.index(t) :] + [t]
            if t not in state and (cycle := visit(t)):
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state and (cycle := visit(m)):
            raise AssertionError("import cycle: " + " -> ".join(cycle))


def test_the_walker_sees_a_planted_upward_import():
    """The check can fail: a kernel module importing the CLI, even inside a function, is caught."""
    source = "def f():\n    from ..cli.common import fail\n    from . import layout as L\n"
    found = imports_of(source, "gyrocli.kernel.planted")
    assert found == {"gyrocli.cli.common", "gyrocli.kernel.layout"}
    assert layer("gyrocli.cli.common") > layer("gyrocli.kernel.planted")
