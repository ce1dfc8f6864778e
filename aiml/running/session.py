"""Starting, resuming and reopening runs: config -> plugins -> learner <-> run file.

This is the one place that connects :mod:`aiml.running.assemble`, :mod:`aiml.running.loop` and
:mod:`aiml.store`; the CLI and library users call these functions.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from aiml import __version__
from aiml.errors import RunFileError, UsageError
from aiml.method.learner import ActiveLearner
from aiml.protocols import HasConnectionOptions
from aiml.running import registry
from aiml.running.assemble import Plugins, Resolved, build, resolve
from aiml.running.config import PLUGIN_SECTIONS
from aiml.running.loop import Callback, LoopResult, StopFlag, run_loop, torch_threads
from aiml.store.runfile import RunFile

RUNS_DIR = Path("runs")


def _version(dist: str) -> str:
    try:
        return version(dist)
    except PackageNotFoundError:
        return "not installed"


def versions(resolved: Resolved) -> dict[str, Any]:
    """Versions of Python, the core libraries and each selected plugin's distribution."""
    libs = {name: _version(name) for name in ("numpy", "scipy", "torch", "h5py", "pydantic")}
    plugins = {}
    for role in PLUGIN_SECTIONS:
        info = registry.resolve(role, resolved.config.plugin_name(role))
        plugins[role] = {
            "name": info.name,
            "target": info.target,
            "distribution": info.distribution,
            "version": info.version,
        }
    return {"aiml": __version__, "python": platform.python_version(), "libraries": libs, "plugins": plugins}


def default_run_path(plant_name: str, runs_dir: Path = RUNS_DIR) -> Path:
    """``runs/<plant>-<YYYYmmdd-HHMMSS>.h5`` (a suffix is added if that exists)."""
    stem = f"{plant_name.replace(':', '_').replace('/', '_')}-{time.strftime('%Y%m%d-%H%M%S')}"
    path = runs_dir / f"{stem}.h5"
    k = 1
    while path.exists():
        path = runs_dir / f"{stem}-{k}.h5"
        k += 1
    return path


def latest_run(runs_dir: Path = RUNS_DIR) -> Path:
    """The most recently modified run file under ``runs_dir``."""
    files = sorted(runs_dir.glob("*.h5"), key=lambda p: p.stat().st_mtime) if runs_dir.is_dir() else []
    if not files:
        raise RunFileError(f"no run file given and none found under {str(runs_dir)!r}/; run `aiml explore` first")
    return files[-1]


@dataclass
class Session:
    """An open run: its file, plugins and learner (restored to the latest checkpoint)."""

    store: RunFile
    resolved: Resolved
    plugins: Plugins
    learner: ActiveLearner
    pending_rows: dict[str, Any] | None = None  # rows beyond the checkpoint, to replay

    def close(self) -> None:
        self.plugins.plant.close()
        self.store.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def create(resolved: Resolved, out: Path) -> Session:
    """Build the plugins and a new run file for ``resolved``."""
    cfg = resolved.config
    torch_threads(cfg.run.torch_threads)
    plugins = build(resolved)
    meta = {
        "versions": versions(resolved),
        "problem": {
            "limits": plugins.problem.limits.to_dict(),
            "bounding_box": plugins.problem.bounding_box.to_dict(),
            "x_units": plugins.problem.x_units,
        },
    }
    try:
        # the learner checks the plugins' capabilities against the settings: refused settings leave no file
        learner = ActiveLearner(plugins, cfg.method, cfg.run.device)
        store = RunFile.create(out, resolved.as_dict(), meta, plugins.problem.m, plugins.problem.d)
    except Exception:
        plugins.plant.close()
        raise
    return Session(store, resolved, plugins, learner)


def connection_overrides(raw: dict[str, Any], overrides: Mapping[str, Any]) -> list[str]:
    """Apply ``overrides`` (plant field -> value) to the stored config ``raw``; return what changed.

    Only fields the plant class declares in ``connection_options``
    (:class:`~aiml.protocols.HasConnectionOptions`) may change: they say how to reach the plant,
    not what an experiment is. Anything else raises :class:`UsageError` naming what is allowed.
    """
    name = raw.get("plant", {}).get("name")
    plant_class = registry.load("plant", str(name))
    allowed: list[str] = sorted(plant_class.connection_options) if isinstance(plant_class, HasConnectionOptions) else []
    changed = []
    for key, value in overrides.items():
        if key not in allowed:
            hint = f"allowed: {', '.join('plant.' + k for k in allowed)}" if allowed else f"{name} declares none"
            raise UsageError(
                f"plant.{key} is part of the run's experiment and cannot change when it is continued; "
                f"only connection options may ({hint})"
            )
        if raw["plant"].get(key) != value:
            raw["plant"][key] = value
            changed.append(key)
    return changed


def reopen(
    path: Path,
    writable: bool,
    budget: int | None = None,
    at: int | None = None,
    plant_overrides: Mapping[str, Any] | None = None,
) -> Session:
    """Open a run file and restore the learner from its latest complete checkpoint (or the one ``at`` n rows).

    ``plant_overrides`` changes connection options of the plant (see :func:`connection_overrides`);
    a writable session stores the changed config, so the next resume uses the new values.
    """
    store = RunFile.open(path, writable=writable)
    try:
        raw = store.config
        changed = connection_overrides(raw, plant_overrides) if plant_overrides else []
        if budget is not None:
            if budget < store.n_rows:
                raise UsageError(
                    f"--budget {budget} is below the {store.n_rows} points {str(path)!r} already "
                    "holds; give the new total number of points"
                )
            raw["run"]["budget"] = budget
        resolved = resolve(raw, apply_plant_defaults=False)
        torch_threads(resolved.config.run.torch_threads)
        plugins = build(resolved)
        learner = ActiveLearner(plugins, resolved.config.method, resolved.config.run.device)
        rows = store.samples()
        checkpoints = store.checkpoints()
        if at is not None and at not in checkpoints:
            raise RunFileError(f"{str(path)!r} keeps no checkpoint at {at} points; it has {checkpoints}")
        if checkpoints:
            states, extra = store.read_checkpoint(at if at is not None else checkpoints[-1])
            learner.restore(states, extra, rows)
        pending = rows if len(rows["u"]) > learner.n_rows else None
        if writable:
            store.truncate_metrics(learner.n_rows)
            if changed:
                store.set_config(resolved.as_dict())
    except Exception:
        store.close()
        raise
    return Session(store, resolved, plugins, learner, pending)


def explore(session: Session, callbacks: Sequence[Callback] = (), stop: StopFlag | None = None) -> LoopResult:
    """Run (or continue) the loop of an open session up to its budget."""
    cfg = session.resolved.config
    session.store.set_status("running")
    if cfg.run.budget != session.store.config["run"]["budget"]:
        session.store.set_config(session.resolved.as_dict())
    try:
        result = run_loop(
            session.learner,
            session.plugins.plant.apply,
            session.store,
            cfg.run.budget,
            cfg.run.snapshot_every,
            callbacks,
            stop,
            replay=session.pending_rows,
            batch=cfg.run.batch,
            boundaries=(cfg.run.eval_every,),
        )
    except BaseException:  # a plant or link fault, a second Ctrl-C: what is committed stays valid
        session.store.set_status("interrupted")
        raise
    session.pending_rows = None
    session.store.set_status("interrupted" if result.stopped_early else "complete")
    return result
