"""bench/error_decomposition.py: a stored evaluation split into plant error, model miss and model error."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from aiml.store.runfile import RunFile
from tests.conftest import FAST_SETS, run_cli_in_process

ROOT = Path(__file__).parents[2]


def split_c(path: Path) -> float:
    """The run's certainty c, at which the script splits the targets."""
    with RunFile.open(path) as run:
        return float(run.config["method"]["c"])


def test_the_split_adds_up_to_the_stored_evaluation(tmp_path):
    path = tmp_path / "run.h5"
    explore = ["explore", "--plant", "planar-arm", "--budget", "20", "--eval-every", "20", "--targets", "grid137"]
    proc = run_cli_in_process(*explore, *FAST_SETS, "--seed", "2", "--out", str(path), "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "split.json"
    script = [sys.executable, str(ROOT / "bench" / "error_decomposition.py"), str(path), "--at", "20"]
    options = ["--optimise", "30", "--distances", "40", "--json", str(out)]
    subprocess.run([*script, *options], check=True, capture_output=True, cwd=ROOT)
    split = json.loads(out.read_text())
    with RunFile.open(path) as run:
        stored = run.read_evaluation("grid137@20")
    error = np.linalg.norm(stored["reached"] - stored["targets"], axis=1)
    inside, outside = split["inside_xc"], split["outside_xc"]
    assert inside["count"] + outside["count"] == len(error) == 137
    total_mm = inside["count"] * inside["plant_error"]["mean_mm"] + outside["count"] * outside["plant_error"]["mean_mm"]
    assert abs(total_mm / 137 - 1000 * error.mean()) < 0.01  # the plant error is the stored evaluation's
    for part in (inside, outside):
        if part["count"]:  # ||f(u) - x|| <= ||phi(u) - x|| + ||f(u) - phi(u)||, so also on average
            assert (
                part["plant_error"]["mean_mm"] <= part["model_miss"]["mean_mm"] + part["model_error"]["mean_mm"] + 1e-3
            )
    listed = split["outside_xc_targets"]  # one row per outside target, with its stored error
    assert len(listed) == outside["count"]
    outside_errors = np.sort(1000 * error[stored["estimate"] >= split_c(path)])
    assert np.allclose(np.sort([row["error_mm"] for row in listed]), outside_errors, atol=0.01)
    assert all(row["distance_to_xc_mm"] is None or row["distance_to_xc_mm"] >= 0 for row in listed)
    optimum = split.get("per_target_optimum_inside_xc")
    if inside["count"]:
        assert optimum["steps"] == 30 and optimum["with_bound"]["model_miss"]["mean_mm"] >= 0
    refused = subprocess.run([*script[:-1], "21"], capture_output=True, text=True, cwd=ROOT)
    assert refused.returncode != 0 and "no evaluation grid137@21; it has grid137@20" in refused.stderr
