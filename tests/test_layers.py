"""The package's import graph: stages only look down, with no cycle (the import-linter contract in
pyproject.toml), and no import hidden inside a function body."""

import ast
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "skyjax")


@pytest.mark.skipif(not os.path.exists(os.path.join(ROOT, "pyproject.toml")), reason="not a source checkout")
def test_layers_contract_holds():
    lint = os.path.join(os.path.dirname(sys.executable), "lint-imports")
    if not os.path.exists(lint):
        pytest.fail("lint-imports is not installed (it comes with the 'test' extra: pip install '.[test]')")
    run = subprocess.run([lint, "--config", os.path.join(ROOT, "pyproject.toml")], cwd=ROOT, capture_output=True,
                         text=True, env=dict(os.environ, PYTHONPATH=ROOT))
    assert run.returncode == 0, run.stdout + run.stderr


def test_no_import_inside_a_function_body():
    # (The contract is exhaustive: a module in no layer fails it.)
    for name in sorted(os.listdir(PACKAGE)):
        if not name.endswith(".py"):
            continue
        with open(os.path.join(PACKAGE, name)) as f:
            tree = ast.parse(f.read())
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                inner = [n for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom))]
                assert not inner, f"skyjax/{name}:{inner[0].lineno}: import inside the function {node.name}"
