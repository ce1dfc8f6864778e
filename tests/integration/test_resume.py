"""Crash safety and resume: N + resume to 2N equals 2N bit for bit, also after kill -9."""

from __future__ import annotations

import signal
import subprocess
import sys

import h5py
import numpy as np

from aiml.running.session import create, explore, reopen
from aiml.store.runfile import RunFile
from tests.conftest import FAST_SETS, kill_mid_run, run_cli_in_process, wait_for_rows

COLUMNS = ("u", "x", "target", "settled", "in_data", "phase")


def _run(resolved_raw, path, budget):
    from aiml.running.assemble import resolve

    raw = {**resolved_raw, "run": {**resolved_raw["run"], "budget": budget}}
    session = create(resolve(raw), path)
    try:
        explore(session)
    finally:
        session.close()


def _rows(path):
    with RunFile.open(path) as run:
        return run.samples(), run.metrics()


def _assert_same_rows(a, b, n):
    for column in COLUMNS:
        assert np.array_equal(a[column][:n], b[column][:n], equal_nan=True), column


def test_n_then_resume_to_2n_equals_2n(tmp_path, fast_raw):
    _run(fast_raw, tmp_path / "full.h5", 16)
    _run(fast_raw, tmp_path / "half.h5", 8)
    session = reopen(tmp_path / "half.h5", writable=True, budget=16)
    try:
        assert session.learner.n_rows == 8
        explore(session)
    finally:
        session.close()
    full, full_metrics = _rows(tmp_path / "full.h5")
    half, half_metrics = _rows(tmp_path / "half.h5")
    assert len(full["u"]) == len(half["u"]) == 16
    _assert_same_rows(full, half, 16)
    assert np.array_equal(full_metrics["train_loss"], half_metrics["train_loss"])
    with h5py.File(tmp_path / "half.h5") as f:
        assert f.attrs["status"] == "complete"


def test_same_seed_same_run_other_seed_other_run(tmp_path, fast_raw):
    _run(fast_raw, tmp_path / "a.h5", 10)
    _run(fast_raw, tmp_path / "b.h5", 10)
    other = {**fast_raw, "run": {**fast_raw["run"], "seed": 99}}
    _run(other, tmp_path / "c.h5", 10)
    a, b, c = (_rows(tmp_path / f"{k}.h5")[0] for k in "abc")
    _assert_same_rows(a, b, 10)
    assert not np.array_equal(a["u"][1:], c["u"][1:])


def _resume_replays_to_the_full_run(tmp_path, restored: int, total: int) -> None:
    """Resume ``cut.h5`` to ``total`` rows: it restores ``restored`` rows, replays the rest from the
    file without a mismatch and ends bit for bit equal to ``full.h5``."""
    session = reopen(tmp_path / "cut.h5", writable=True, budget=total)
    try:
        assert session.learner.n_rows == restored and session.pending_rows is not None
        result = explore(session)
    finally:
        session.close()
    assert result.mismatches == 0
    _assert_same_rows(_rows(tmp_path / "full.h5")[0], _rows(tmp_path / "cut.h5")[0], total)


def test_rows_after_the_last_checkpoint_are_replayed_not_remeasured(tmp_path, fast_raw):
    fast_raw["run"]["snapshot_every"] = 4  # keeps the checkpoint at 8
    _run(fast_raw, tmp_path / "full.h5", 12)
    _run(fast_raw, tmp_path / "cut.h5", 12)
    with RunFile.open(tmp_path / "cut.h5", writable=True) as run:  # as if killed during training at row 9
        for n in run.checkpoints():
            if n > 8:
                del run.h5["checkpoints"][f"{n:08d}"]
        run.h5["checkpoints"].create_group(".tmp-00000009")  # a torn checkpoint
        run.h5.flush()
    _resume_replays_to_the_full_run(tmp_path, restored=8, total=12)


def test_a_checkpoint_entry_that_cannot_be_opened_is_skipped_and_its_rows_replayed(tmp_path, fast_raw):
    """Seen once in 3 SIGKILLs under CI: a listed checkpoint whose object HDF5 could not open
    (``KeyError``), and resume failed. A dangling link stands in for that entry here."""
    fast_raw["run"]["snapshot_every"] = 4  # keeps the checkpoints at 4, 8 and 12
    _run(fast_raw, tmp_path / "full.h5", 12)
    _run(fast_raw, tmp_path / "cut.h5", 12)
    with RunFile.open(tmp_path / "cut.h5", writable=True) as run:
        assert run.checkpoints()[-1] == 12
        group = run.h5["checkpoints"]
        del group["00000012"]
        group["00000012"] = h5py.SoftLink("/checkpoints/gone")  # listed, but opening it raises KeyError
        run.h5.flush()
    with RunFile.open(tmp_path / "cut.h5") as run:
        assert run.checkpoints()[-1] == 8
    _resume_replays_to_the_full_run(tmp_path, restored=8, total=12)


