"""The ``expansion`` explorer: command proposals at the scheduled share, inside the U trust region,
a share that follows the expansions' success, and state that survives a checkpoint."""

from __future__ import annotations

import numpy as np
import torch

from aiml.method.estimate import GridExplorationContext
from aiml.protocols import CommandProposal, ExplorationContext, PluginContext, Problem
from aiml.types import Box
from aiml_std.explorers.expansion import Expansion
from aiml_std.forward.krr import KernelRidgeForward
from aiml_std.inverse.mlp import MLPInverse

PROBLEM = Problem(limits=Box.unit(3), bounding_box=Box((-1.0, -1.0), (1.0, 1.0)), u0=(0.5, 0.5, 0.5))


def _models(n: int = 30):
    rng = np.random.default_rng(0)
    U = 0.5 + 0.1 * rng.standard_normal((n, 3)).clip(-2, 2)
    X = np.stack([U[:, 0] - U[:, 1], U[:, 2] - 0.5 + 0.3 * U[:, 0]], axis=1)
    ctx = PluginContext(rng=np.random.default_rng(0), problem=PROBLEM)
    forward = KernelRidgeForward(KernelRidgeForward.Config(length_scale=0.3), ctx)
    forward.fit(U, X)
    inverse = MLPInverse(MLPInverse.Config(width=16), ctx)
    return forward, inverse, U, X


def _context(forward, inverse, U, X, rng) -> ExplorationContext:
    return GridExplorationContext(
        grid=PROBLEM.bounding_box.grid(30),
        data_x=X,
        past_targets=X[-5:],
        inverse=inverse,
        forward=forward,
        beta=np.full(2, 1.0),
        c=0.02,
        trust_radius=0.2,
        target_separation=0.02,
        target_memory=50,
        rng=rng,
        bounding_box=PROBLEM.bounding_box,
        data_u=U,
        limits=PROBLEM.limits,
    )


def test_every_fourth_proposal_is_a_command_inside_the_trust_region_in_u():
    forward, inverse, U, X = _models()
    # share_stalled = 0: the base schedule alone (no outcome is told here, so every (5.83) step would count
    # as failed and the stalled rule would raise the share)
    explorer = Expansion(
        Expansion.Config(share_max=0.25, share_stalled=0.0), PluginContext(rng=np.random.default_rng(0))
    )
    rng = np.random.default_rng(1)
    kinds = []
    for _ in range(8):
        proposed = explorer.propose(_context(forward, inverse, U, X, rng))
        kinds.append(isinstance(proposed, CommandProposal))
        if isinstance(proposed, CommandProposal):
            assert np.all((proposed.u >= 0) & (proposed.u <= 1))
            with torch.no_grad():
                phi, s = forward.predict_with_error_scale(torch.as_tensor(proposed.u))
            assert float(s.max()) <= explorer.config.uncertainty_limit
            np.testing.assert_allclose(proposed.predicted_x, phi.numpy())
            explorer._pending_n, explorer._pending_u = [], []  # not told: nothing to score in this unit test
    assert kinds == [False, False, False, True] * 2


def _score(explorer, forward, inverse, U, X, outcomes, pending_x=None):
    """Tell ``explorer`` that its pending expansion steps (commands ``0.9 + 0.01 i``) gave ``outcomes``
    (rows ``(2,)``, ``None``: did not settle), then let it score them."""
    commands = [np.full(3, 0.9 + 0.01 * i) for i in range(len(outcomes))]
    explorer._pending_n, explorer._pending_u = [len(X)] * len(commands), commands
    settled = [(u, x) for u, x in zip(commands, outcomes, strict=True) if x is not None]
    data_u = np.vstack([U, *[u for u, _ in settled]])
    data_x = np.vstack([X, *[x for _, x in settled]])
    ctx = _context(forward, inverse, data_u, data_x, np.random.default_rng(0))
    ctx.pending_x = pending_x
    explorer._record_pending(ctx)


def test_share_falls_when_expansions_stop_finding_new_configurations_and_rises_again():
    forward, inverse, U, X = _models()
    explorer = Expansion(
        Expansion.Config(share_max=0.5, share_min=0.1, window=4), PluginContext(rng=np.random.default_rng(0))
    )
    assert explorer.share() == 0.5  # no record yet: expand at the full share
    for _ in range(4):  # expansions whose outcome repeats a known configuration
        _score(explorer, forward, inverse, U, X, [X[0]])
    assert abs(explorer.share() - 0.1) < 1e-12
    for _ in range(2):  # two that land far from everything
        _score(explorer, forward, inverse, U, X, [np.array([5.0, 5.0])])
    assert abs(explorer.share() - (0.1 + 0.4 * 0.5)) < 1e-12
    # an expansion whose outcome was not added (unsettled) counts as a failure
    _score(explorer, forward, inverse, U, X, [None])
    assert explorer._outcomes[-1] is False


