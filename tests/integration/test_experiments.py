"""The experiments of thesis chapter 6 on a short sim-arm run: their physics, storage and figures."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from aiml.analysis.experiments import run_experiment
from aiml.store.runfile import RunFile
from tests.conftest import run_cli, run_cli_in_process

#: one xdist worker runs this module, so its module-scoped fixture is built once (`make test` runs -n 2)
pytestmark = pytest.mark.xdist_group("experiments")


@pytest.fixture
def run(sim_arm_run, tmp_path):
    path = tmp_path / "run.h5"
    shutil.copy(sim_arm_run, path)
    return path


def _pngs(figures):
    for path in figures.values():
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000, path


def test_attractor_every_start_ends_at_the_same_equilibrium(run, tmp_path):
    result = run_experiment("attractor", run, tmp_path / "figs")
    summary = result.summary
    assert summary["all_settled"]
    assert summary["max_end_spread"] < 1e-4  # 0.1 mm: the attractor property (3.5, 6.6)
    assert all(0.2 < t < 6.0 for row in summary["settle_time_s"] for t in row)  # it moved, then settled
    with RunFile.open(run) as store:
        arrays, attrs = store.read_experiment("attractor")
    ends, targets = arrays["ends"], arrays["targets"]
    assert ends.shape == (4, 6, 2) and targets.shape == (4, 2)
    for j in range(4):
        for k in range(6):
            x = arrays[f"target_{j + 1}/start_{k + 1}/x"]
            t = arrays[f"target_{j + 1}/start_{k + 1}/t"]
            assert np.all(np.diff(t) > 0) and t[0] == 0.0
            assert np.linalg.norm(x[-1] - ends[j, k]) < 2e-3  # the path ends where the equilibrium is
    assert attrs["summary"]["max_end_spread"] == summary["max_end_spread"]
    _pngs(result.figures)


def test_out_of_center_reaches_from_one_start_at_several_stages(run, tmp_path):
    result = run_experiment("out-of-center", run, tmp_path / "figs", at=[10, 30])
    summary = result.summary
    assert [s["n"] for s in summary["stages"]] == [10, 30] and summary["reaches"] == 16
    with RunFile.open(run) as store:
        arrays, _ = store.read_experiment("out-of-center")
    targets, reached = arrays["n000030/targets"], arrays["n000030/reached"]
    assert np.allclose(np.ptp(targets, axis=0), 0.2)  # the thesis's 20 cm square around (0.4, -0.2)
    assert np.allclose(targets.mean(axis=0), (0.4, -0.2))
    starts = [arrays[f"n000030/trajectory_{k}/x"][0] for k in range(1, 9)]
    assert np.ptp(np.stack(starts), axis=0).max() < 1e-9  # every reach starts at the same equilibrium
    for k in range(1, 9):
        x = arrays[f"n000030/trajectory_{k}/x"]
        assert np.linalg.norm(x[-1] - reached[k - 1]) < 2e-3
        assert np.max(np.linalg.norm(np.diff(x, axis=0), axis=1)) < 0.05  # a continuous motion, no jumps
    error = arrays["n000030/error"]
    assert np.allclose(error, np.linalg.norm(reached - targets, axis=1))
    _pngs(result.figures)


def _quartile_bound_over_u(run) -> float:
    """The lower quartile of the bound ``||beta s(u) + f||`` over random commands of the run's final state.

    As ``c`` of the sweep it makes part of U certain and the rest hopeless, whatever the run's
    calibrated ``beta``, so the branch and bound has both kinds of boxes to find (far from the data
    ``s = 1`` and the bound is the same everywhere, so the median can be that plateau).
    """
    import torch

    from aiml.running.session import reopen

    session = reopen(run, writable=False)
    try:
        limits = session.plugins.problem.limits
        u = np.random.default_rng(0).uniform(limits.low_array, limits.high_array, (4000, limits.dim))
        with torch.no_grad():
            s = session.plugins.forward.error_scale(torch.as_tensor(u))
        return float(np.quantile(session.learner.bound.norm(s).numpy(), 0.25))
    finally:
        session.close()


def test_reachable_forward_sweeps_u_and_stays_within_c_of_the_true_set(run, tmp_path):
    proc = run_cli(
        "experiment",
        "reachable-forward",
        str(run),
        "--points-per-dim",
        "9",
        "--c",
        f"{_quartile_bound_over_u(run):.9g}",
        "--out",
        str(tmp_path / "figs"),
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["grid_points"] == 9**6 and 0 < summary["certain_points"] < summary["grid_points"]
    assert summary["xcu_cells_farther_than_c_from_true_set"] == 0  # Prop. 5.32 when the bound holds
    # how much the branch and bound prunes depends on the run's length-scales against the grid's
    # spacing (on this coarse 9^6 grid of a 30-point run, little): measured by `make bench` on 25^6


def test_unknown_experiment_and_bad_stage_are_usage_errors(run):
    proc = run_cli_in_process("experiment", "nothing", str(run))
    assert proc.returncode == 2 and "out-of-center" in proc.stderr
    proc = run_cli_in_process("experiment", "out-of-center", str(run), "--at", "15")
    assert proc.returncode == 2 and "kept" in proc.stderr


def test_sim_arm_rows_store_the_equilibrium_extras(sim_arm_run):
    """sim-arm reports q, l_ce, a and the hand position with every outcome; the run file keeps them per row."""
    from aiml.store.runfile import RunFile

    with RunFile.open(sim_arm_run) as run:
        extras, samples = run.extras(), run.samples()
    assert {"q", "l_ce", "a", "hand"} <= set(extras)
    assert extras["l_ce"].shape == (30, 6) and np.all(np.isfinite(extras["l_ce"]))
    np.testing.assert_allclose(extras["hand"], samples["x"])  # outcome = "hand"


def test_hybrid_compares_reaching_and_disturbances_with_and_without_feedback(run, tmp_path, monkeypatch):
    """`aiml experiment hybrid` end to end: Lambda from the run's l_ce rows, then (a) grid, (b) pulses, (c) paths."""
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # small fits: two threads spin against each other on a busy machine
    proc = run_cli("experiment", "hybrid", str(run), "--max-targets", "4", "--out", str(tmp_path / "figs"), "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["kp"] == 0.1 and summary["kd"] == 0.05  # the thesis's gains (6.11)
    assert summary["lambda"]["lengths_extra"] == "l_ce" and summary["lambda"]["rows"] >= 20
    grid = summary["grid"]
    assert grid["targets"] == "grid137" and grid["count"] == 4
    with RunFile.open(run) as store:
        arrays, attrs = store.read_experiment("hybrid")
    assert attrs["summary"]["grid"]["error_open"] == grid["error_open"]
    # without feedback the hold is the plain open-loop equilibrium; the feedback moves it only by Lambda's error
    shift = np.linalg.norm(arrays["grid/reached_hybrid"] - arrays["grid/reached_open"], axis=1)
    assert np.all(shift < 0.02)
    np.testing.assert_allclose(
        arrays["grid/error_open"], np.linalg.norm(arrays["grid/reached_open"] - arrays["grid/targets"], axis=1)
    )
    for mode in ("open", "hybrid"):
        d = summary["disturbance"][mode]
        assert all(p > 0.005 for p in d["peak_deviation"])  # 10 N for 0.1 s moves the hand visibly
        assert all(b < 1e-6 for b in d["return_error"])  # and it comes back to the same equilibrium
        assert all(0.0 < r < 6.0 for r in d["recovery_time_s"])
        for k in range(1, 5):
            t = arrays[f"disturbance/{mode}_{k}/t"]
            assert t[0] == 0.0 and np.allclose(np.diff(t)[:-1], 0.005)  # sampled every 5 ms
        assert len(summary["out_of_center"][mode]["error"]) == 8
    _pngs({k: tmp_path / "figs" / f"hybrid_{k}.png" for k in ("grid", "disturbance", "trajectories", "velocity")})


def test_hybrid_needs_a_plant_that_simulates_feedback(tmp_path, fast_raw):
    from aiml.errors import UsageError
    from aiml.running.assemble import resolve
    from aiml.running.session import create, explore

    path = tmp_path / "planar.h5"
    session = create(resolve({**fast_raw, "run": {**fast_raw["run"], "budget": 6}}), path)
    try:
        explore(session)
    finally:
        session.close()
    with pytest.raises(UsageError, match="hold_with_feedback"):
        run_experiment("hybrid", path, tmp_path / "figs")