def test_kill_9_loses_at_most_the_point_in_flight(tmp_path):
    """SIGKILL a real `aiml explore` at several moments; each file stays readable and resumes to the same data."""
    sets = FAST_SETS
    base = [sys.executable, "-m", "aiml.cli.main"]
    reference = tmp_path / "reference.h5"
    subprocess.run(
        [*base, "explore", "--budget", "30", "--seed", "5", "-q", "--out", str(reference), *sets],
        check=True,
        capture_output=True,
    )
    ref_rows, _ = _rows(reference)
    rng = np.random.default_rng(0)
    for trial in range(3):
        path = tmp_path / f"killed{trial}.h5"
        args = ["--budget", "30", "--seed", "5", "-q", *sets]
        kill_mid_run(args, path, after_rows=int(rng.integers(1, 25)), extra_s=float(rng.uniform(0.0, 0.3)))
        with RunFile.open(path) as run:  # readable after the kill
            committed = run.n_rows
            checkpoint = max(run.checkpoints(), default=0)
        assert committed - checkpoint <= 1, "more than the point in flight is uncheckpointed"
        resumed = run_cli_in_process("resume", str(path), "-q")  # the CLI's own entry, in this process
        assert resumed.returncode == 0, resumed.stderr
        rows, _ = _rows(path)
        assert len(rows["u"]) == 30
        _assert_same_rows(ref_rows, rows, 30)


def test_ctrl_c_finishes_the_point_saves_and_resumes(tmp_path):
    path = tmp_path / "interrupted.h5"
    sets = ["--set", "method.n_noisy=5", "--set", "method.integral_grid=15", "--set", "method.explore_grid=40"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "aiml.cli.main", "explore", "--budget", "400", "-q", "--out", str(path), *sets],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_for_rows(proc, path, 5)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert "finishing the current point" in stderr and "stopped early" in stderr
    with RunFile.open(path) as run:
        assert run.status == "interrupted"
        n = run.n_rows
        assert 5 <= n < 400 and run.checkpoints()[-1] == n  # nothing lost, nothing half-done
    resumed = subprocess.run(
        [sys.executable, "-m", "aiml.cli.main", "resume", str(path), "--budget", str(n + 3), "-q"],
        capture_output=True,
        text=True,
    )
    assert resumed.returncode == 0, resumed.stderr
    with RunFile.open(path) as run:
        assert run.n_rows == n + 3 and run.status == "complete"


def test_a_plant_fault_marks_the_run_interrupted_and_it_resumes(tmp_path, fast_raw):
    import pytest

    from aiml.errors import PlantError
    from aiml.running.assemble import resolve

    session = create(resolve(fast_raw), tmp_path / "fault.h5")
    real_apply, calls = session.plugins.plant.apply, []

    def failing_apply(u):
        calls.append(1)
        if len(calls) == 7:
            raise PlantError("link lost (test)")
        return real_apply(u)

    session.plugins.plant.apply = failing_apply
    try:
        with pytest.raises(PlantError):
            explore(session)
    finally:
        session.close()
    with RunFile.open(tmp_path / "fault.h5") as run:
        assert run.status == "interrupted" and run.n_rows == 6
    session = reopen(tmp_path / "fault.h5", writable=True)
    try:
        explore(session)
    finally:
        session.close()
    with RunFile.open(tmp_path / "fault.h5") as run:
        assert run.status == "complete" and run.n_rows == fast_raw["run"]["budget"]