def test_a_successful_expansion_step_is_followed_by_a_target_step_at_its_outcome():
    forward, inverse, U, X = _models()
    config = Expansion.Config(share_max=0.25, share_min=0.25, follow_up=1)
    explorer = Expansion(config, PluginContext(rng=np.random.default_rng(0)))
    new = np.array([0.7, -0.6])
    _score(explorer, forward, inverse, U, X, [new, X[2]])  # one new configuration, one repeat of a known one
    assert explorer._outcomes == [True, False] and len(explorer._follow_ups) == 1
    restored = Expansion(config, PluginContext(rng=np.random.default_rng(0)))
    restored.load_state_dict({k: np.asarray(v).copy() for k, v in explorer.state_dict().items()})
    data_u, data_x = np.vstack([U, np.full(3, 0.9), np.full(3, 0.91)]), np.vstack([X, new, X[2]])
    for candidate in (explorer, restored):
        first = candidate.propose(_context(forward, inverse, data_u, data_x, np.random.default_rng(1)))
        assert not isinstance(first, CommandProposal) and np.array_equal(first, new)  # the inverse is applied there
        second = candidate.propose(_context(forward, inverse, data_u, data_x, np.random.default_rng(1)))
        assert not isinstance(second, CommandProposal) and not np.array_equal(second, new)  # (5.83) again
    off = Expansion(config.model_copy(update={"follow_up": 0}), PluginContext(rng=np.random.default_rng(0)))
    _score(off, forward, inverse, U, X, [new])
    assert off._outcomes == [True] and off._follow_ups == []


def test_a_consolidation_target_is_the_data_outcome_outside_xc_nearest_to_being_certified():
    forward, inverse, U, X = _models()
    ctx = _context(forward, inverse, U, X, np.random.default_rng(1))
    eps = np.asarray(ctx.estimate(X).eps)
    recent = set(map(tuple, X[-5:]))  # the context's recent targets: the history constraint excludes them
    eligible = [i for i in range(len(X)) if eps[i] >= ctx.c and tuple(X[i]) not in recent]
    assert eligible, "the untrained inverse certifies no data outcome: every one is a candidate"
    expected = X[min(eligible, key=lambda i: eps[i])]
    explorer = Expansion(
        Expansion.Config(share_max=0.0, share_min=0.0, consolidate=0.5), PluginContext(rng=np.random.default_rng(0))
    )
    first = explorer.propose(_context(forward, inverse, U, X, np.random.default_rng(1)))
    second = explorer.propose(_context(forward, inverse, U, X, np.random.default_rng(1)))
    assert not any(np.array_equal(first, x) for x in X)  # accumulator at 0.5: a (5.83) step
    assert np.array_equal(second, expected)  # then the consolidation target
    restored = Expansion(explorer.config, PluginContext(rng=np.random.default_rng(0)))
    restored.load_state_dict({k: np.asarray(v).copy() for k, v in explorer.state_dict().items()})
    assert restored._consolidate_accumulator == explorer._consolidate_accumulator == 0.0


def test_consolidation_waits_for_the_expansion_steps_to_stall():
    forward, inverse, U, X = _models()
    config = Expansion.Config(
        share_max=0.0, share_min=0.0, window=4, consolidate=0.5, consolidate_when="expansion-stalls"
    )
    explorer = Expansion(config, PluginContext(rng=np.random.default_rng(0)))
    assert explorer.consolidation_share() == 0.0  # no record: expansion counts as succeeding
    data = (forward, inverse, U, X)
    for _ in range(4):  # expansion steps that all land far from everything
        _score(explorer, *data, [np.array([5.0, 5.0])])
    assert explorer.consolidation_share() == 0.0
    proposals = [explorer.propose(_context(*data, np.random.default_rng(1))) for _ in range(4)]
    assert not any(any(np.array_equal(p, x) for x in X) for p in proposals)  # only (5.83) steps
    for _ in range(3):  # three of the last four repeat a known configuration: r_e = 1/4
        _score(explorer, *data, [X[0]])
    assert abs(explorer.consolidation_share() - 0.5 * 0.75) < 1e-12
    for _ in range(4):
        _score(explorer, *data, [X[0]])
    assert explorer.consolidation_share() == 0.5  # stalled: the full share
    proposals = [explorer.propose(_context(*data, np.random.default_rng(1))) for _ in range(4)]
    assert sum(any(np.array_equal(p, x) for x in X) for p in proposals) == 2  # every second one consolidates
    always = Expansion(
        config.model_copy(update={"consolidate_when": "always"}), PluginContext(rng=np.random.default_rng(0))
    )
    assert always.consolidation_share() == 0.5


