"""Evaluation during learning (--eval-every): held out from the data, stored per n, survives resume."""

from __future__ import annotations

import json

import numpy as np
import torch

from aiml.running.assemble import resolve
from aiml.running.curve import EvaluateEvery, read_curve
from aiml.running.session import create, explore, reopen
from aiml.store.runfile import RunFile
from tests.conftest import run_cli, run_cli_in_process

COLUMNS = ("u", "x", "target", "settled", "in_data", "phase")


def _explore(raw, path, every=None):
    session = create(resolve(raw), path)
    try:
        callbacks = [EvaluateEvery(session, "grid137", every)] if every else []
        explore(session, callbacks)
    finally:
        session.close()


def test_evaluation_is_held_out_and_stored_every_k_points(tmp_path, fast_raw):
    fast_raw["run"]["budget"] = 12
    _explore(fast_raw, tmp_path / "plain.h5")
    _explore(fast_raw, tmp_path / "curve.h5", every=4)
    with RunFile.open(tmp_path / "plain.h5") as plain, RunFile.open(tmp_path / "curve.h5") as curve:
        a, b = plain.samples(), curve.samples()
        for column in COLUMNS:  # the evaluation's reaches never enter the data
            assert np.array_equal(a[column], b[column], equal_nan=True), column
        assert curve.evaluations() == ["grid137@12", "grid137@4", "grid137@8"]
        table = read_curve(curve, "grid137")
        stored = curve.read_evaluation("grid137@8")
    assert list(table["n"]) == [4, 8, 12]
    assert stored["targets"].shape == (137, 2) and stored["error"].shape == (137,)
    assert np.isclose(table["mean_error"][1], stored["error"].mean())
    assert np.all((table["bound_holds_fraction"] >= 0) & (table["bound_holds_fraction"] <= 1))


def test_the_curve_is_completed_on_resume_and_matches_an_uninterrupted_run(tmp_path, fast_raw):
    fast_raw["run"]["budget"] = 12
    _explore(fast_raw, tmp_path / "full.h5", every=4)
    fast_raw["run"]["budget"] = 6
    _explore(fast_raw, tmp_path / "half.h5", every=4)
    session = reopen(tmp_path / "half.h5", writable=True, budget=12)
    try:
        explore(session, [EvaluateEvery(session, "grid137", 4)])
    finally:
        session.close()
    with RunFile.open(tmp_path / "full.h5") as full, RunFile.open(tmp_path / "half.h5") as half:
        a, b = read_curve(full), read_curve(half)
    assert list(b["n"]) == [4, 8, 12]
    for key in a:
        assert np.array_equal(a[key], b[key]), key


def test_cli_eval_every_maps_to_the_config_and_prints_the_curve(tmp_path):
    out = tmp_path / "run.h5"
    proc = run_cli(
        "explore",
        "--plant",
        "planar-arm",
        "--budget",
        "10",
        "--eval-every",
        "5",
        "--targets",
        "grid137",
        "--set",
        "method.n_noisy=4",
        "--set",
        "method.integral_grid=12",
        "--set",
        "method.explore_grid=30",
        "--out",
        str(out),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    assert "n=5: grid137 mean error" in proc.stderr and "n=10: grid137 mean error" in proc.stderr
    with RunFile.open(out) as run:
        assert run.config["run"]["eval_every"] == 5
        assert list(read_curve(run)["n"]) == [5, 10]
    proc = run_cli("evaluate", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["during_run"] is False


def test_eval_every_with_unknown_targets_is_a_usage_error(tmp_path):
    proc = run_cli_in_process(
        "explore",
        "--plant",
        "planar-arm",
        "--budget",
        "4",
        "--eval-every",
        "2",
        "--targets",
        "nowhere",
        "--out",
        str(tmp_path / "x.h5"),
        "--quiet",
    )
    assert proc.returncode == 2
    assert "nowhere" in proc.stderr and "grid137" in proc.stderr
    assert not (tmp_path / "x.h5").exists()


def test_summarize_gives_mean_and_std_over_seeds(tmp_path, fast_raw):
    fast_raw["run"]["budget"] = 8
    paths = []
    for seed in (0, 1, 2):
        fast_raw["run"]["seed"] = seed
        paths.append(tmp_path / f"seed{seed}.h5")
        _explore(fast_raw, paths[-1], every=4)
    finals = []
    for path in paths:
        with RunFile.open(path) as store:
            finals.append(store.evaluation_summary("grid137@8")["mean_error"])
    proc = run_cli(
        "summarize",
        str(tmp_path / "seed*.h5"),
        "--json",
        "--out",
        str(tmp_path / "s.json"),
        "--plot",
        str(tmp_path / "s.png"),
        "--coverage",
        "0.02,0.003",
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["n_runs"] == 3 and data["curve"]["n"] == [4, 8]
    assert np.isclose(data["final"]["mean_error"]["mean"], np.mean(finals))
    assert np.isclose(data["final"]["mean_error"]["std"], np.std(finals))
    assert np.isclose(data["curve"]["mean_error"]["mean"][1], np.mean(finals))
    assert json.loads((tmp_path / "s.json").read_text()) == data
    wide, narrow = data["final"]["coverage_of_true_set_c=0.02"], data["final"]["coverage_of_true_set_c=0.003"]
    assert 0.0 <= narrow["mean"] <= wide["mean"] <= 1.0  # a smaller c gives a smaller X_c
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"


def test_summarize_refuses_runs_without_evaluations(tmp_path, fast_raw):
    fast_raw["run"]["budget"] = 4
    _explore(fast_raw, tmp_path / "bare.h5")
    proc = run_cli_in_process("summarize", str(tmp_path / "bare.h5"))
    assert proc.returncode == 2 and "aiml evaluate" in proc.stderr
    proc = run_cli_in_process("summarize", str(tmp_path / "none*.h5"))
    assert proc.returncode == 2 and "no run file matches" in proc.stderr


def test_a_control_average_is_what_the_run_reports_and_leaves_its_data_alone(tmp_path, fast_raw):
    """``inverse.average_use = "control"``: the run collects the unaveraged run's data row for row, and its
    evaluations reach with the parameter average (aiml.capabilities.HasControlInverse)."""
    fast_raw["inverse"] = {"average_share": 0.0}  # no average at all
    _explore(fast_raw, tmp_path / "plain.h5", every=12)
    fast_raw["inverse"] = {"average_steps": 40, "average_use": "control"}
    _explore(fast_raw, tmp_path / "control.h5", every=12)
    with RunFile.open(tmp_path / "plain.h5") as plain, RunFile.open(tmp_path / "control.h5") as control:
        a, b = plain.samples(), control.samples()
        for column in COLUMNS:
            assert np.array_equal(a[column], b[column], equal_nan=True), column
        unaveraged, averaged = plain.read_evaluation("grid137@12"), control.read_evaluation("grid137@12")
    assert not np.array_equal(unaveraged["error"], averaged["error"])
    session = reopen(tmp_path / "control.h5", writable=False)
    try:
        inverse = session.plugins.inverse
        x = torch.as_tensor(session.plugins.problem.bounding_box.grid(5))
        with torch.no_grad():
            assert torch.equal(inverse.control_inverse().predict(x), inverse.predict_averaged(x))
            assert not torch.equal(inverse.predict(x), inverse.predict_averaged(x))
    finally:
        session.close()
