"""Batch exploration (``run.batch = q``): q proposals per iteration that spread out, one training per
batch, checkpoints only at batch ends, and kill/resume mid-batch bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from aiml.method.estimate import min_distance
from aiml.running.assemble import resolve
from aiml.running.loop import batch_size
from aiml.running.session import create, explore, reopen
from aiml.store.runfile import RunFile
from aiml.types import Outcome

COLUMNS = ("u", "x", "target", "settled", "in_data", "phase")


@pytest.mark.parametrize(
    ("n_rows", "budget", "batch", "boundaries", "expected"),
    [
        (0, 100, 8, (), 1),  # u0 is always alone
        (1, 100, 8, (), 8),
        (95, 100, 8, (), 5),  # never past the budget
        (5, 100, 8, (8,), 3),  # ends at the next multiple of a boundary (a kept checkpoint) ...
        (8, 100, 8, (8, 10), 2),  # ... of every boundary (an evaluation at 10)
        (8, 100, 1, (8,), 1),  # q = 1: the thesis's loop
    ],
)
def test_batch_size_keeps_u0_alone_the_budget_and_the_boundaries(n_rows, budget, batch, boundaries, expected):
    assert batch_size(n_rows, budget, batch, boundaries) == expected


def _raw(fast_raw, batch: int, budget: int, explorer: str | None = None) -> dict:
    raw = {**fast_raw, "run": {**fast_raw["run"], "budget": budget, "batch": batch, "snapshot_every": 8}}
    if explorer:
        raw["explorer"] = {"name": explorer}
    return raw


def _run(raw, path):
    session = create(resolve(raw), path)
    try:
        explore(session)
    finally:
        session.close()
    with RunFile.open(path) as run:
        return run.samples(), run.metrics(), run.checkpoints()


def test_a_batch_run_trains_once_per_batch_and_checkpoints_at_batch_ends(tmp_path, fast_raw):
    rows, metrics, checkpoints = _run(_raw(fast_raw, batch=4, budget=21), tmp_path / "batch.h5")
    assert len(rows["u"]) == len(metrics["n"]) == 21
    # batches [0] [1-4] [5-7] [8-11] [12-15] [16-19] [20]: one training each, shared by its rows
    losses = metrics["train_loss"]
    for start, stop in [(1, 5), (5, 8), (8, 12), (12, 16), (16, 20)]:
        assert np.all(losses[start:stop] == losses[start]), (start, stop)
    assert losses[4] != losses[5] and losses[7] != losses[8]
    assert checkpoints == [8, 16, 21]  # multiples of snapshot_every and the last: all batch ends
    # the data count is per row (planar-arm settles every command): 1, 2, ..., 21
    assert np.array_equal(metrics["n"], np.arange(1, 22)) and np.all(rows["in_data"])


def test_same_seed_same_batch_run_and_resume_mid_batch_is_bit_identical(tmp_path, fast_raw):
    raw = _raw(fast_raw, batch=4, budget=16)
    full, full_metrics, _ = _run(raw, tmp_path / "full.h5")
    again, _, _ = _run(raw, tmp_path / "again.h5")
    _run(raw, tmp_path / "cut.h5")
    for column in COLUMNS:
        assert np.array_equal(full[column], again[column], equal_nan=True), column
    with RunFile.open(tmp_path / "cut.h5", writable=True) as run:  # killed while training batch [8-11]
        for n in run.checkpoints():
            if n > 8:
                del run.h5["checkpoints"][f"{n:08d}"]
        run.h5.flush()
    session = reopen(tmp_path / "cut.h5", writable=True, budget=16)
    try:
        assert session.learner.n_rows == 8
        result = explore(session)
    finally:
        session.close()
    assert result.mismatches == 0
    with RunFile.open(tmp_path / "cut.h5") as run:
        cut, cut_metrics = run.samples(), run.metrics()
    for column in COLUMNS:
        assert np.array_equal(full[column], cut[column], equal_nan=True), column
    assert np.array_equal(full_metrics["train_loss"], cut_metrics["train_loss"])


def test_the_targets_of_a_batch_spread_out_and_q_1_is_the_plain_proposal(tmp_path, fast_raw):
    raw = _raw(fast_raw, batch=1, budget=12, explorer="fill-distance")
    session = create(resolve(raw), tmp_path / "run.h5")
    try:
        explore(session)
        learner = session.learner
        single = learner.propose()  # fill-distance is deterministic and stateless: the batch starts the same
        batch = learner.propose_batch(5)
        targets = np.stack([p.target for p in batch])
        assert len(batch) == 5
        separation = learner.method.target_separation
        for i in range(1, 5):  # each later target keeps d_T from the earlier ones (5.83c over the batch)
            assert min_distance(targets[i][None], targets[:i])[0] >= separation - 1e-12
        data = np.asarray(learner.data_x)
        # the first of a batch is the plain proposal; all lie in the trust region of the measured data
        assert np.array_equal(targets[0], single.target)
        assert np.all(min_distance(targets, data) <= learner.method.trust_radius + 1e-12)
        # telling the batch adds every row, then trains once
        before = learner.plugins.forward.n
        update = learner.tell_batch(
            [(p.u, p.target, Outcome(x=p.target, settled=True, time_s=0.0), p.parameters) for p in batch]
        )
        assert update.n == len(learner.data_x) == len(data) + 5 and learner.plugins.forward.n == before + 5
        assert learner.n_rows == 12 + 5
    finally:
        session.close()


def test_kill_9_of_a_batch_run_loses_at_most_the_batch_in_flight(tmp_path):
    """SIGKILL a real `aiml explore --batch 4`; the file resumes to the uninterrupted run's rows."""
    import subprocess
    import sys

    from tests.conftest import FAST_SETS, kill_mid_run, run_cli_in_process

    base = [sys.executable, "-m", "aiml.cli.main"]
    options = ["--budget", "40", "--seed", "5", "--batch", "4", "-q", *FAST_SETS]
    reference = tmp_path / "reference.h5"
    subprocess.run([*base, "explore", "--out", str(reference), *options], check=True, capture_output=True)
    with RunFile.open(reference) as run:
        ref_rows = run.samples()
    rng = np.random.default_rng(1)
    for trial in range(1):  # tests/integration/test_resume.py kills the q = 1 loop three times
        path = tmp_path / f"killed{trial}.h5"
        kill_mid_run(options, path, after_rows=int(rng.integers(5, 30)), extra_s=float(rng.uniform(0.0, 0.3)))
        with RunFile.open(path) as run:
            committed, checkpoint = run.n_rows, max(run.checkpoints(), default=0)
        assert committed < 40, "the kill came after the run had finished: nothing was tested"
        assert committed - checkpoint <= 4, "more than the batch in flight is uncheckpointed"
        resumed = run_cli_in_process("resume", str(path), "-q")  # the CLI's own entry, in this process
        assert resumed.returncode == 0, resumed.stderr
        with RunFile.open(path) as run:
            rows = run.samples()
        for column in COLUMNS:
            assert np.array_equal(ref_rows[column], rows[column], equal_nan=True), column
