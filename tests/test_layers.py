"""The package's layers: every import of every module (top level, inside functions, under TYPE_CHECKING) goes
to its own layer or a lower one (`avp_cli.LAYERS`), and no files import each other in a circle."""

from __future__ import annotations

import ast
from pathlib import Path

from helpers.imports import graph, imports, modules

import avp_cli

#: the modules directly in avp_cli/: the errors below every layer, the documented names' shims above them all
BOTTOM = {"avp_cli.errors"}
SHIMS = {"avp_cli", "avp_cli.trials", "avp_cli.runner", "avp_cli.zoo"}


def layer(module: str) -> float:
    """The rank of `module`'s layer: -1 for the errors, the index in `LAYERS`, +inf for the shims."""
    if module in BOTTOM:
        return -1
    if module in SHIMS:
        return float("inf")
    return avp_cli.LAYERS.index(module.split(".")[1])


def test_every_module_lies_in_a_declared_layer():
    flat = sorted(
        m for m in modules() if m.count(".") == 1 and m not in BOTTOM | SHIMS and m.split(".")[1] not in avp_cli.LAYERS
    )
    assert flat == []
    assert len(BOTTOM | SHIMS - {"avp_cli"}) <= 4  # at most four modules directly in avp_cli/


def test_imports_only_go_down():
    up = sorted(
        f"{a} -> {b}"
        for a, bs in graph().items()
        for b in bs
        if b != "avp_cli" and layer(b) > layer(a) and a not in SHIMS
    )
    up += sorted(f"{a} -> avp_cli" for a, bs in graph().items() if "avp_cli" in bs and a not in SHIMS)
    assert up == []


def test_no_import_circles():
    g = graph()
    state: dict[str, int] = {}
    circles = []

    def visit(m, path):
        state[m] = 1
        for n in sorted(g[m]):
            if state.get(n) == 1:
                circles.append(" -> ".join([*path[path.index(n) :], n]))
            elif n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m, [m])
    assert circles == []


def test_the_check_sees_an_import_that_runs_up(tmp_path):
    # the walk is not vacuous: a core module importing the runner inside a function is caught
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from avp_cli.run import runner\n")
    assert imports(bad, set(modules())) == {"avp_cli.run.runner"}
    assert layer("avp_cli.run.runner") > layer("avp_cli.core.arrays")


def test_no_test_imports_another_test_module():
    """Shared test code lives in tests/helpers (imported as helpers.*), never in a test module another imports."""
    tests = Path(__file__).parent
    found = []
    for path in sorted(tests.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else []
            found += [f"{path.relative_to(tests)}: {n}" for n in names if n.split(".")[0].startswith("test_")]
    assert found == []
