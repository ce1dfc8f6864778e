"""``aiml experiment NAME RUN.h5``: the motor-control experiments of thesis chapter 6 on a learned run.

- ``out-of-center`` (6.5): from the equilibrium of ``pi(centre)``, reach 8 targets on a square
  around it; trajectories, reached points, error and estimate per target, velocity profiles; at
  several stages of learning (``--at``).
- ``attractor`` (6.6): 4 targets, each from 6 start equilibria; the same command must end at
  the same equilibrium whatever the start (the attractor property the method assumes, 3.5).
- ``reachable-forward`` (5.47, 6.32-6.34): the forward-model reachable set
  ``X_c^U = {phi(u) : sum_i beta_i^2 s_i(u)^2 < c^2}`` over a full grid of ``U``, compared with ``X_c``.
- ``hybrid`` (3.6, 5.7, 6.11): the inverse plus lambda feedback on the internal lengths, with
  ``Lambda`` learned from the run's equilibria; grid reaching, disturbance rejection and
  out-of-center paths with and without the feedback (:mod:`.hybrid`; plants that
  :class:`aiml.protocols.SimulatesFeedback`).
- ``cocontraction`` (5.6.1): for a few postures and several co-contraction levels ``p``, the command
  ``pi(x, p) + p`` of a parameter-dependent inverse, the reaching error and the joint stiffness the
  plant measures (:mod:`.cocontraction`; plants that :class:`aiml.protocols.MeasuresStiffness`).

Each stores its results in the run file (``experiments/<name>``) and draws its figures into
``--out``. The reaching experiments need a plant that records trajectories
(:class:`aiml.protocols.RecordsTrajectories`); a plant may suggest their geometry through
:class:`aiml.protocols.HasExperimentDefaults` (sim-arm: the thesis's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aiml.errors import UsageError


@dataclass
class ExperimentResult:
    """What an experiment measured (stored in the run file) and the figures it drew."""

    name: str
    summary: dict[str, Any]
    figures: dict[str, Path] = field(default_factory=dict)


def _registry() -> dict[str, Callable[..., ExperimentResult]]:
    from aiml.analysis.experiments.cocontraction import cocontraction
    from aiml.analysis.experiments.hybrid import hybrid
    from aiml.analysis.experiments.reachable_forward import reachable_forward
    from aiml.analysis.experiments.reaching import attractor, out_of_center

    return {
        "out-of-center": out_of_center,
        "attractor": attractor,
        "reachable-forward": reachable_forward,
        "hybrid": hybrid,
        "cocontraction": cocontraction,
    }


NAMES = ("out-of-center", "attractor", "reachable-forward", "hybrid", "cocontraction")


def run_experiment(name: str, path: Path, out: Path, **options: Any) -> ExperimentResult:
    """Run experiment ``name`` on the run file ``path``; figures go to ``out``."""
    experiments = _registry()
    if name not in experiments:
        raise UsageError(f"unknown experiment {name!r}; choose one of: {', '.join(NAMES)}")
    if not path.is_file():
        raise UsageError(f"run file {str(path)!r} does not exist")
    out.mkdir(parents=True, exist_ok=True)
    return experiments[name](path, out, **options)
