"""Kernel hyperparameters from the data (krr 'auto'): ARD recovery, determinism, leave-one-out, calibration."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.distance import cdist

from aiml.protocols import CalibratesBound, PluginContext, Problem
from aiml.types import Box
from aiml_std.forward.hyperfit import fit_hyperparameters
from aiml_std.forward.krr import KernelRidgeForward

Config = KernelRidgeForward.Config


def gauss(A: np.ndarray, B: np.ndarray, ls: np.ndarray) -> np.ndarray:
    return np.exp(-0.5 * cdist(A / ls, B / ls, "sqeuclidean"))


def rkhs_function(rng: np.random.Generator, ls: np.ndarray, d: int, centres: int = 60):
    """``f = sum_k a_k k_l(c_k, .)`` (thesis Example 4.22): a function of the RKHS of the ARD kernel ``l``."""
    c = rng.uniform(-0.2, 1.2, (centres, len(ls)))
    a = rng.normal(size=(centres, d))
    return lambda U: gauss(U, c, ls) @ a


def make(m: int, d: int, **options: object) -> KernelRidgeForward:
    problem = Problem(limits=Box.unit(m), bounding_box=Box((-3.0,) * d, (3.0,) * d))
    return KernelRidgeForward(Config(**options), PluginContext(rng=np.random.default_rng(0), problem=problem))


@pytest.mark.parametrize("seed", [0, 1])
def test_ard_recovers_known_length_scales(seed):
    """On samples of an RKHS function of a known ARD kernel, marginal likelihood finds its length-scales.

    A sum of kernel bumps at random centres (Example 4.22) is smoother than the kernel itself: its
    autocovariance over random centres is ``int k(x, c) k(y, c) dc``, a Gaussian of length-scale
    ``sqrt(2) l``. So the fitted values must lie between ``l`` and ``sqrt(2) l``, keep the anisotropy
    (``l_2 / l_1`` within 15 %), and the nearly irrelevant third input (``l = 3``) must stay long."""
    rng = np.random.default_rng(seed)
    true_ls = np.array([0.12, 0.35, 3.0])
    f = rkhs_function(rng, true_ls, d=2)
    U = rng.random((300, 3))
    fit = fit_hyperparameters(U, f(U))
    ratio = fit.length_scale / true_ls
    assert np.all(ratio[:2] >= 0.95) and np.all(ratio[:2] <= np.sqrt(2) * 1.05), fit.length_scale
    assert abs(ratio[1] / ratio[0] - 1) < 0.15, fit.length_scale
    assert fit.length_scale[2] > 1.0, fit.length_scale
    assert fit.sigma < 0.01  # noise-free data: the regulariser goes to (near) its lower bound


def test_noise_level_is_recovered():
    """With Gaussian outcome noise of known size the fitted noise (a_j sigma) matches it within 30 %."""
    rng = np.random.default_rng(5)
    true_ls = np.array([0.3, 0.5])
    f = rkhs_function(rng, true_ls, d=1)
    U = rng.random((400, 2))
    noise = 0.05
    fit = fit_hyperparameters(U, f(U) + rng.normal(0, noise, (400, 1)))
    assert abs(fit.noise_std[0] / noise - 1) < 0.3, fit.noise_std


def test_refits_are_deterministic_and_recorded():
    rng = np.random.default_rng(2)
    f = rkhs_function(rng, np.array([0.2, 0.3, 0.6]), d=2)
    U = rng.random((60, 3))
    X = f(U)
    models = [make(3, 2, refit_at=[25, 50]) for _ in range(2)]
    for model in models:
        for u, x in zip(U, X, strict=True):
            model.add(u, x)
    a, b = (m.fit_history for m in models)
    assert a.shape == (2, 1 + 3 + 1 + 2 + 2 + 1 + 3 + 3) and list(a[:, 0]) == [25, 50]
    assert np.array_equal(a, b)
    # the installed kernel is the last fit's
    assert models[0].fitted is not None
    np.testing.assert_array_equal(models[0].length_scales[0], a[-1, 1:4])


def test_state_round_trip_reinstalls_fits_bit_identically():
    """load_state_dict replays the data and re-installs the stored fits (no new optimisation): same
    predictions and error scales bit for bit, and the same fit history."""
    rng = np.random.default_rng(3)
    f = rkhs_function(rng, np.array([0.2, 0.3, 0.6]), d=2)
    U = rng.random((70, 3))
    model = make(3, 2, refit_at=[25, 50])
    for u, x in zip(U, f(U), strict=True):
        model.add(u, x)
    copy = make(3, 2, refit_at=[25, 50])
    copy.load_state_dict(model.state_dict())
    q = torch.as_tensor(rng.random((200, 3)))
    for a, b in zip(model.predict_with_error_scale(q), copy.predict_with_error_scale(q), strict=True):
        assert torch.equal(a, b)
    assert np.array_equal(model.fit_history, copy.fit_history)
    # and fit() on the same data takes the same path as the incremental adds
    refit = make(3, 2, refit_at=[25, 50])
    refit.fit(U, f(U))
    assert np.array_equal(refit.fit_history, model.fit_history)


@pytest.mark.parametrize("error_scale", ["rkhs", "gp"])
def test_leave_one_out_closed_form_matches_explicit_refits(error_scale):
    rng = np.random.default_rng(4)
    f = rkhs_function(rng, np.array([0.3, 0.4]), d=2)
    U = rng.random((40, 2))
    X = f(U) + rng.normal(0, 0.01, (40, 2))
    options = dict(length_scale=0.3, sigma=0.05, mean_prior=[0.1, -0.2], error_scale=error_scale)
    model = make(2, 2, **options)
    model.fit(U, X)
    resid, scale = model.loo_residuals()
    for i in (0, 7, 39):
        keep = np.arange(40) != i
        other = make(2, 2, **options)
        other.fit(U[keep], X[keep])
        pred, s = other.predict_with_error_scale(torch.as_tensor(U[i]))
        np.testing.assert_allclose(resid[i], X[i] - pred.numpy(), rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(scale[i], s.numpy(), rtol=1e-6, atol=1e-9)


def _held_out_coverage(model: KernelRidgeForward, U: np.ndarray, X: np.ndarray) -> float:
    beta = model.calibrated_beta(0.95)
    assert beta is not None
    pred, s = (a.numpy() for a in model.predict_with_error_scale(torch.as_tensor(U)))
    err = np.linalg.norm(pred - X, axis=1)
    return float(np.mean(err <= np.sqrt(((beta * s) ** 2).sum(1))))


def test_calibrated_beta_holds_on_held_out_planar_arm_samples():
    """Calibrated beta (leave-one-out, 95 %) bounds the error at >= 95 % of held-out planar-arm outcomes."""
    from aiml_std.plants.planar_arm import PlanarArm

    plant = PlanarArm(PlanarArm.Config(), PluginContext(rng=np.random.default_rng(0)))
    rng = np.random.default_rng(7)
    # commands clustered like an exploration's: around a few centres, at several spreads
    centres = rng.random((6, plant.limits.dim))
    U = np.clip(centres[rng.integers(0, 6, 900)] + rng.normal(0, 0.12, (900, plant.limits.dim)), 0, 1)
    X = np.stack([o.x for o in plant.apply_batch(U)])
    problem = Problem(limits=plant.limits, bounding_box=plant.bounding_box)
    model = KernelRidgeForward(Config(), PluginContext(rng=np.random.default_rng(0), problem=problem))
    assert isinstance(model, CalibratesBound)
    model.fit(U[:400], X[:400])
    assert model.fitted is not None
    assert _held_out_coverage(model, U[400:], X[400:]) >= 0.95


def test_calibrated_beta_is_none_without_data_and_positive_with():
    model = make(2, 2)
    assert model.calibrated_beta(0.95) is None
    rng = np.random.default_rng(0)
    U = rng.random((30, 2))
    model.fit(U, np.stack([np.sin(3 * U[:, 0]), U[:, 1] ** 2], axis=1))
    beta = model.calibrated_beta(0.95)
    assert beta is not None and beta.shape == (2,) and np.all(beta > 0)
    assert np.all(model.calibrated_beta(0.99) >= beta)  # a higher coverage never asks for a smaller beta


def _planar(noise: float, seed: int = 0):
    from aiml_std.plants.planar_arm import PlanarArm

    return PlanarArm(PlanarArm.Config(outcome_noise=noise), PluginContext(rng=np.random.default_rng(seed)))


def test_planar_arm_outcome_noise_is_a_fixed_function_of_command_and_seed():
    exact, noisy, again, other = _planar(0.0), _planar(0.005), _planar(0.005), _planar(0.005, seed=1)
    U = np.random.default_rng(3).random((2000, 3))
    x0 = np.stack([o.x for o in exact.apply_batch(U)])
    x1 = np.stack([o.x for o in noisy.apply_batch(U)])
    assert np.array_equal(x1, np.stack([o.x for o in again.apply_batch(U)]))  # same seed: same noise
    np.testing.assert_allclose(noisy.apply(U[7]).x, x1[7], rtol=0, atol=1e-15)  # apply and apply_batch agree
    assert not np.array_equal(x1, np.stack([o.x for o in other.apply_batch(U)]))
    noise = x1 - x0
    assert abs(noise.std() / 0.005 - 1) < 0.05 and abs(noise.mean()) < 5e-4


def test_noise_aware_bound_holds_on_a_noisy_plant():
    """planar-arm with 5 mm outcome noise: the fitted noise is ~5 mm, and the noise-aware bound (Fiedler et al.
    2021) covers the error of the learned map against the noise-free one at >= 95 % of held-out commands."""
    noisy, exact = _planar(0.005), _planar(0.0)
    rng = np.random.default_rng(11)
    U = np.clip(rng.random((4, 3))[rng.integers(0, 4, 700)] + rng.normal(0, 0.15, (700, 3)), 0, 1)
    X = np.stack([o.x for o in noisy.apply_batch(U)])
    truth = np.stack([o.x for o in exact.apply_batch(U)])
    problem = Problem(limits=noisy.limits, bounding_box=noisy.bounding_box)
    model = KernelRidgeForward(
        Config(calibration="noise-aware", refit_at=[400]), PluginContext(rng=np.random.default_rng(0), problem=problem)
    )
    model.fit(U[:400], X[:400])
    assert model.fitted is not None
    assert np.all(np.abs(model.fitted.noise_std / 0.005 - 1) < 0.3), model.fitted.noise_std
    beta = model.calibrated_beta(0.95)
    pred, s = (a.numpy() for a in model.predict_with_error_scale(torch.as_tensor(U[400:])))
    err = np.linalg.norm(pred - truth[400:], axis=1)
    assert np.mean(err <= np.sqrt(((beta * s) ** 2).sum(1))) >= 0.95


def test_linear_tails_are_the_warp_inside_the_data_and_its_chord_slope_outside():
    from aiml_std.forward.hyperfit import warp, warp_with_linear_tails

    def tensor(values: list[float]) -> torch.Tensor:
        return torch.tensor(values, dtype=torch.float64)

    log_a, log_b = torch.log(tensor([2.5, 0.4])), torch.log(tensor([0.6, 3.0]))
    low, high = tensor([0.1, 0.2]), tensor([0.4, 0.2])  # input 2: data without spread
    t = torch.linspace(0.0, 1.0, 201, dtype=torch.float64)[:, None].expand(-1, 2)
    got = warp_with_linear_tails(t, log_a, log_b, low, high)
    curved = warp(t, log_a, log_b)
    inside = (t[:, 0] >= 0.1) & (t[:, 0] <= 0.4)
    assert torch.allclose(got[inside, 0], curved[inside, 0], rtol=0, atol=1e-15)
    slope = (warp(high, log_a, log_b)[0] - warp(low, log_a, log_b)[0]) / 0.3
    above, below = t[:, 0] > 0.4, t[:, 0] < 0.1
    w_high, w_low = warp(high, log_a, log_b)[0], warp(low, log_a, log_b)[0]
    assert torch.allclose(got[above, 0], w_high + slope * (t[above, 0] - 0.4), rtol=0, atol=1e-15)
    assert torch.allclose(got[below, 0], w_low + slope * (t[below, 0] - 0.1), rtol=0, atol=1e-15)
    assert not torch.allclose(got[above, 0], curved[above, 0])  # a = 2.5 keeps steepening: the tail differs
    assert torch.all(torch.diff(got, dim=0) > 0)  # monotone in both inputs
    w_at = warp(high, log_a, log_b)[1]
    assert torch.allclose(got[:, 1], w_at + (t[:, 1] - 0.2), rtol=0, atol=1e-15)  # no spread: slope 1


def test_linear_extrapolation_changes_the_kernel_only_beyond_the_data():
    """``warp_extrapolation = "linear"``: the same fits (the fit sees only the data), the same kernel inside the
    data's range, the chord slope beyond it, and a state round trip that re-derives the range bit for bit."""
    rng = np.random.default_rng(4)
    f = rkhs_function(rng, np.array([0.1, 0.3, 0.5]), d=2)
    U = rng.random((60, 3))
    U[:, 0] *= 0.3  # input 1 is explored only in [0, 0.3]
    X = f(U)
    curved, linear = (make(3, 2, refit_at=[40], warp_extrapolation=kind) for kind in ("curved", "linear"))
    for model in (curved, linear):
        for u, x in zip(U, X, strict=True):
            model.add(u, x)
    assert np.array_equal(curved.fit_history, linear.fit_history)
    fit = linear.fitted
    assert fit is not None and fit.warp_a is not None and fit.warp_b is not None
    low, high = U[:40, 0].min(), U[:40, 0].max()  # the data at the refit
    probe = np.tile(np.median(U, axis=0), (3, 1))
    probe[:, 0] = [0.5 * (low + high), high, 0.9]
    zc, zl = curved.kernel_coordinates(probe)[0], linear.kernel_coordinates(probe)[0]
    np.testing.assert_allclose(zl[:2], zc[:2], rtol=0, atol=1e-12)

    def w(t: float) -> float:
        return 1.0 - (1.0 - t ** fit.warp_a[0]) ** fit.warp_b[0]

    slope = (w(high) - w(low)) / (high - low)
    assert zl[2, 0] - zl[1, 0] == pytest.approx(slope * (0.9 - high) / fit.length_scale[0], rel=1e-9)
    assert abs((zc[2, 0] - zc[1, 0]) - (zl[2, 0] - zl[1, 0])) > 1e-3
    copy = make(3, 2, refit_at=[40], warp_extrapolation="linear")
    copy.load_state_dict(linear.state_dict())
    q = torch.as_tensor(rng.random((100, 3)))
    for a, b in zip(linear.predict_with_error_scale(q), copy.predict_with_error_scale(q), strict=True):
        assert torch.equal(a, b)
