"""``mlp-cocontraction`` (thesis 5.6.1) and sim-arm's stiffness: the plain inverse at p = 0, p stored with every
sample and restored on resume, every explorer in the (x, p) space, and stiffness rising with co-contraction."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from aiml.protocols import HasTaskParameters, MeasuresStiffness, PluginContext, Problem
from aiml.running.assemble import resolve
from aiml.running.session import create, explore, reopen
from aiml.store.runfile import RunFile
from aiml.types import Box
from aiml_std.inverse.cocontraction import MLPCocontraction
from aiml_std.inverse.mlp import MLPInverse
from aiml_std.plants.sim_arm.params import derive
from aiml_std.plants.sim_arm.plant import SimArm
from aiml_std.plants.sim_arm.simulate import simulate
from aiml_std.plants.sim_arm.statics import joint_stiffness

U0 = (0.22, 0.05, 0.12, 0.05, 0.15, 0.12)
PROBLEM = Problem(limits=Box.unit(6), bounding_box=Box((-0.2, -0.75), (0.75, 0.35)), u0=U0)
FAST = {"method": {"n_noisy": 5, "integral_grid": 12, "explore_grid": 30, "epochs": 10, "parameter_levels": 3}}


def _ctx(seed: int = 0) -> PluginContext:
    return PluginContext(rng=np.random.default_rng(seed), torch_seed=seed, problem=PROBLEM)


def test_at_p_zero_it_is_an_mlp_with_the_same_weights_plus_zero():
    """pi~(x, 0) = pi(x) + 0: with the p column of the first layer 0, the outputs equal mlp's bit for bit."""
    coco = MLPCocontraction(MLPCocontraction.Config(), _ctx())
    plain = MLPInverse(MLPInverse.Config(), _ctx())
    assert isinstance(coco, HasTaskParameters) and coco.parameter_box == Box((0.0,), (0.2,))
    state = plain.state_dict()
    first = state["net.0.weight"]
    state = {**state, "net.0.weight": np.concatenate([first, np.zeros((first.shape[0], 1))], axis=1)}
    coco.load_state_dict(state)
    # the p column is 0, but the input scaling maps the box to [-1, 1]: give mlp the same x scaling
    x = torch.as_tensor(PROBLEM.bounding_box.grid(15))
    rows = torch.cat([x, torch.zeros(len(x), 1, dtype=torch.float64)], dim=1)
    with torch.no_grad():
        expected = plain.predict(x)
        assert torch.equal(coco.predict(rows), expected)
        assert torch.equal(coco.predict(x), expected)  # plain x rows mean p = 0
        assert torch.equal(coco.ground_command(rows[:, 2:]), torch.zeros(len(x), 6, dtype=torch.float64))


def test_commands_stay_above_the_ground_level_and_inside_the_limits():
    coco = MLPCocontraction(MLPCocontraction.Config(p_max=0.3), _ctx(1))
    rng = np.random.default_rng(0)
    x = PROBLEM.bounding_box.sample(rng, 200)
    p = rng.uniform(0, 0.3, (200, 1))
    with torch.no_grad():
        u = coco.predict(torch.as_tensor(np.concatenate([x, p], axis=1))).numpy()
    assert np.all(u >= p - 1e-12) and np.all(u < 1)