def _score_targets(explorer, forward, inverse, U, X, outcomes):
    """Tell ``explorer`` that its pending (5.83) steps gave ``outcomes`` (rows ``(2,)``, ``None``: unsettled)."""
    explorer._pending_targets, explorer._pending_target_start = len(outcomes), len(X)
    settled = [x for x in outcomes if x is not None]
    data_x = np.vstack([X, *settled]) if settled else X
    data_u = np.vstack([U, np.full((len(settled), 3), 0.3)]) if settled else U
    explorer._record_pending(_context(forward, inverse, data_u, data_x, np.random.default_rng(0)))


def test_share_rises_while_the_target_steps_stall_and_the_expansion_steps_do_not():
    forward, inverse, U, X = _models()
    config = Expansion.Config(share_max=0.25, share_min=0.05, share_stalled=0.75, window=4)
    explorer = Expansion(config, PluginContext(rng=np.random.default_rng(0)))
    _score(explorer, forward, inverse, U, X, [np.array([5.0, 5.0]), X[0]])  # expansion success rate 1/2
    assert abs(explorer.share() - (0.05 + 0.2 * 0.5)) < 1e-12  # no (5.83) record yet: the base schedule
    # four (5.83) steps: three repeat known configurations, one did not settle -> rate 0
    _score_targets(explorer, forward, inverse, U, X, [X[1], X[2], None, X[3]])
    assert explorer._target_outcomes == [False] * 4
    assert abs(explorer.share() - 0.75) < 1e-12  # matching gives 1/(1/2 + 0) -> capped at share_stalled
    # (5.83) steps that land far from everything again: rate 1/4 < 1/2 -> matching 0.5 / 0.75
    _score_targets(explorer, forward, inverse, U, X, [np.array([4.0, -4.0])])
    assert abs(explorer.share() - 0.5 / 0.75) < 1e-12
    _score_targets(explorer, forward, inverse, U, X, [np.array([-4.0, 4.0]), np.array([4.0, 4.0])])
    assert abs(explorer.share() - (0.05 + 0.2 * 0.5)) < 1e-12  # 3/4 >= 1/2: back to the base schedule
    off = Expansion(config.model_copy(update={"share_stalled": 0.0}), PluginContext(rng=np.random.default_rng(0)))
    off._outcomes, off._target_outcomes = list(explorer._outcomes), [False] * 4
    assert abs(off.share() - (0.05 + 0.2 * 0.5)) < 1e-12


def test_the_target_steps_record_survives_a_checkpoint():
    forward, inverse, U, X = _models()
    a = Expansion(Expansion.Config(window=4), PluginContext(rng=np.random.default_rng(0)))
    _score_targets(a, forward, inverse, U, X, [X[1], np.array([5.0, 5.0])])
    a._pending_targets, a._pending_target_start = 2, len(X)
    b = Expansion(Expansion.Config(window=4), PluginContext(rng=np.random.default_rng(0)))
    b.load_state_dict({k: np.asarray(v).copy() for k, v in a.state_dict().items()})
    assert b._target_outcomes == [False, True]
    assert (b._pending_targets, b._pending_target_start) == (2, len(X))
    assert b.share() == a.share()


def test_expansion_steps_of_one_batch_are_scored_together_once_the_batch_is_measured():
    forward, inverse, U, X = _models()
    explorer = Expansion(Expansion.Config(window=10), PluginContext(rng=np.random.default_rng(0)))
    # mid-batch (targets pending): nothing is scored, the steps stay pending
    _score(explorer, forward, inverse, U, X, [np.array([5.0, 5.0])], pending_x=X[:1])
    assert explorer._outcomes == [] and len(explorer._pending_n) == 1
    # three steps in one batch: far (new), unsettled, and a repeat of a known configuration
    _score(explorer, forward, inverse, U, X, [np.array([5.0, 5.0]), None, X[3]])
    assert explorer._outcomes == [True, False, False]
    assert explorer._pending_n == [] and explorer._pending_u == []


