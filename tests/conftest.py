"""Shared fixtures: small, fast settings of the method for tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

FAST = {"method": {"n_noisy": 5, "integral_grid": 15, "explore_grid": 40, "epochs": 20}}


@pytest.fixture
def fast_raw():
    """A raw config for a short planar-arm run."""
    import copy

    return copy.deepcopy({**FAST, "plant": {"name": "planar-arm"}, "run": {"budget": 12, "seed": 3}})


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run the aiml CLI in a subprocess (the way a user does)."""
    env = {**os.environ, "COLUMNS": "200"}
    env.pop("AIML_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "aiml.cli.main", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)