def test_resume_across_a_hyperparameter_refit_and_command_proposals_is_bit_identical(tmp_path, fast_raw):
    """The default path (krr 'auto' refits at 25 points, calibrated beta, the expansion explorer's command
    proposals): N = 27 (after the refit) + resume to 32 equals an uninterrupted 32, rows, metrics and fits."""
    _run(fast_raw, tmp_path / "full.h5", 32)
    _run(fast_raw, tmp_path / "half.h5", 27)
    session = reopen(tmp_path / "half.h5", writable=True, budget=32)
    try:
        explore(session)
    finally:
        session.close()
    full, full_metrics = _rows(tmp_path / "full.h5")
    half, half_metrics = _rows(tmp_path / "half.h5")
    _assert_same_rows(full, half, 32)
    assert np.array_equal(full_metrics["train_loss"], half_metrics["train_loss"])
    assert np.any(full["phase"] == 3), "the run made no command proposal"
    with RunFile.open(tmp_path / "full.h5") as a, RunFile.open(tmp_path / "half.h5") as b:
        sa, ea = a.read_checkpoint(32)
        sb, eb = b.read_checkpoint(32)
    assert sa["forward"]["fit_history"].shape[0] == 1 and sa["forward"]["fit_history"][0, 0] == 25
    assert np.array_equal(sa["forward"]["fit_history"], sb["forward"]["fit_history"])
    assert ea["beta"] == eb["beta"]


def test_unsettled_commands_are_shown_to_the_explorer_and_restored_on_resume(tmp_path, fast_raw, monkeypatch):
    """Rows whose outcome did not settle stay out of the data, but the explorer sees their commands
    (``ExplorationContext.unsettled_u``, to keep away from them), also after a resume."""
    from aiml.types import Outcome
    from aiml_std.plants.planar_arm import PlanarArm

    settled_apply = PlanarArm.apply

    def sometimes_unsettled(self, u):
        outcome = settled_apply(self, u)
        return Outcome(x=outcome.x, settled=bool(u[0] < 0.5), time_s=outcome.time_s)

    monkeypatch.setattr(PlanarArm, "apply", sometimes_unsettled)
    fast_raw["run"]["snapshot_every"] = 4
    _run(fast_raw, tmp_path / "run.h5", 12)
    rows, _ = _rows(tmp_path / "run.h5")
    unsettled = rows["u"][~rows["settled"]]
    assert 0 < len(unsettled) < 12, "the test needs both kinds of rows"
    for at in (12, 8):
        session = reopen(tmp_path / "run.h5", writable=False, at=at)
        try:
            context = session.learner.exploration_context()
            expected = rows["u"][:at][~rows["settled"][:at]]
            assert np.array_equal(context.unsettled_u, expected.reshape(-1, rows["u"].shape[1]))
            assert len(context.data_x) == int(np.sum(rows["settled"][:at]))
        finally:
            session.close()


def test_sim_arm_resume_is_bit_identical_also_with_a_replayed_row(tmp_path):
    """sim-arm starts each experiment where the last ended (start = 'previous'): that state is checkpointed
    (HasState), and a row committed after the checkpoint is re-applied to reach the state after it."""
    import copy

    from tests.conftest import SHORT_SIM_ARM

    raw = copy.deepcopy(SHORT_SIM_ARM)
    raw["plant"]["workers"] = 1
    raw["run"]["snapshot_every"] = 3
    _run(raw, tmp_path / "full.h5", 9)
    _run(raw, tmp_path / "cut.h5", 7)
    with RunFile.open(tmp_path / "cut.h5", writable=True) as run:  # killed while checkpointing row 7
        del run.h5["checkpoints"][f"{7:08d}"]
        run.h5.flush()
    _resume_replays_to_the_full_run(tmp_path, restored=6, total=9)  # the rows after the resume included


def test_adaptive_bootstrap_noise_starts_small_follows_the_misses_and_survives_a_resume(tmp_path, fast_raw):
    """``method.adaptive_noise``: ``k`` starts at a quarter, ``k <- min(1, k sqrt(d_X / miss))`` after each
    settled noisy row, kept in the checkpoint: N + resume equals the uninterrupted run; the rule on its own
    numbers."""
    from aiml.method.learner import INITIAL_NOISE_SCALE

    fast_raw["method"] = {**fast_raw["method"], "n_noisy": 9, "adaptive_noise": True}
    _run(fast_raw, tmp_path / "full.h5", 12)
    _run(fast_raw, tmp_path / "half.h5", 5)
    session = reopen(tmp_path / "half.h5", writable=True, budget=12)
    try:
        scale_at_5 = session.learner.noise_scale
        explore(session)
    finally:
        session.close()
    full, _ = _rows(tmp_path / "full.h5")
    _assert_same_rows(full, _rows(tmp_path / "half.h5")[0], 12)
    plain = {**fast_raw, "method": {**fast_raw["method"], "adaptive_noise": False}}
    _run(plain, tmp_path / "plain.h5", 12)
    assert not np.array_equal(_rows(tmp_path / "plain.h5")[0]["u"][:12], full["u"][:12])

    session = reopen(tmp_path / "full.h5", writable=False)
    try:
        learner = session.learner
        d_x = float(learner.method.trust_radius)
        assert 0 < scale_at_5 <= 1 and scale_at_5 != INITIAL_NOISE_SCALE  # four noisy rows moved it
        learner.noise_scale = 1.0
        learner._adapt_noise(np.array([4 * d_x, 0.0]), np.zeros(2))  # a miss of 4 d_X halves the noise
        assert learner.noise_scale == 0.5
        learner._adapt_noise(np.array([d_x / 16, 0.0]), np.zeros(2))  # a small miss raises it, at most to 1
        assert learner.noise_scale == 1.0
    finally:
        session.close()