def test_a_pending_step_of_an_older_checkpoint_is_scored_by_its_data_index():
    forward, inverse, U, X = _models()
    explorer = Expansion(Expansion.Config(), PluginContext(rng=np.random.default_rng(0)))
    explorer.load_state_dict(
        {"accumulator": np.asarray(0.5), "outcomes": np.zeros(0, bool), "pending": np.asarray(len(X))}
    )
    data_x = np.vstack([X, [[5.0, 5.0]]])
    explorer._record_pending(
        _context(forward, inverse, np.vstack([U, np.full(3, 0.2)]), data_x, np.random.default_rng(0))
    )
    assert explorer._outcomes == [True]


def test_state_round_trip_continues_the_same_schedule():
    forward, inverse, U, X = _models()
    a = Expansion(Expansion.Config(), PluginContext(rng=np.random.default_rng(0)))
    for _ in range(5):
        a.propose(_context(forward, inverse, U, X, np.random.default_rng(2)))
    b = Expansion(Expansion.Config(), PluginContext(rng=np.random.default_rng(0)))
    b.load_state_dict({k: np.asarray(v).copy() for k, v in a.state_dict().items()})
    for _ in range(6):
        pa = a.propose(_context(forward, inverse, U, X, np.random.default_rng(3)))
        pb = b.propose(_context(forward, inverse, U, X, np.random.default_rng(3)))
        assert type(pa) is type(pb)
        if isinstance(pa, CommandProposal):
            assert np.array_equal(pa.u, pb.u)
        else:
            assert np.array_equal(pa, pb)


def _first_command(explorer: Expansion, ctx: ExplorationContext) -> CommandProposal:
    explorer._accumulator = 1.0  # the next proposal is an expansion step
    proposed = explorer.propose(ctx)
    assert isinstance(proposed, CommandProposal)
    return proposed


def test_expansion_keeps_away_from_commands_that_did_not_settle():
    forward, inverse, U, X = _models()
    config = Expansion.Config(unsettled_radius=1.0)
    free = _first_command(
        Expansion(config, PluginContext(rng=np.random.default_rng(0))),
        _context(forward, inverse, U, X, np.random.default_rng(4)),
    )
    # the same step, now told that the command it chose did not settle
    ctx = _context(forward, inverse, U, X, np.random.default_rng(4))
    ctx.unsettled_u = free.u[None].copy()
    avoided = _first_command(Expansion(config, PluginContext(rng=np.random.default_rng(0))), ctx)
    z_free = forward.kernel_coordinates(free.u[None])
    z_new = forward.kernel_coordinates(avoided.u[None])
    distance = np.sqrt(np.mean(np.sum((z_free - z_new) ** 2, axis=2)))
    assert distance >= 1.0  # at least one length-scale from the unsettled command
    # radius 0 switches the rule off: the unsettled command itself is chosen again
    ctx = _context(forward, inverse, U, X, np.random.default_rng(4))
    ctx.unsettled_u = free.u[None].copy()
    off = Expansion(Expansion.Config(unsettled_radius=0.0), PluginContext(rng=np.random.default_rng(0)))
    again = _first_command(off, ctx)
    assert np.array_equal(again.u, free.u)


def test_box_only_keeps_the_expansion_step_inside_the_bounding_box():
    forward, inverse, U, X = _models()
    small = Box((-0.1, -0.1), (0.1, 0.1))  # most predictions of the candidates lie outside it

    def step(box_only: bool) -> CommandProposal:
        ctx = _context(forward, inverse, U, X, np.random.default_rng(5))
        ctx.bounding_box = small
        explorer = Expansion(Expansion.Config(box_only=box_only), PluginContext(rng=np.random.default_rng(0)))
        return _first_command(explorer, ctx)

    def inside(p: np.ndarray) -> bool:
        return bool(np.all((p >= small.low_array) & (p <= small.high_array)))

    assert not inside(step(False).predicted_x)  # the largest predicted gain lies outside the box
    assert inside(step(True).predicted_x)


