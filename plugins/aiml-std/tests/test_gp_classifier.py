"""The ``gp-classifier`` explorer (thesis 5.8): the discriminant ``g`` and ``nu`` against their closed form and
a dense solve, ``X_g`` around the data, the boundary choice against brute force, and a run through the CLI."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from aiml.method.estimate import GridExplorationContext
from aiml.protocols import EstimatesReachableSet, Explorer, PluginContext, Problem
from aiml.testing import ExplorerContract, TwoLinkFakePlant
from aiml.testing.fakes import ClosedFormForward, SquashedLinearInverse
from aiml.types import Box
from aiml_std.explorers.gp_classifier import GPClassifier, GPDiscriminant, boundary_band, grid_shape

PROBLEM = Problem(limits=Box.unit(3), bounding_box=Box((-1.0, -1.0), (1.0, 1.0)))
FAST_SETS = ["--set", "method.n_noisy=5", "--set", "method.integral_grid=15", "--set", "method.explore_grid=40"]


class TestGPClassifierContract(ExplorerContract):
    explorer_class = GPClassifier


class TestGPClassifierOnTheFakePlant(ExplorerContract):
    explorer_class = GPClassifier
    plant_class = TwoLinkFakePlant


def _data(n: int = 60, seed: int = 0) -> np.ndarray:
    """Two clusters, one of them with duplicated points (a plant that lands twice at the same x)."""
    rng = np.random.default_rng(seed)
    a = rng.normal([-0.3, 0.2], 0.08, (n // 2, 2))
    b = rng.normal([0.4, -0.3], 0.05, (n - n // 2, 2))
    return np.concatenate([a, b, b[:5]])


def _context(data_x: np.ndarray, grid_n: int = 41, past: np.ndarray | None = None, **kw) -> GridExplorationContext:
    ctx = PluginContext(rng=np.random.default_rng(0), problem=PROBLEM)
    forward = ClosedFormForward(ClosedFormForward.Config(), ctx)
    inverse = SquashedLinearInverse(SquashedLinearInverse.Config(), ctx)
    args = dict(
        grid=PROBLEM.bounding_box.grid(grid_n),
        data_x=data_x,
        data_u=np.full((len(data_x), 3), 0.5),
        limits=PROBLEM.limits,
        past_targets=np.zeros((0, 2)) if past is None else past,
        inverse=inverse,
        forward=forward,
        beta=np.full(2, 1.0),
        c=0.05,
        trust_radius=0.1,
        target_separation=0.05,
        target_memory=10,
        rng=np.random.default_rng(1),
        bounding_box=PROBLEM.bounding_box,
    )
    args.update(kw)
    return GridExplorationContext(**args)


def _explorer(**options) -> GPClassifier:
    return GPClassifier(GPClassifier.Config(**options), PluginContext(rng=np.random.default_rng(0), problem=PROBLEM))


def _dense(data_x, points, ell, s, m0):
    """The GP posterior by a plain dense solve, the reference for the Cholesky path."""

    def k(a, b):
        return np.exp(-((a[:, None, :] - b[None, :, :]) ** 2).sum(-1) / (2 * ell**2))

    gram = k(data_x, data_x) + s**2 * np.eye(len(data_x))
    cross = k(points, data_x)
    g = m0 + cross @ np.linalg.solve(gram, np.full(len(data_x), 1 - m0))
    nu = 1 - np.einsum("ij,ji->i", cross, np.linalg.solve(gram, cross.T))
    return g, nu


# ---------------------------------------------------------------------- the discriminant


def test_one_data_point_has_the_closed_form():
    """n = 1: ``g(r) = m0 + (1 - m0) k(r) / (1 + s^2)``, ``nu(r) = 1 - k(r)^2 / (1 + s^2)``; the margin of X_g
    is ``r < ell sqrt(2 ln((1 - m0) / (-m0 (1 + s^2))))``."""
    ell, s, m0 = 0.1, 0.1, -1.0
    gp = GPDiscriminant.fit(np.zeros((1, 2)), ell, s, m0)
    r = np.linspace(0, 0.5, 51)
    pts = np.stack([r, np.zeros_like(r)], 1)
    k = np.exp(-(r**2) / (2 * ell**2))
    assert np.allclose(gp.latent(pts), m0 + (1 - m0) * k / (1 + s**2), rtol=0, atol=1e-13)
    assert np.allclose(gp.variance(pts), 1 - k**2 / (1 + s**2), rtol=0, atol=1e-13)
    margin = ell * np.sqrt(2 * np.log((1 - m0) / (-m0 * (1 + s**2))))
    assert np.array_equal(gp.reachable(pts), r < margin)


def test_agrees_with_a_dense_solve_also_across_chunks(monkeypatch):
    import aiml_std.explorers.gp_classifier as module

    monkeypatch.setattr(module, "CHUNK", 37)  # several kernel blocks
    data = _data()
    pts = PROBLEM.bounding_box.grid(25)
    gp = GPDiscriminant.fit(data, 0.15, 0.2, -0.5)
    g, nu = _dense(data, pts, 0.15, 0.2, -0.5)
    assert np.allclose(gp.latent(pts), g, rtol=0, atol=1e-9)
    assert np.allclose(gp.variance(pts), nu, rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_xg_contains_every_data_point(seed):
    data = _data(seed=seed)
    for ell in (0.02, 0.1, 0.4):
        gp = GPDiscriminant.fit(data, ell, 0.1, -1.0)
        assert gp.reachable(data).all(), f"l = {ell}"
        assert (gp.probability(data) > 0.5).all()


def test_far_from_the_data_unreachable_and_nu_is_the_prior():
    data = _data()
    gp = GPDiscriminant.fit(data, 0.1, 0.1, -1.0)
    far = data[:10] + np.array([3.0, 0.0])  # 30 length-scales away
    assert np.allclose(gp.latent(far), -1.0, atol=1e-12)
    assert np.allclose(gp.variance(far), 1.0, atol=1e-12)  # k(x, x) = 1
    assert (gp.probability(far) < 0.5).all()
    assert not gp.reachable(far).any()


def test_probability_above_one_half_exactly_on_xg():
    gp = GPDiscriminant.fit(_data(), 0.1, 0.1, -1.0)
    grid = PROBLEM.bounding_box.grid(60)
    p = gp.probability(grid)
    assert ((p >= 0) & (p <= 1)).all()
    assert np.array_equal(p > 0.5, gp.reachable(grid))
    assert 0 < gp.reachable(grid).sum() < len(grid)


def test_without_data_nothing_is_reachable():
    gp = GPDiscriminant.fit(np.zeros((0, 2)), 0.1, 0.1, -1.0)
    pts = PROBLEM.bounding_box.grid(5)
    assert not gp.reachable(pts).any() and np.all(gp.variance(pts) == 1.0)


# ---------------------------------------------------------------------- the explorer


def _brute_band(grid_n: int, inside: np.ndarray) -> np.ndarray:
    mesh = inside.reshape(grid_n, grid_n)
    band = np.zeros_like(mesh)
    for i, j in itertools.product(range(grid_n), repeat=2):
        neighbours = [(i + a, j + b) for a, b in ((1, 0), (-1, 0), (0, 1), (0, -1))]
        outside = [not mesh[p] for p in neighbours if 0 <= p[0] < grid_n and 0 <= p[1] < grid_n]
        band[i, j] = mesh[i, j] and any(outside)
    return band.ravel()


def test_boundary_band_against_brute_force():
    grid = PROBLEM.bounding_box.grid(41)
    inside = GPDiscriminant.fit(_data(), 0.1, 0.1, -1.0).reachable(grid)
    band = boundary_band(grid, inside)
    assert np.array_equal(band, _brute_band(41, inside))
    assert band.any() and (band <= inside).all()


def test_boundary_band_in_three_dimensions_and_a_non_grid():
    box = Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    grid = box.grid((4, 5, 6))
    assert grid_shape(grid) == (4, 5, 6)
    inside = np.linalg.norm(grid - 0.5, axis=1) < 0.4
    band = boundary_band(grid, inside)
    assert band.any() and (band <= inside).all()
    interior = np.linalg.norm(grid - 0.5, axis=1) < 0.1  # every neighbour is inside too
    assert not (band & interior).any()
    with pytest.raises(ValueError, match="regular grid"):
        grid_shape(grid[::-1])


def test_the_choice_is_the_largest_nu_on_the_allowed_boundary():
    data = _data()
    past = data[:3] + 0.05
    ctx = _context(data, past=past)
    target = _explorer().propose(ctx)
    g, nu = _dense(data, ctx.grid, ctx.trust_radius, 0.1, -1.0)
    allowed = _brute_band(41, g > 0) & ctx.history_allows()
    assert allowed.any()
    i = int(np.flatnonzero((ctx.grid == target).all(1))[0])
    assert allowed[i], "the target is not on the allowed boundary of X_g"
    assert nu[i] == pytest.approx(nu[allowed].max(), abs=1e-9)


def test_when_xg_covers_the_grid_the_most_uncertain_point_inside():
    ctx = _context(_data(), grid_n=11)
    explorer = _explorer(length_scale=5.0)  # X_g spans the whole box: no boundary on the grid
    assert explorer.reachable_set(ctx, ctx.grid).all()
    target = explorer.propose(ctx)
    _, nu = _dense(ctx.data_x, ctx.grid, 5.0, 0.1, -1.0)
    assert target.tolist() == ctx.grid[int(np.argmax(nu))].tolist()


def test_deterministic_and_draws_nothing_from_the_generator():
    ctx = _context(_data())
    state = ctx.rng.bit_generator.state
    first = _explorer().propose(ctx)
    assert ctx.rng.bit_generator.state == state
    assert np.array_equal(first, _explorer().propose(_context(_data())))


def test_length_scale_defaults_to_the_trust_radius_and_can_be_set():
    ctx = _context(_data(), trust_radius=0.07)
    assert _explorer().discriminant(ctx).length_scale == 0.07
    assert _explorer(length_scale=0.3).discriminant(ctx).length_scale == 0.3


def test_the_set_follows_new_data():
    """The fit is reused while the data are the same, and redone when a point arrives."""
    explorer = _explorer()
    data = _data()
    far = np.array([[0.9, 0.9]])
    assert not explorer.reachable_set(_context(data), far)[0]
    assert explorer.reachable_set(_context(np.concatenate([data, far])), far)[0]
    assert not explorer.reachable_set(_context(data), far)[0]


def test_it_is_an_explorer_with_a_reachable_set():
    explorer = _explorer()
    assert isinstance(explorer, Explorer) and isinstance(explorer, EstimatesReachableSet)


# ---------------------------------------------------------------------- a run


def test_resume_is_bit_identical_with_training_on_xg(tmp_path):
    from aiml.running.assemble import resolve
    from aiml.running.session import create, explore, reopen
    from aiml.store.runfile import RunFile

    raw = {
        "plant": {"name": "planar-arm"},
        "explorer": {"name": "gp-classifier"},
        "method": {"n_noisy": 5, "integral_grid": 15, "explore_grid": 40, "epochs": 20, "training_set": "explorer"},
        "run": {"seed": 3},
    }

    def run(path, budget):
        session = create(resolve({**raw, "run": {**raw["run"], "budget": budget}}), path)
        try:
            explore(session)
        finally:
            session.close()

    run(tmp_path / "full.h5", 16)
    run(tmp_path / "half.h5", 8)
    session = reopen(tmp_path / "half.h5", writable=True, budget=16)
    try:
        explore(session)
    finally:
        session.close()
    with RunFile.open(tmp_path / "full.h5") as a, RunFile.open(tmp_path / "half.h5") as b:
        for column in ("u", "x", "target"):
            assert np.array_equal(a.samples()[column], b.samples()[column], equal_nan=True), column
        assert np.array_equal(a.metrics()["train_loss"], b.metrics()["train_loss"])


def test_cli_explore_with_gp_classifier_and_training_on_xg(tmp_path):
    out = tmp_path / "gpc.h5"
    args = ["explore", "--plant", "planar-arm", "--explorer", "gp-classifier"]
    args += ["--set", "method.training_set=explorer", "--budget", "20", "--out", str(out), "--quiet", *FAST_SETS]
    proc = subprocess.run([sys.executable, "-m", "aiml.cli.main", *args], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    with h5py.File(out) as f:
        assert f.attrs["status"] == "complete" and f["samples"].attrs["committed"] == 20
        config = json.loads(f.attrs["config"])
        assert config["method"]["training_set"] == "explorer" and config["explorer"]["name"] == "gp-classifier"
        assert int(np.sum(f["samples"]["phase"][:] == 2)) == 20 - 5  # after the bootstrap, targets (5.108)