def test_a_branch_of_a_run_shares_its_rows_up_to_the_checkpoint_and_takes_the_changed_setting(tmp_path, fast_raw):
    """bench/branch_run.py: a branch at checkpoint N without changes, resumed to the full budget, is the
    original run bit for bit (it is a resume); a branch with a changed setting keeps the first N rows and
    continues under the new setting."""
    raw = {**fast_raw, "run": {**fast_raw["run"], "snapshot_every": 8}}
    _run(raw, tmp_path / "full.h5", 16)
    script = [sys.executable, "bench/branch_run.py", str(tmp_path / "full.h5")]
    subprocess.run([*script, str(tmp_path / "same.h5"), "--at", "8"], check=True, capture_output=True)
    changed = [*script, str(tmp_path / "changed.h5"), "--at", "8", "--set", "explorer.share_max=1.0"]
    subprocess.run(changed, check=True, capture_output=True)
    refused = subprocess.run([*script, str(tmp_path / "x.h5"), "--at", "5"], capture_output=True, text=True)
    assert refused.returncode != 0 and "no checkpoint at 5" in refused.stderr
    for name in ("same.h5", "changed.h5"):
        with RunFile.open(tmp_path / name) as run:
            assert run.n_rows == 8 and run.checkpoints()[-1] == 8
        session = reopen(tmp_path / name, writable=True, budget=16)
        try:
            explore(session)
            share_max = session.plugins.explorer.config.share_max  # what the explorer plugin was given
        finally:
            session.close()
        assert share_max == (1.0 if name == "changed.h5" else 0.25)
    full, branched = _rows(tmp_path / "full.h5")[0], _rows(tmp_path / "same.h5")[0]
    _assert_same_rows(full, branched, 16)
    _assert_same_rows(full, _rows(tmp_path / "changed.h5")[0], 8)


def test_a_run_that_widens_its_inverse_resumes_bit_identically_before_and_after_the_widening(tmp_path, fast_raw):
    """`inverse.widen_to`: resumed from a checkpoint before the widening or after it, the run is the
    uninterrupted one row for row, and its rows up to the widening are those of the narrow run."""
    narrow = {**fast_raw, "inverse": {"name": "mlp", "width": 8}}
    wide = {**fast_raw, "inverse": {"name": "mlp", "width": 8, "widen_to": 24, "widen_after": 8}}
    _run(wide, tmp_path / "full.h5", 16)
    _run(narrow, tmp_path / "narrow.h5", 16)
    full = _rows(tmp_path / "full.h5")[0]
    _assert_same_rows(full, _rows(tmp_path / "narrow.h5")[0], 9)  # row 9 is the first after 8 rounds
    assert not np.array_equal(full["u"][9:16], _rows(tmp_path / "narrow.h5")[0]["u"][9:16])
    with RunFile.open(tmp_path / "full.h5") as run:
        inverse = run.read_checkpoint(16)[0]["inverse"]
    assert inverse["net.0.weight"].shape == (24, 2) and int(inverse["rounds"]) == 16
    for stop in (5, 12):  # its last checkpoint holds the 8-unit net, then the 24-unit one
        _run(wide, tmp_path / f"stop{stop}.h5", stop)
        with RunFile.open(tmp_path / f"stop{stop}.h5") as run:
            assert run.read_checkpoint(stop)[0]["inverse"]["net.0.weight"].shape[0] == (8 if stop < 8 else 24)
        session = reopen(tmp_path / f"stop{stop}.h5", writable=True, budget=16)
        try:
            explore(session)
        finally:
            session.close()
        _assert_same_rows(full, _rows(tmp_path / f"stop{stop}.h5")[0], 16)