def test_the_lower_bound_gain_prefers_a_surely_made_gain_over_a_promised_one():
    forward, inverse, U, X = _models()

    def step(gain: str) -> tuple[CommandProposal, float, float]:
        ctx = _context(forward, inverse, U, X, np.random.default_rng(5))
        proposal = _first_command(
            Expansion(Expansion.Config(gain=gain), PluginContext(rng=np.random.default_rng(0))), ctx
        )
        with torch.no_grad():
            _, s = forward.predict_with_error_scale(torch.as_tensor(proposal.u[None]))
        bound = float(np.linalg.norm(ctx.beta * s.numpy()[0]))
        predicted = float(np.min(np.linalg.norm(X - proposal.predicted_x, axis=1)))
        return proposal, predicted, predicted - bound

    _, promised_by_prediction, sure_by_prediction = step("predicted")
    _, promised_by_bound, sure_by_bound = step("lower-bound")
    assert promised_by_prediction >= promised_by_bound  # each rule picks the best by its own measure
    assert sure_by_bound > sure_by_prediction  # ... and they differ on this data


def test_steps_start_from_the_data_commands_too_when_asked():
    forward, inverse, U, X = _models()
    for step_from, rows in (("inverse", len(X)), ("inverse+data", 2 * len(X))):
        explorer = Expansion(Expansion.Config(step_from=step_from), PluginContext(rng=np.random.default_rng(0)))
        starts: list[np.ndarray] = []
        original = explorer._candidates

        def spy(ctx, base, original=original, starts=starts):
            starts.append(base)
            return original(ctx, base)

        explorer._candidates = spy  # type: ignore[method-assign]
        _first_command(explorer, _context(forward, inverse, U, X, np.random.default_rng(5)))
        assert starts[0].shape == (rows, 3)
        with torch.no_grad():
            np.testing.assert_allclose(starts[0][: len(X)], inverse.predict(torch.as_tensor(X)).numpy())
        if step_from == "inverse+data":
            np.testing.assert_array_equal(starts[0][len(X) :], U)


def test_a_target_step_gives_way_to_the_command_with_the_larger_proven_gain():
    forward, inverse, U, X = _models()  # an untrained inverse: its targets' estimates are large
    explorer = Expansion(Expansion.Config(command_bound_steps=True), PluginContext(rng=np.random.default_rng(0)))
    ctx = _context(forward, inverse, U, X, np.random.default_rng(6))
    proposed = explorer.propose(ctx)  # accumulator 0.25: a (5.83) step
    assert isinstance(proposed, CommandProposal)
    with torch.no_grad():
        _, s = forward.predict_with_error_scale(torch.as_tensor(proposed.u[None]))
    proven = float(np.min(np.linalg.norm(X - proposed.predicted_x, axis=1)) - np.linalg.norm(ctx.beta * s.numpy()[0]))
    target = Expansion(Expansion.Config(), PluginContext(rng=np.random.default_rng(0))).propose(
        _context(forward, inverse, U, X, np.random.default_rng(6))
    )
    assert not isinstance(target, CommandProposal)  # without the option: the (5.83) target
    assert proven > Expansion._target_lower_bound(_context(forward, inverse, U, X, np.random.default_rng(6)), target)
    assert not explorer._pending_n  # not scored as a share-driven expansion step

    # a target whose proven gain is larger keeps its (5.83) step
    explorer = Expansion(Expansion.Config(command_bound_steps=True), PluginContext(rng=np.random.default_rng(0)))
    explorer._target_lower_bound = lambda ctx, target: np.inf  # type: ignore[method-assign]
    kept = explorer.propose(_context(forward, inverse, U, X, np.random.default_rng(6)))
    np.testing.assert_array_equal(kept, target)


def _tell(explorer: Expansion, forward, inverse, U, X, u: np.ndarray, x: np.ndarray | None):
    """Let ``explorer`` score its pending expansion step ``u`` with outcome ``x`` (``None``: did not settle)."""
    data_u, data_x = (U, X) if x is None else (np.vstack([U, u]), np.vstack([X, x]))
    explorer._record_pending(_context(forward, inverse, data_u, data_x, np.random.default_rng(0)))


