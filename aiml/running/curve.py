"""Evaluation during learning: the reaching error and its estimate against n (thesis 6.15, 6.16).

``aiml explore --eval-every K --targets grid137`` evaluates the current inverse on the real plant
every ``K`` points. The outcomes of these reaches are *held out*: they are stored as evaluations
(``evaluations/<targets>@<n>``, the same record ``aiml evaluate`` writes) and never enter the
learner's data, so a run with evaluation collects exactly the same points as one without.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from aiml.analysis.evaluate import load_targets, reach, summarise, task_parameters
from aiml.running.loop import PointReport

#: The per-point statistics of a learning curve, in the order ``read_curve`` returns them.
CURVE_FIELDS = (
    "mean_error",
    "std_error",
    "median_error",
    "max_error",
    "mean_estimate",
    "std_estimate",
    "bound_holds_fraction",
    "settled_fraction",
)


def evaluate_session(
    session: Any, target_name: str, targets: np.ndarray, during_run: bool, cocontraction: float | None = None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Reach ``targets`` ``(K, d)`` with the session's current inverse: per-target arrays and the record's attrs.

    ``cocontraction``: the task parameter ``p`` of an inverse with one (thesis 5.6; default its low end, 0);
    the summary then records ``parameters``.
    """
    learner, plugins = session.learner, session.plugins
    inverse = learner.controller()
    parameters = task_parameters(inverse, cocontraction)
    result = reach(
        plugins.plant,
        inverse,
        plugins.forward,
        targets,
        learner.bound,
        session.resolved.config.run.device,
        parameters,
    )
    summary = summarise(result, learner.method.c)
    summary.update(
        {
            "targets": target_name,
            "n_points": learner.n_rows,
            "run_file": str(session.store.path),
            "units": plugins.problem.x_units,
            "during_run": during_run,
            "beta": [float(b) for b in learner.beta],
            "bound_floor": [float(f) for f in learner.floor],
            "bound_coverage_target": float(session.resolved.config.method.bound_coverage),
            "control_steps": int(learner.method.control_steps),
            "control_branches": int(learner.method.control_branches),
        }
    )
    from aiml.protocols import ReportsDiagnostics

    if isinstance(plugins.plant, ReportsDiagnostics):
        summary["plant_diagnostics"] = {k: float(v) for k, v in plugins.plant.diagnostics().items()}
    return result, {"summary": summary, "time": time.strftime("%Y-%m-%dT%H:%M:%S")}


def evaluate_and_store(
    session: Any, target_name: str, targets: np.ndarray, during_run: bool, cocontraction: float | None = None
) -> dict[str, Any]:
    """:func:`evaluate_session`, stored as ``evaluations/<target_name>@<n>`` in the session's (writable) file
    (``<target_name>-p<p>@<n>`` for a ``cocontraction`` p other than the default, so the learning curve
    of ``target_name`` stays the one at the default p)."""
    result, attrs = evaluate_session(session, target_name, targets, during_run, cocontraction)
    label = target_name if cocontraction is None else f"{target_name}-p{cocontraction:g}"
    session.store.write_evaluation(f"{label}@{session.learner.n_rows}", result, attrs)
    summary: dict[str, Any] = attrs["summary"]
    return summary


class EvaluateEvery:
    """Loop callback: evaluate on ``targets`` whenever ``n`` is a multiple of ``every``.

    On a resumed run an evaluation that already exists is not repeated; one that was lost with the
    kill is made when its point is replayed (the learner's state then equals the original's).
    """

    def __init__(
        self, session: Any, targets: str, every: int, on_result: Callable[[dict[str, Any]], None] | None = None
    ) -> None:
        self.session = session
        self.every = every
        self.name, self.targets = load_targets(targets, session.plugins.plant, session.plugins.problem.d)
        self.on_result = on_result

    def on_point(self, report: PointReport) -> None:
        n = report.n_rows
        if not report.batch_end or n % self.every or f"{self.name}@{n}" in self.session.store.evaluations():
            return
        summary = evaluate_and_store(self.session, self.name, self.targets, during_run=True)
        if self.on_result is not None:
            self.on_result(summary)


def read_curve(store: Any, target_name: str = "grid137") -> dict[str, np.ndarray]:
    """The learning curve of ``target_name`` from a run file: ``n`` and :data:`CURVE_FIELDS`, sorted by n."""
    rows = []
    prefix = f"{target_name}@"
    for name in store.evaluations():
        if name.startswith(prefix) and name[len(prefix) :].isdigit():
            summary = store.evaluation_summary(name)
            rows.append((int(name[len(prefix) :]), [float(summary[k]) for k in CURVE_FIELDS]))
    rows.sort()
    curve = {"n": np.array([n for n, _ in rows], dtype=int)}
    values = np.array([v for _, v in rows], dtype=float).reshape(len(rows), len(CURVE_FIELDS))
    for i, key in enumerate(CURVE_FIELDS):
        curve[key] = values[:, i]
    return curve
