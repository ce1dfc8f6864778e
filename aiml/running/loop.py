"""The run loop (thesis 5.5): it only sequences propose -> apply -> tell -> callbacks.

Everything else is a collaborator with one job, as in Emukit's outer loop:

- :class:`aiml.method.learner.ActiveLearner` chooses commands and learns from outcomes (ask/tell),
  one point per iteration or ``run.batch`` points (:func:`batch_size`);
- :class:`ReplayingPlant` applies commands, or tells the rows a resumed run already holds
  from the file instead of re-measuring them;
- :class:`CommitToRunFile` commits each row as soon as it is measured, then its metrics and a
  checkpoint, and keeps the checkpoints the retention rule asks for;
- further callbacks (progress bar, evaluation every K points) see a :class:`PointReport`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import torch

from aiml.method.learner import ActiveLearner, Proposal, Update
from aiml.protocols import HasState, ReportsDiagnostics
from aiml.types import Outcome


@dataclass
class PointReport:
    """Everything callbacks learn about one finished point."""

    n_rows: int
    budget: int
    proposal: Proposal
    outcome: Outcome
    update: Update
    replayed: bool
    batch_end: bool = True  # the last row of its batch: the learner's state is the one after ``n_rows`` rows
    batch_rows: int = 1  # rows in this point's batch (they share one ``update``)


class Callback(Protocol):
    def on_point(self, report: PointReport) -> None: ...


@dataclass
class StopFlag:
    """Set (e.g. by a SIGINT handler) to finish the current point, save and stop.

    ``terminated`` records that the request came from SIGTERM. The SIGTERM handler also raises
    :class:`aiml.errors.Terminated`, but Python ignores an exception raised while a weakref callback or
    ``__del__`` runs; the flag makes the run stop at the next point even then, and the CLI exits 143.
    """

    requested: bool = False
    terminated: bool = False


@dataclass
class LoopResult:
    n_rows: int
    stopped_early: bool
    mismatches: int = 0
    warnings: list[str] = field(default_factory=list)


class ReplayingPlant:
    """The plant's ``apply``, except for rows a resumed run already holds: those are told from the file.

    The proposal is still computed for them, so that generators advance exactly as in an
    uninterrupted run; a differing command is reported (``mismatches``), and the stored row wins.
    A plant with carry-over state (:class:`HasState`) re-applies the stored command, its outcome
    discarded, so that the next new row starts from the same state.
    """

    def __init__(self, apply: Callable[[np.ndarray], Outcome], plant: Any, rows: dict[str, np.ndarray] | None):
        self._apply = apply
        self._apply_batch: Callable[[np.ndarray], list[Outcome]] = plant.apply_batch
        self._stateful = isinstance(plant, HasState)
        self._rows = rows
        self._count = 0 if rows is None else len(rows["u"])
        self.mismatches = 0
        self.warnings: list[str] = []

    def apply(self, row: int, proposal: Proposal) -> tuple[Outcome, bool]:
        """The outcome of ``proposal`` (row ``row`` of the run) and whether it came from the file."""
        return self.apply_batch(row, [proposal])[0]

    def apply_batch(self, first_row: int, proposals: Sequence[Proposal]) -> list[tuple[Outcome, bool]]:
        """Outcomes of ``proposals`` (rows ``first_row``, ... of the run), each with whether it came from the file.

        Rows the file holds are told from it; the others are measured together, by the plant's
        ``apply_batch`` when there are several (one ``apply`` for one).
        """
        results: list[tuple[Outcome, bool] | None] = [None] * len(proposals)
        fresh: list[int] = []
        for i, proposal in enumerate(proposals):
            if self._rows is None or first_row + i >= self._count:
                fresh.append(i)
            else:
                results[i] = (self._replay(first_row + i, proposal), True)
        if len(fresh) == 1:
            results[fresh[0]] = (self._apply(proposals[fresh[0]].u), False)
        elif fresh:
            outcomes = self._apply_batch(np.stack([proposals[i].u for i in fresh]))
            for i, outcome in zip(fresh, outcomes, strict=True):
                results[i] = (outcome, False)
        return [r for r in results if r is not None]

    def _replay(self, row: int, proposal: Proposal) -> Outcome:
        assert self._rows is not None
        stored_u = self._rows["u"][row]
        if not np.array_equal(stored_u, proposal.u):
            self.mismatches += 1
            self.warnings.append(
                f"row {row}: replayed command differs from the stored one by "
                f"{np.max(np.abs(stored_u - proposal.u)):.3g}; using the stored row"
            )
        proposal.u, proposal.target = stored_u.copy(), self._rows["target"][row].copy()
        if proposal.parameters is not None and "parameters" in self._rows:
            proposal.parameters = self._rows["parameters"][row].copy()
        if self._stateful:
            self._apply(proposal.u)
        return Outcome(
            x=self._rows["x"][row].copy(),
            settled=bool(self._rows["settled"][row]),
            time_s=float(self._rows["plant_time_s"][row]),
        )


class CommitToRunFile:
    """Commits a run's rows, metrics and checkpoints, in the order that makes a kill cost one point.

    1. before a point (a batch), the disk must have room for it (:meth:`RunFile.check_free_space`);
    2. a measured row is committed before the learner trains on it (:meth:`commit_row`);
    3. after training, the metrics row and, at the end of a batch, a checkpoint (:meth:`on_point`);
       checkpoints at multiples of ``snapshot_every`` are kept, the others replaced by the newest.
       With ``run.batch = q`` a kill costs at most the batch in flight: its committed rows are
       replayed from the file on resume.
    """

    def __init__(self, store: Any, learner: ActiveLearner, snapshot_every: int) -> None:
        self.store = store
        self.learner = learner
        self.snapshot_every = snapshot_every

    def before_point(self) -> None:
        self.store.check_free_space()

    def commit_row(self, proposal: Proposal, outcome: Outcome, replayed: bool) -> None:
        if replayed:  # already in the file
            return
        keep = bool(outcome.settled) or not self.learner.method.skip_unsettled
        self.store.append_sample(
            extras=outcome.extras,
            parameters=proposal.parameters,
            sample={
                "u": proposal.u,
                "x": outcome.x,
                "target": proposal.target,
                "settled": outcome.settled,
                "in_data": keep,
                "phase": proposal.phase,
                "plant_time_s": outcome.time_s,
                "wall_time": time.time(),
            },
        )

    def on_point(self, report: PointReport) -> None:
        proposal, update = report.proposal, report.update
        self.store.append_metrics(
            {
                "n": update.n,
                "n_xc": update.n_xc,
                "train_loss": update.train_loss,
                "target_estimate": proposal.target_estimate,
                "target_error": float(np.linalg.norm(np.asarray(report.outcome.x) - proposal.target)),
                "learner_s": proposal.seconds + update.seconds / max(report.batch_rows, 1),
            }
        )
        if not report.batch_end:
            return
        states, extra = self.learner.state()
        plant = self.learner.plugins.plant
        if isinstance(plant, ReportsDiagnostics):  # e.g. a robot's link counters, kept with the checkpoint
            extra = {**extra, "plant_diagnostics": {k: float(v) for k, v in plant.diagnostics().items()}}
        n = report.n_rows
        keep = {k for k in self.store.checkpoints() if k % self.snapshot_every == 0} | {n}
        self.store.write_checkpoint(n, states, extra, keep=keep)


def batch_size(n_rows: int, budget: int, batch: int, boundaries: Sequence[int]) -> int:
    """Rows in the next batch: ``batch``, but ``u0`` alone, and never past the budget or a multiple of a boundary.

    The boundaries (``snapshot_every``, ``eval_every``) make every kept checkpoint and every evaluation
    fall at the end of a batch, where the learner's state is the one after exactly that many rows.
    """
    if n_rows == 0:
        return 1
    size = min(batch, budget - n_rows)
    for every in boundaries:
        if every > 0:
            size = min(size, every - n_rows % every)
    return max(size, 1)


def run_loop(
    learner: ActiveLearner,
    apply: Callable[[np.ndarray], Outcome],
    store: Any,
    budget: int,
    snapshot_every: int,
    callbacks: Sequence[Callback] = (),
    stop: StopFlag | None = None,
    replay: dict[str, np.ndarray] | None = None,
    batch: int = 1,
    boundaries: Sequence[int] = (),
) -> LoopResult:
    """Collect points until ``budget`` rows (``replay``: rows in the file beyond the learner's checkpoint).

    ``batch``: rows proposed, measured and learned from per iteration (``run.batch``, :func:`batch_size`);
    ``boundaries``: further row counts (e.g. ``eval_every``) at whose multiples a batch must end.
    """
    stop = stop or StopFlag()
    plant = ReplayingPlant(apply, learner.plugins.plant, replay)
    commit = CommitToRunFile(store, learner, snapshot_every)
    while learner.n_rows < budget and not stop.requested:
        commit.before_point()
        first = learner.n_rows
        q = batch_size(first, budget, batch, (snapshot_every, *boundaries))
        proposals = learner.propose_batch(q)
        measured = plant.apply_batch(first, proposals)
        for proposal, (outcome, replayed) in zip(proposals, measured, strict=True):
            commit.commit_row(proposal, outcome, replayed)
        rows = [(p.u, p.target, o, p.parameters) for p, (o, _) in zip(proposals, measured, strict=True)]
        update = learner.tell_batch(rows)
        kept = [bool(o.settled) or not learner.method.skip_unsettled for o, _ in measured]
        for i, (proposal, (outcome, replayed)) in enumerate(zip(proposals, measured, strict=True)):
            last = i == len(proposals) - 1
            row_update = replace(update, n=update.n - sum(kept[i + 1 :]))  # the data count at this row
            report = PointReport(first + i + 1, budget, proposal, outcome, row_update, replayed, last, len(proposals))
            for callback in (commit, *callbacks):
                callback.on_point(report)
    stopped_early = stop.requested and learner.n_rows < budget
    return LoopResult(learner.n_rows, stopped_early, plant.mismatches, plant.warnings)


def torch_threads(count: int | None) -> None:
    """Pin torch's intra-op threads (determinism across machines needs the same count)."""
    if count is not None:
        torch.set_num_threads(count)