def test_the_trust_region_in_u_shrinks_after_a_wrong_prediction_and_grows_after_a_right_one():
    forward, inverse, U, X = _models()
    explorer = Expansion(
        Expansion.Config(adapt_trust_region=True, uncertainty_limit=0.4, uncertainty_floor=0.05),
        PluginContext(rng=np.random.default_rng(0)),
    )
    assert explorer.trust_limit == 0.4
    first = _first_command(explorer, _context(forward, inverse, U, X, np.random.default_rng(1)))
    predicted_gain = explorer._pending_gain[0]
    assert predicted_gain > 0.0
    _tell(explorer, forward, inverse, U, X, first.u, X[3])  # it landed on a known configuration: rho = 0
    assert explorer.trust_limit == 0.2
    second = _first_command(explorer, _context(forward, inverse, U, X, np.random.default_rng(2)))
    with torch.no_grad():
        _, s = forward.predict_with_error_scale(torch.as_tensor(second.u))
    assert float(s.max()) <= 0.2  # the next candidate comes from the smaller region
    _tell(explorer, forward, inverse, U, X, second.u, second.predicted_x)  # as predicted: rho = 1
    assert explorer.trust_limit == 0.4  # doubled, capped at uncertainty_limit
    for _ in range(4):  # unsettled steps made no gain: halved down to the floor, not below
        step = _first_command(explorer, _context(forward, inverse, U, X, np.random.default_rng(3)))
        _tell(explorer, forward, inverse, U, X, step.u, None)
    assert explorer.trust_limit == 0.05
    restored = Expansion(explorer.config, PluginContext(rng=np.random.default_rng(0)))
    restored.load_state_dict({k: np.asarray(v).copy() for k, v in explorer.state_dict().items()})
    assert restored.trust_limit == 0.05


def test_without_adaptation_the_trust_region_in_u_stays_fixed():
    forward, inverse, U, X = _models()
    explorer = Expansion(Expansion.Config(uncertainty_limit=0.4), PluginContext(rng=np.random.default_rng(0)))
    step = _first_command(explorer, _context(forward, inverse, U, X, np.random.default_rng(1)))
    _tell(explorer, forward, inverse, U, X, step.u, X[3])
    assert explorer.trust_limit == 0.4


def test_a_face_step_puts_one_or_two_inputs_at_a_limit_far_from_every_tried_command():
    """``face_share = 0.5``: every second expansion step is a face step, a command with one or two inputs of
    a ``pi(x_i)`` at a limit, the candidate farthest from the data commands in kernel length-scales; the
    others stay inside the trust region in U."""
    forward, inverse, U, X = _models()
    explorer = Expansion(Expansion.Config(face_share=0.5), PluginContext(rng=np.random.default_rng(0)))
    rng = np.random.default_rng(1)
    with torch.no_grad():
        base = inverse.predict(torch.as_tensor(X)).numpy()
    inside = explorer._command_distance(_context(forward, inverse, U, X, rng), base, U)
    for step in range(4):
        ctx = _context(forward, inverse, U, X, rng)
        proposed = _first_command(explorer, ctx)
        if step % 2 == 0:  # the accumulator reaches 1 at every second step
            with torch.no_grad():
                _, s = forward.predict_with_error_scale(torch.as_tensor(proposed.u))
            assert float(s.max()) <= explorer.config.uncertainty_limit
        else:
            at_limit = (proposed.u == 0.0) | (proposed.u == 1.0)
            assert 1 <= int(at_limit.sum()) <= 2
            assert np.any(np.all(np.isclose(base[:, ~at_limit], proposed.u[~at_limit]), axis=1))  # one pi(x_i)
            assert explorer._command_distance(ctx, proposed.u[None], U)[0] > np.max(inside)  # far from the data
        explorer._pending_n, explorer._pending_u, explorer._pending_gain = [], [], []
    state = explorer.state_dict()
    assert float(state["face_accumulator"]) == 0.0
    resumed = Expansion(Expansion.Config(face_share=0.5), PluginContext(rng=np.random.default_rng(0)))
    resumed.load_state_dict({**state, "face_accumulator": np.asarray(0.5)})
    assert resumed._face_accumulator == 0.5


def test_without_face_share_no_step_is_a_face_step():
    forward, inverse, U, X = _models()
    explorer = Expansion(Expansion.Config(), PluginContext(rng=np.random.default_rng(0)))
    rng = np.random.default_rng(1)
    for _ in range(3):
        proposed = _first_command(explorer, _context(forward, inverse, U, X, rng))
        with torch.no_grad():
            _, s = forward.predict_with_error_scale(torch.as_tensor(proposed.u))
        assert float(s.max()) <= explorer.config.uncertainty_limit
        explorer._pending_n, explorer._pending_u, explorer._pending_gain = [], [], []
