"""bench/missing_targets.py: which commands reach the targets outside X~_c (searched on the run's plant)."""

from __future__ import annotations

import numpy as np

from aiml.running.assemble import resolve
from aiml.running.curve import EvaluateEvery
from aiml.running.session import create, explore
from aiml.store.runfile import RunFile
from tests.conftest import load_bench_script


def _module():
    return load_bench_script("missing_targets")


def test_faces_marks_the_inputs_at_a_limit():
    low, high = np.zeros(4), np.array([1.0, 1.0, 2.0, 2.0])
    assert _module().faces(np.array([0.01, 0.5, 1.99, 1.0]), low, high) == "0.1."


def test_every_target_outside_xc_gets_a_command_at_least_as_good_as_pi(tmp_path, fast_raw):
    path = tmp_path / "run.h5"
    session = create(resolve(fast_raw), path)
    try:
        explore(session, [EvaluateEvery(session, "grid137", 12)])
    finally:
        session.close()
    with RunFile.open(path) as run:
        record = run.read_evaluation("grid137@12")
    result = _module().missing_targets(path, 12, "grid137", maxfev=40)
    outside = np.asarray(record["estimate"]) >= 0.02
    assert result["outside"] == int(outside.sum()) > 0 and len(result["rows"]) == result["outside"]
    error = np.array([row["error_mm"] for row in result["rows"]])
    reached = np.array([row["reached_mm"] for row in result["rows"]])
    np.testing.assert_allclose(error, np.round(1e3 * np.asarray(record["error"])[outside], 1))
    assert np.all(reached <= error + 0.1)  # the search starts at the evaluated command, whose miss is the error
    assert np.median(reached) < 0.5 * np.median(error)  # and planar-arm's targets are reachable
    assert all(len(row["length_scales_from_data"]) == 2 for row in result["rows"])
