"""Checks of the repository itself (not of the installed package): its lint configuration holds."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

# skyjax/ is being rewritten on main; until that lands it keeps 4 ruff findings (F821 for a string
# annotation in _cli.py, E741 in _colour.py, E501 in _fit.py and _sky.py). The whole-repository check
# is a strict xfail meanwhile: it starts failing as soon as skyjax/ is clean, the signal to drop the
# mark. tests/ and experiments/ are clean now and must stay so.
SKYJAX_NOT_YET_CLEAN = pytest.mark.xfail(strict=True, reason="skyjax/ keeps ruff findings until the library rewrite is merged")


@pytest.mark.parametrize("paths", [pytest.param(["."], marks=SKYJAX_NOT_YET_CLEAN, id="repository"),
                                   pytest.param(["tests", "experiments"], id="tests-experiments")])
def test_ruff_check_passes(paths):
    if not (REPO_ROOT / "pyproject.toml").is_file():
        pytest.skip(f"no pyproject.toml in {REPO_ROOT}: the tests run from an installed copy, not the repository")
    r = subprocess.run([sys.executable, "-m", "ruff", "check", *[str(REPO_ROOT / p) for p in paths]],
                       cwd=REPO_ROOT, capture_output=True, text=True)
    assert r.returncode == 0, f"ruff check failed:\n{r.stdout}{r.stderr}"
