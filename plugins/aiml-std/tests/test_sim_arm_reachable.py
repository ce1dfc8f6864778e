"""sim-arm's shipped reachable set: it contains fresh equilibria, and grid137 lies inside it."""

from __future__ import annotations

import numpy as np
import pytest

from aiml.errors import UsageError
from aiml.protocols import KnowsTrueReachableSet, PluginContext
from aiml_std.plants.sim_arm.plant import DATA_FILE, SimArm

pytestmark = pytest.mark.skipif(not DATA_FILE.is_file(), reason="sim-arm reachable-set file not built")


@pytest.fixture(scope="module")
def arm():
    plant = SimArm(SimArm.Config(), PluginContext(rng=np.random.default_rng(0)))
    yield plant
    plant.close()


def test_fresh_equilibria_lie_in_the_true_set(arm):
    assert isinstance(arm, KnowsTrueReachableSet)
    commands = np.random.default_rng(123).random((60, 6))  # another seed than the builder's
    outcomes = arm.apply_batch(commands)
    x = np.stack([o.x for o in outcomes if o.settled])
    assert np.mean(arm.true_reachable(x)) > 0.95
    assert np.all(arm.distance_to_reachable(x) < 0.01)


def test_weak_commands_fringe_lies_in_the_true_set(arm):
    """Commands from the default runs' data whose equilibria lie 1.5-2.8 cm outside the first raster (2026-12-12):
    the fringe above and behind the shoulder that only weak commands reach (all inputs below ~0.45, where Hatze's
    activation rises). The rebuilt raster samples weak commands and holds them."""
    commands = np.array(
        [
            [0.282, 0.0808, 0.2231, 0.0243, 0.1752, 0.044],
            [0.3671, 0.0829, 0.455, 0.0077, 0.3372, 0.0688],
            [0.3079, 0.0604, 0.2451, 0.0, 0.0963, 0.0481],
            [0.3489, 0.0917, 0.4387, 0.0083, 0.3846, 0.0711],
            [0.2446, 0.0559, 0.3044, 0.0496, 0.0337, 0.0406],
        ]
    )
    outcomes = arm.apply_batch(commands)
    assert all(o.settled for o in outcomes)
    x = np.stack([o.x for o in outcomes])
    assert (x[:, 1] > 0.18).all() and (x[:, 0] < 0.2).all()  # the fringe: high, near the shoulder
    assert np.all(arm.distance_to_reachable(x) < 0.005)


def test_weak_commands_reach_inside_the_true_set(arm):
    commands = 0.35 * np.random.default_rng(321).random((40, 6))  # another seed than the builder's
    outcomes = arm.apply_batch(commands)
    x = np.stack([o.x for o in outcomes if o.settled])
    assert len(x) >= 30
    assert np.mean(arm.true_reachable(x)) > 0.95
    assert np.all(arm.distance_to_reachable(x) < 0.01)


def test_grid137_is_frozen_and_inside(arm):
    """The built-in grid137 is the list drawn on the first raster (results stay comparable), inside the current one."""
    from aiml_std.plants.sim_arm.plant import GRID137_FILE

    frozen = np.loadtxt(GRID137_FILE, delimiter=",", comments="#")
    assert np.array_equal(arm.targets("grid137"), frozen)
    assert np.all(arm.distance_to_reachable(frozen) == 0)


def test_far_points_are_outside(arm):
    far = np.array([[-0.19, 0.3], [0.74, -0.74], [0.0, 0.0]])  # behind/up, beyond reach, the shoulder
    assert not arm.true_reachable(far).any()
    assert np.all(arm.distance_to_reachable(far) > 0.02)


def test_grid137_is_a_lattice_inside_the_set(arm):
    targets = arm.targets("grid137")
    assert targets.shape == (137, 2) and len(np.unique(targets, axis=0)) == 137
    assert arm.true_reachable(targets).all()
    assert arm.bounding_box.contains(targets).all()
    xs = np.unique(np.round(targets[:, 0], 9))
    assert np.allclose(np.diff(xs), np.diff(xs)[0])
    with pytest.raises(KeyError):
        arm.targets("grid999")


def test_no_builtin_set_for_other_parameters():
    plant = SimArm(SimArm.Config(outcome="joints"), PluginContext(rng=np.random.default_rng(0)))
    with pytest.raises(UsageError, match="built-in reachable set is for the default parameters"):
        plant.true_reachable(np.zeros((1, 2)))
