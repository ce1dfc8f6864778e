"""The run-file schema: name, version, layout (documented in ``docs/file-format.md``).

Version history:

- 1: first version.
- 2: ``/samples/phase`` may be 3 (a command the explorer chose itself, :class:`aiml.protocols.CommandProposal`);
  the ``krr`` checkpoint state has ``fit_history``; checkpoint ``extra`` records ``beta`` and
  ``beta_explore``. Version-1 files are valid version-2 files (nothing to migrate): they are read
  as they are, and a resumed version-1 run stays version 1.

- 3: ``/samples/extras/<name>`` (optional): a plant's per-row numeric extras
  (:attr:`aiml.types.Outcome.extras`, e.g. sim-arm's ``l_ce``), NaN (or False/0) for rows that
  did not report them. Older files have no such group and are read as they are.
  Also optional: ``/samples/parameters`` ``(N, k)``, the task parameters ``p`` of each row of a run
  whose inverse has task parameters (thesis 5.6); a run of a plain inverse never writes it, so
  files without it are unchanged (an extension of version 3, not a new version: no reader of an
  older aiml can open such a run anyway, as it needs the parameter-dependent inverse plugin).

A file whose ``schema_version`` is newer than :data:`SCHEMA_VERSION` is refused with a
clear message (upgrade aiml); older versions would be migrated by explicit functions in
:data:`MIGRATIONS` (none yet).
"""

from __future__ import annotations

from collections.abc import Callable
from enum import IntEnum

SCHEMA_NAME = "aiml-run"
SCHEMA_VERSION = 3

#: columns of ``/samples``: name -> (dtype, per-row shape key). "m"/"d" are resolved per run.
SAMPLE_COLUMNS: dict[str, tuple[str, str]] = {
    "u": ("f8", "m"),  # command applied, U units
    "x": ("f8", "d"),  # equilibrium reached, x units
    "target": ("f8", "d"),  # target x* the command was meant for (NaN for u0)
    "settled": ("bool", ""),  # plant reached equilibrium in time
    "in_data": ("bool", ""),  # added to the forward model's data
    "phase": ("i1", ""),  # 0 = u0, 1 = bootstrap noise, 2 = exploration (pi(target)), 3 = explorer's command
    "plant_time_s": ("f8", ""),  # time the plant needed (simulated or wall seconds)
    "wall_time": ("f8", ""),  # UNIX time the row was committed
}

#: columns of ``/metrics``, one row per sample, committed together with it.
METRIC_COLUMNS: dict[str, str] = {
    "n": "i8",  # data points after this row
    "n_xc": "i8",  # integral-grid points in X~_c after training
    "train_loss": "f8",  # last value of (5.81)
    "target_estimate": "f8",  # eps_beta(x*) before applying (x units)
    "target_error": "f8",  # ||x - x*|| reached (x units)
    "learner_s": "f8",  # seconds of forward update + training + exploration
}

#: ``/samples/<PARAMETERS>`` ``(N, k)`` f8: the task parameters ``p`` of every row (schema 3, optional), written only
#: by runs of an inverse with task parameters (thesis 5.6); NaN for rows that had none.
PARAMETERS = "parameters"

#: Largest per-row extra that is stored (elements); longer ones (a trajectory) are not.
MAX_EXTRA_SIZE = 256


class Phase(IntEnum):
    """``/samples/phase``: how a row's command was chosen (the loop and the schema share it)."""

    U0 = 0  # the plant's first command
    BOOTSTRAP = 1  # pi(x*) plus antagonistic noise
    EXPLORE = 2  # pi(x*) for the explorer's target x*
    COMMAND = 3  # a command the explorer chose itself (CommandProposal)


PHASE_NAMES = {phase.value: phase.name.lower() for phase in Phase}

MIGRATIONS: dict[int, Callable[[object], None]] = {}
