"""The bound's jitter floor (``method.bound_floor``): ``||beta * s + f||`` calibrated from leave-one-out residuals."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_hyperfit import make, rkhs_function

from aiml.protocols import CalibratesBoundFloor
from aiml_std.forward.calibration import loo_beta, loo_beta_floor


def _pairs(rng: np.random.Generator, f, k: int, jitter: float) -> tuple[np.ndarray, np.ndarray]:
    """``2k`` commands: ``k`` random ones and a near-duplicate of each (2e-3 away), outcomes with jitter.

    Like an exploration's data: near-duplicate commands have tiny ``s``, and outcomes that differ by
    the jitter there make the ratios ``|r| / s`` large.
    """
    base = rng.random((k, 3))
    U = np.concatenate([base, np.clip(base + rng.normal(0, 2e-3, base.shape), 0, 1)])
    return U, 0.05 * f(U) + rng.normal(0, jitter, (len(U), 2))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_floor_halves_the_bound_on_jittery_outcomes_and_still_covers_held_out_ones(seed):
    """0.5 mm jitter, floor at most 1 mm: held-out coverage stays >= 95 % (measured 99.2-99.3 %) and the mean
    bound falls below 0.85 of the bound without a floor (measured 0.73-0.78: the floor is at most the median
    residual, about 0.4 mm here); the floor respects its cap."""
    rng = np.random.default_rng(seed)
    f = rkhs_function(rng, np.array([0.3, 0.5, 0.8]), 2)
    U, X = _pairs(rng, f, 200, 5e-4)
    held_u, held_x = _pairs(rng, f, 300, 5e-4)
    model = make(3, 2, refit_at=[len(U)])
    assert isinstance(model, CalibratesBoundFloor)
    assert model.calibrated_bound(0.95, 1e-3) is None  # no data yet
    model.fit(U, X)
    plain = model.calibrated_beta(0.95)
    pair = model.calibrated_bound(0.95, 1e-3)
    assert plain is not None and pair is not None
    beta, floor = pair
    assert np.all(floor >= 0) and np.all(floor <= 1e-3 + 1e-15) and floor.max() > 0
    with torch.no_grad():
        pred, s = (a.numpy() for a in model.predict_with_error_scale(torch.as_tensor(held_u)))
    error = np.linalg.norm(pred - held_x, axis=1)
    without, with_floor = np.linalg.norm(plain * s, axis=1), np.linalg.norm(beta * s + floor, axis=1)
    assert np.mean(error <= with_floor) >= 0.95
    assert with_floor.mean() < 0.85 * without.mean()


def test_without_a_floor_it_is_the_plain_leave_one_out_calibration():
    rng = np.random.default_rng(3)
    resid, scale = rng.normal(size=(200, 2)) * 1e-3, np.exp(rng.uniform(-9, -4, (200, 2)))
    beta, floor = loo_beta_floor(resid, scale, 0.95, 1.25, 0.0)
    assert np.array_equal(beta, loo_beta(resid, scale, 0.95, 1.25)) and not floor.any()


@pytest.mark.parametrize("margin", [1.0, 1.25])
def test_the_floored_bound_covers_its_own_residuals_at_the_coverage(margin):
    """In sample, ``||r_i|| <= ||beta * s_i + f||`` holds at >= ``coverage`` of the points (the scaling's
    definition), for residuals that are part scale-proportional and part jitter."""
    rng = np.random.default_rng(4)
    scale = np.exp(rng.uniform(np.log(1e-4), np.log(1e-2), (500, 2)))
    resid = rng.normal(size=(500, 2)) * (0.8 * scale + 6e-4)
    beta, floor = loo_beta_floor(resid, scale, 0.95, margin, 1e-3)
    covered = np.linalg.norm(resid, axis=1) <= np.linalg.norm(beta * scale + floor, axis=1)
    assert covered.mean() >= 0.95
    assert np.all(floor <= 1e-3 + 1e-15) and floor.max() > 0
    assert np.all(beta < loo_beta(resid, scale, 0.95, margin))  # the jitter no longer inflates beta
