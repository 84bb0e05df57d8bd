"""Checks of the repository itself (not of the installed package): its lint configuration holds."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("paths", [pytest.param(["."], id="repository")])
def test_ruff_check_passes(paths):
    if not (REPO_ROOT / "pyproject.toml").is_file():
        pytest.skip(f"no pyproject.toml in {REPO_ROOT}: the tests run from an installed copy, not the repository")
    r = subprocess.run([sys.executable, "-m", "ruff", "check", *[str(REPO_ROOT / p) for p in paths]],
                       cwd=REPO_ROOT, capture_output=True, text=True)
    assert r.returncode == 0, f"ruff check failed:\n{r.stdout}{r.stderr}"