def test_the_parameter_average_takes_the_task_parameter_too():
    """``average_steps`` on mlp-cocontraction: the average sees the ``(x, p)`` rows like the trained network,
    and with ``average_use = "control"`` the control view keeps the task parameter (HasTaskParameters)."""
    config = MLPCocontraction.Config(average_steps=5, average_use="control", lr=3e-2)
    coco = MLPCocontraction(config, _ctx(2))
    rows = torch.as_tensor(np.concatenate([PROBLEM.bounding_box.grid(6), np.full((36, 1), 0.1)], axis=1))

    def loss(u: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        return ((u - 0.4) ** 2).sum()

    for _ in range(3):
        coco.train(loss, rows, 2)
    view = coco.control_inverse()
    assert isinstance(view, HasTaskParameters) and view.parameter_box == coco.parameter_box
    with torch.no_grad():
        averaged, trained = view.predict(rows), coco.predict(rows)
    assert not torch.equal(averaged, trained)
    assert torch.all(averaged >= 0.1 - 1e-12)  # still above the ground level p


def _raw(explorer: str | None = None) -> dict:
    raw = copy.deepcopy(
        {**FAST, "plant": {"name": "planar-arm"}, "inverse": {"name": "mlp-cocontraction"}, "run": {"seed": 4}}
    )
    if explorer is not None:
        raw["explorer"] = {"name": explorer}
    return raw


def _run(raw: dict, path, budget: int) -> None:
    session = create(resolve({**raw, "run": {**raw["run"], "budget": budget}}), path)
    try:
        explore(session)
    finally:
        session.close()


def test_the_run_file_holds_p_and_resume_restores_it_bit_for_bit(tmp_path):
    _run(_raw(), tmp_path / "full.h5", 14)
    _run(_raw(), tmp_path / "half.h5", 7)
    session = reopen(tmp_path / "half.h5", writable=True, budget=14)
    try:
        assert session.learner.n_rows == 7 and len(session.learner.data_p) == len(session.learner.data_x)
        explore(session)
    finally:
        session.close()
    with RunFile.open(tmp_path / "full.h5") as full, RunFile.open(tmp_path / "half.h5") as half:
        a, b = full.samples(), half.samples()
        assert a["parameters"].shape == (14, 1)
        assert np.all((a["parameters"] >= 0) & (a["parameters"] <= 0.2))
        assert len(np.unique(a["parameters"])) > 1  # exploration is joint over (x, p)
        for column in ("u", "x", "target", "parameters"):
            assert np.array_equal(a[column], b[column], equal_nan=True), column
    with RunFile.open(tmp_path / "full.h5") as run:  # p is what the inverse got: u >= p in every input
        rows = run.samples()
        explored = rows["phase"] == 2
        assert np.all(rows["u"][explored] >= rows["parameters"][explored] - 1e-12)


def test_a_plain_run_writes_no_parameters(tmp_path):
    raw = _raw()
    del raw["inverse"]
    _run(raw, tmp_path / "plain.h5", 4)
    with RunFile.open(tmp_path / "plain.h5") as run:
        assert run.parameters() is None and "parameters" not in run.samples()


@pytest.mark.parametrize(
    "explorer",
    [
        "fill-distance",
        "fill-distance-xc",
        "fill-distance-true",
        "random-box",
        "random-xc",
        "random-true",
        "expansion",
        "gp-classifier",
    ],
)
def test_every_explorer_explores_the_x_p_space(tmp_path, explorer):
    """The explorers see (x, p) rows (grid, data, targets, box) and need no special case."""
    _run(_raw(explorer), tmp_path / "run.h5", 9)
    with RunFile.open(tmp_path / "run.h5") as run:
        rows = run.samples()
        assert rows["parameters"].shape == (9, 1) and np.all(np.isfinite(rows["parameters"]))
        assert np.all((rows["parameters"] >= 0) & (rows["parameters"] <= 0.2))


def test_sim_arm_stiffness_rises_with_co_contraction_at_a_nearly_fixed_posture():
    """Adding the same ground level p to every stimulation keeps the hand within 3 cm and raises trace K.

    Asserted: for p = 0, 0.1, 0.2 added to a mid-range command, (1) the hand moves < 3 cm from p = 0's,
    (2) trace K (measured by torque perturbation) rises strictly with p, by > 10 % from 0 to 0.2, and
    (3) the measured K equals the Schur-complement stiffness of the static torque balance (rtol 1e-3).
    """
    plant = SimArm(SimArm.Config(workers=1), PluginContext(rng=np.random.default_rng(0)))
    assert isinstance(plant, MeasuresStiffness)
    base = np.array([0.3, 0.3, 0.2, 0.2, 0.2, 0.2])
    traces, hands = [], []
    for p in (0.0, 0.1, 0.2):
        u = base + p
        K = plant.stiffness(u)
        res = simulate(u, plant.rest, plant.params, plant.settings)
        np.testing.assert_allclose(K, joint_stiffness(derive(plant.params), res.y, u), rtol=1e-3, atol=1e-3)
        traces.append(float(np.trace(K)))
        hands.append(plant.apply_batch(u[None])[0].x)
    assert np.max(np.linalg.norm(np.asarray(hands) - hands[0], axis=1)) < 0.03
    assert traces[0] < traces[1] < traces[2] and traces[2] > 1.1 * traces[0], traces


def test_evaluate_at_a_cocontraction_level_records_p(tmp_path):
    from aiml.errors import UsageError
    from aiml.running.curve import evaluate_and_store

    _run(_raw(), tmp_path / "run.h5", 8)
    targets = np.array([[0.3, 0.3], [0.2, 0.5]])
    session = reopen(tmp_path / "run.h5", writable=True)
    try:
        summary = evaluate_and_store(session, "two", targets, during_run=False, cocontraction=0.1)
        assert summary["parameters"] == [0.1]
        default = evaluate_and_store(session, "two", targets, during_run=False)
        assert default["parameters"] == [0.0]
        with pytest.raises(UsageError, match="outside"):
            evaluate_and_store(session, "two", targets, during_run=False, cocontraction=0.5)
        groups = set(session.store.h5["evaluations"])
        assert {"two-p0.1@8", "two@8"} <= groups
        stored = session.store.h5["evaluations"]["two-p0.1@8"]
        assert np.all(stored["u"][:] >= 0.1 - 1e-12) and np.allclose(stored["parameters"][:], 0.1)
    finally:
        session.close()
    raw = _raw()
    del raw["inverse"]
    _run(raw, tmp_path / "plain.h5", 4)
    session = reopen(tmp_path / "plain.h5", writable=True)
    try:
        with pytest.raises(UsageError, match="no task parameter"):
            evaluate_and_store(session, "two", targets, during_run=False, cocontraction=0.1)
    finally:
        session.close()


def test_cocontraction_experiment_on_sim_arm_stores_stiffness_against_p(tmp_path):
    from aiml.analysis.experiments import run_experiment

    raw = _raw()
    raw["plant"] = {"name": "sim-arm", "workers": 1}
    _run(raw, tmp_path / "arm.h5", 8)
    result = run_experiment("cocontraction", tmp_path / "arm.h5", tmp_path / "fig", levels=[0.0, 0.2], max_targets=2)
    assert result.figures["stiffness-vs-p"].is_file()
    with RunFile.open(tmp_path / "arm.h5") as run:
        group = run.h5["experiments"]["cocontraction"]
        assert group["stiffness"].shape == (2, 2, 2, 2) and group["levels"][:].tolist() == [0.0, 0.2]
        assert np.all(group["u"][:, 1] >= 0.2 - 1e-12)  # pi(x, p) + p: every muscle above the ground level
    assert len(result.summary["trace_slope_per_p"]) == 2


def test_cocontraction_experiment_needs_a_plant_that_measures_stiffness(tmp_path):
    from aiml.analysis.experiments import run_experiment
    from aiml.errors import UsageError

    _run(_raw(), tmp_path / "run.h5", 4)
    with pytest.raises(UsageError, match="measures stiffness"):
        run_experiment("cocontraction", tmp_path / "run.h5", tmp_path / "fig")


def test_the_bootstrap_puts_start_data_at_every_level_of_p(tmp_path):
    """Before training pi(x, p) ~ u0 + p: the noisy start rows take the levels in turn, so that every
    ground level has data near it (a bootstrap at p = 0 alone left sim-arm's p >= 0.15 unexplored)."""
    raw = _raw()
    raw["method"] = {**raw["method"], "n_noisy": 11}
    _run(raw, tmp_path / "run.h5", 11)
    with RunFile.open(tmp_path / "run.h5") as run:
        rows = run.samples()
    count = FAST["method"]["parameter_levels"]
    levels = np.linspace(0.0, 0.2, count)  # the levels over the parameter box [0, 0.2]
    boot = np.flatnonzero(rows["phase"] == 1)  # the target rows of the start (expansion may propose commands)
    assert len(boot) >= 7
    np.testing.assert_allclose(rows["parameters"][boot, 0], levels[boot % count], atol=1e-12)
    assert set(np.round(rows["parameters"][boot, 0], 3)) == set(np.round(levels, 3))
