"""The package's shape (`docs/architecture.md`): no module over 500 lines, no command-line
function over 60 lines and no other function over 80, read from the source with `ast`."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "rocket_jax"
MAX_MODULE_LINES = 500
MAX_CLI_FUNCTION_LINES = 60
MAX_FUNCTION_LINES = 80
MODULES = sorted(PACKAGE.rglob("*.py"))


def _too_long_functions(path: Path, limit: int) -> list[str]:
    tree = ast.parse(path.read_text())
    return [
        f"{node.name} ({node.end_lineno - node.lineno + 1} lines)"
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.end_lineno - node.lineno + 1 > limit
    ]


def test_the_package_is_found():
    assert len(MODULES) > 50 and (PACKAGE / "__init__.py") in MODULES


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_and_function_sizes(path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_MODULE_LINES, f"{path.name}: {lines} lines"
    limit = MAX_CLI_FUNCTION_LINES if path.parent.name == "cli" else MAX_FUNCTION_LINES
    assert _too_long_functions(path, limit) == []


def test_the_size_check_sees_a_long_function(tmp_path):
    body = "\n".join(f"    x{k} = {k}" for k in range(MAX_FUNCTION_LINES))
    source = tmp_path / "long.py"
    source.write_text(f"def f():\n{body}\n\n\ndef g():\n    return 1\n")
    assert _too_long_functions(source, MAX_FUNCTION_LINES) == [
        f"f ({MAX_FUNCTION_LINES + 1} lines)"
    ]
