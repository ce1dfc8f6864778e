"""From a spec to tasks: resolve every run's config, lay out the sweep folder, find what is done.

The sweep folder::

    <out>/spec.toml        a copy of the spec as given (for the record)
    <out>/index.json       the expanded plan: per run its name, file, axis values and resolved config
    <out>/runs/<name>.h5   one ordinary run file per run (docs/file-format.md)

Every config is resolved here, in the client, before anything runs: a bad axis field or value
is one :class:`UsageError` naming the run, and no file is written. The client also reads each
existing run file (unless another process writes it) to skip the finished ones without
starting a worker, and to refuse a file made with another config.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aiml.errors import RunFileError, UsageError
from aiml.running.sweep.spec import PlannedRun, SweepSpec
from aiml.running.sweep.task import RunTask, config_differences, mismatch_message, stored_as_resolved

INDEX_SCHEMA = "aiml-sweep"
INDEX_VERSION = 1


@dataclass(frozen=True)
class SweepFolder:
    """Paths of a sweep folder."""

    root: Path

    @property
    def spec(self) -> Path:
        return self.root / "spec.toml"

    @property
    def index(self) -> Path:
        return self.root / "index.json"

    @property
    def runs(self) -> Path:
        return self.root / "runs"

    def run_path(self, name: str) -> Path:
        return (self.runs / f"{name}.h5").absolute()


def _resolve_one(spec: SweepSpec, planned: PlannedRun) -> dict[str, Any]:
    """The resolved config of one run; a plant with ``workers`` gets the sweep's thread count there."""
    from aiml.running import registry
    from aiml.running.assemble import resolve

    raw = planned.raw
    plant = raw.setdefault("plant", {})
    try:
        plant_class = registry.load("plant", str(plant.get("name", "planar-arm")))
        if "workers" in plant_class.Config.model_fields and "workers" not in plant:
            plant["workers"] = spec.torch_threads  # a run's share of the cores; 1 = no process pool of its own
        config: dict[str, Any] = resolve(raw).as_dict()
    except UsageError as exc:
        axes = ", ".join(f"{k}={v!r}" for k, v in planned.axes.items())
        raise UsageError(f"sweep spec {str(spec.path)!r}: run {planned.name} ({axes}): {exc}") from None
    return config


def plan_tasks(spec: SweepSpec, folder: SweepFolder, budget: int | None = None) -> list[RunTask]:
    """One :class:`RunTask` per planned run (``budget`` overrides the spec's for every run)."""
    tasks = []
    for planned in spec.expand():
        config = _resolve_one(spec, planned)
        if budget is not None:
            config["run"]["budget"] = budget
        tasks.append(
            RunTask(
                name=planned.name,
                path=str(folder.run_path(planned.name)),
                config=config,
                budget=int(config["run"]["budget"]),
                evaluate=spec.evaluate,
            )
        )
    return tasks


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_layout(spec: SweepSpec, folder: SweepFolder, tasks: list[RunTask]) -> None:
    """Create the folder, copy the spec and write ``index.json`` (replaced atomically on every sweep)."""
    if folder.root.exists() and not folder.root.is_dir():
        raise UsageError(f"sweep folder {str(folder.root)!r} is a file")
    folder.runs.mkdir(parents=True, exist_ok=True)
    _write_atomically(folder.spec, spec.text)
    axes = {key: values for key, values in spec.axes.items()}
    by_name = {p.name: p for p in spec.expand()}
    index = {
        "schema": INDEX_SCHEMA,
        "version": INDEX_VERSION,
        "name": spec.name,
        "spec": folder.spec.name,
        "axes": axes,
        "fields": {key: spec.field(key) for key in spec.axes},
        "runs": [
            {
                "name": task.name,
                "file": f"runs/{task.name}.h5",
                "axes": by_name[task.name].axes,
                "budget": task.budget,
                "config": task.config,
            }
            for task in tasks
        ],
    }
    _write_atomically(folder.index, json.dumps(index, indent=2, sort_keys=False) + "\n")


def read_index(root: Path) -> dict[str, Any]:
    """The ``index.json`` of a sweep folder (:class:`UsageError` if there is none or it is not one)."""
    path = SweepFolder(root).index
    if not path.is_file():
        raise UsageError(f"{str(root)!r} is not a sweep folder (no index.json); run `aiml sweep SPEC` first")
    try:
        index: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{str(path)!r} is not readable JSON ({exc})") from None
    if index.get("schema") != INDEX_SCHEMA:
        raise UsageError(f"{str(path)!r} is not a sweep index (schema {index.get('schema')!r})")
    return index


def state_of(task: RunTask) -> str:
    """``new``, ``done`` (nothing to do), ``partial`` or ``busy`` (another process writes it).

    Raises :class:`UsageError` for a run file made with another config than the plan's.
    """
    from aiml.store.runfile import RunFile

    path = Path(task.path)
    if not path.exists():
        return "new"
    if RunFile.is_being_written(path):
        return "busy"
    try:
        with RunFile.open(path) as run:
            stored, n_rows = run.config, run.n_rows
            checkpoints, evaluations = run.checkpoints(), run.evaluations()
    except RunFileError:
        return "partial"  # damaged: the worker's resume says what is wrong
    differences = config_differences(stored_as_resolved(stored), task.config)
    if differences:
        raise UsageError(mismatch_message(path, differences))
    complete = n_rows >= task.budget and bool(checkpoints) and checkpoints[-1] == n_rows
    evaluated = not task.evaluate or any(name.endswith(f"@{n_rows}") for name in evaluations)
    return "done" if complete and evaluated else "partial"


def rows_of(task: RunTask) -> int:
    """Rows a run file holds now (0 if none or unreadable), for the progress display's start."""
    from aiml.store.runfile import RunFile

    path = Path(task.path)
    if not path.exists() or RunFile.is_being_written(path):
        return 0
    try:
        with RunFile.open(path) as run:
            return run.n_rows
    except RunFileError:
        return 0
