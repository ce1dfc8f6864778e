"""One HDF5 file per run: samples, metrics, checkpoints, evaluations, the resolved config.

Crash safety (measured in design.md with 20 SIGKILLs per mode): every appended row is
followed by ``flush()``, and the committed row count (root attribute of the group) is
written last, so a kill loses at most the row in flight. Checkpoints are never written in
place: a new group ``/checkpoints/.tmp-<n>`` is filled, flushed, moved to
``/checkpoints/<n>`` and only then marked ``complete``; stale temporaries are removed on
open. Free space is tracked persistently (``fs_persist``) so deleting old checkpoints
keeps the file small across resumes. Nothing is pickled: states are arrays and JSON.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from aiml.errors import RunFileError
from aiml.store.schema import METRIC_COLUMNS, SAMPLE_COLUMNS, SCHEMA_NAME, SCHEMA_VERSION

CHECKPOINTS = "checkpoints"
TMP_PREFIX = ".tmp-"


def _ckpt_name(n: int) -> str:
    return f"{n:08d}"


class RunFile:
    """Reader and single writer of a run file. Use as a context manager."""

    def __init__(self, handle: h5py.File, path: Path) -> None:
        self.h5 = handle
        self.path = path

    # ------------------------------------------------------------------ open/create
    @classmethod
    def create(cls, path: str | Path, config: Mapping[str, Any], meta: Mapping[str, Any], m: int, d: int) -> RunFile:
        """A new run file; refuses to overwrite an existing one."""
        p = Path(path)
        if p.exists():
            raise RunFileError(f"run file {str(p)!r} already exists; use `aiml resume` or another --out")
        p.parent.mkdir(parents=True, exist_ok=True)
        h5 = h5py.File(p, "w-", fs_strategy="fsm", fs_persist=True, fs_threshold=1)
        h5.attrs["schema"] = SCHEMA_NAME
        h5.attrs["schema_version"] = SCHEMA_VERSION
        h5.attrs["created"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        h5.attrs["config"] = json.dumps(config, sort_keys=True)
        h5.attrs["meta"] = json.dumps(meta, sort_keys=True)
        h5.attrs["status"] = "running"
        h5.attrs["m"], h5.attrs["d"] = m, d
        dims = {"m": (m,), "d": (d,), "": ()}
        samples = h5.create_group("samples")
        for name, (dtype, dim) in SAMPLE_COLUMNS.items():
            samples.create_dataset(name, shape=(0, *dims[dim]), maxshape=(None, *dims[dim]), dtype=dtype,
                                   chunks=(256, *dims[dim]))
        samples.attrs["committed"] = 0
        metrics = h5.create_group("metrics")
        metrics.attrs["committed"] = 0
        for name, dtype in METRIC_COLUMNS.items():
            metrics.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(256,))
        h5.create_group(CHECKPOINTS)
        h5.create_group("evaluations")
        h5.flush()
        return cls(h5, p)

    @classmethod
    def open(cls, path: str | Path, writable: bool = False) -> RunFile:
        """Open an existing run file after checking its schema and version."""
        p = Path(path)
        if not p.is_file():
            raise RunFileError(f"run file {str(p)!r} does not exist")
        try:
            # readers do not take the lock, so a running exploration can be inspected; writers do
            h5 = h5py.File(p, "r+") if writable else cls._open_reader(p)
        except OSError as exc:
            if "lock" in str(exc):
                raise RunFileError(f"run file {str(p)!r} is open for writing by another process "
                                   "(a running `aiml explore`?)") from exc
            raise RunFileError(f"run file {str(p)!r} is not a readable HDF5 file: {exc}") from exc
        schema, version = h5.attrs.get("schema"), h5.attrs.get("schema_version")
        if schema != SCHEMA_NAME:
            h5.close()
            raise RunFileError(f"{str(p)!r} is not an aiml run file (schema {schema!r}, expected {SCHEMA_NAME!r})")
        if int(version) > SCHEMA_VERSION:
            h5.close()
            raise RunFileError(
                f"{str(p)!r} has schema version {int(version)}, newer than this aiml supports ({SCHEMA_VERSION}); "
                "upgrade aiml to read it"
            )
        run = cls(h5, p)
        if writable:
            run._remove_stale_temporaries()
        return run

    @staticmethod
    def _open_reader(path: Path) -> h5py.File:
        try:
            return h5py.File(path, "r", locking=False)
        except OSError as exc:  # already open in this process with locking: HDF5 wants the same flags
            if "flag values don't match" not in str(exc):
                raise
            return h5py.File(path, "r")

    def close(self) -> None:
        if self.h5.id.valid:
            self.h5.flush()
            self.h5.close()

    def __enter__(self) -> RunFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ metadata
    @property
    def config(self) -> dict[str, Any]:
        return json.loads(self.h5.attrs["config"])

    def set_config(self, config: Mapping[str, Any]) -> None:
        """Replace the stored config (only the budget changes, when a run is resumed to a new one)."""
        self.h5.attrs["config"] = json.dumps(config, sort_keys=True)
        self.h5.flush()

    @property
    def meta(self) -> dict[str, Any]:
        return json.loads(self.h5.attrs["meta"])

    @property
    def status(self) -> str:
        return str(self.h5.attrs["status"])

    def set_status(self, status: str) -> None:
        self.h5.attrs["status"] = status
        self.h5.flush()

    def set_meta(self, key: str, value: Any) -> None:
        meta = self.meta
        meta[key] = value
        self.h5.attrs["meta"] = json.dumps(meta, sort_keys=True)
        self.h5.flush()

    # ------------------------------------------------------------------ rows
    @property
    def n_rows(self) -> int:
        return int(self.h5["samples"].attrs["committed"])

    def append_sample(self, sample: Mapping[str, Any]) -> None:
        """Append one sample row and commit it (flush, then the row count, then flush)."""
        n = self.n_rows
        self._write_row("samples", SAMPLE_COLUMNS, n, sample)
        self.h5["samples"].attrs["committed"] = n + 1
        self.h5.flush()

    @property
    def n_metrics(self) -> int:
        return int(self.h5["metrics"].attrs.get("committed", 0))

    def append_metrics(self, metrics: Mapping[str, Any]) -> None:
        """Append the metrics row of the latest learner update (committed like samples)."""
        n = self.n_metrics
        self._write_row("metrics", METRIC_COLUMNS, n, metrics)
        self.h5["metrics"].attrs["committed"] = n + 1
        self.h5.flush()

    def _write_row(self, group: str, columns: Mapping[str, Any], n: int, row: Mapping[str, Any]) -> None:
        for name in columns:
            ds = self.h5[group][name]
            if ds.shape[0] < n + 1:
                ds.resize(max(n + 1, 2 * ds.shape[0]), axis=0)  # grow geometrically; rows past n are not committed
            ds[n] = row[name]
        self.h5.flush()

    def truncate(self, n: int) -> None:
        """Forget rows after the first ``n`` (resume from an earlier point)."""
        for group in ("samples", "metrics"):
            for ds in self.h5[group].values():
                if ds.shape[0] > n:
                    ds.resize(n, axis=0)
        self.h5["samples"].attrs["committed"] = min(n, self.n_rows)
        self.h5["metrics"].attrs["committed"] = min(n, self.n_metrics)
        self.h5.flush()

    def truncate_metrics(self, n: int) -> None:
        """Forget metrics rows after the first ``n`` (they are recomputed when rows are replayed)."""
        self.h5["metrics"].attrs["committed"] = min(n, self.n_metrics)
        self.h5.flush()

    def samples(self) -> dict[str, np.ndarray]:
        n = self.n_rows
        return {name: self.h5["samples"][name][:n] for name in SAMPLE_COLUMNS}

    def metrics(self) -> dict[str, np.ndarray]:
        n = self.n_metrics
        return {name: self.h5["metrics"][name][:n] for name in METRIC_COLUMNS}

    # ------------------------------------------------------------------ checkpoints
    def _remove_stale_temporaries(self) -> None:
        group = self.h5[CHECKPOINTS]
        for name in [k for k in group if k.startswith(TMP_PREFIX) or not group[k].attrs.get("complete", False)]:
            del group[name]
        self.h5.flush()

    def checkpoints(self) -> list[int]:
        """Numbers of data rows of every complete checkpoint, ascending."""
        group = self.h5[CHECKPOINTS]
        return sorted(int(k) for k in group if not k.startswith(TMP_PREFIX) and group[k].attrs.get("complete", False))

    def write_checkpoint(self, n: int, states: Mapping[str, Mapping[str, np.ndarray]], extra: Mapping[str, Any],
                         keep: set[int] | None = None) -> None:
        """Store the learner state after ``n`` rows; then delete checkpoints not in ``keep``."""
        group = self.h5[CHECKPOINTS]
        tmp = TMP_PREFIX + _ckpt_name(n)
        if tmp in group:
            del group[tmp]
        g = group.create_group(tmp)
        for part, state in states.items():
            sub = g.create_group(part)
            for key, value in state.items():
                sub.create_dataset(key, data=np.asarray(value))
        g.attrs["n"] = n
        g.attrs["extra"] = json.dumps(extra, sort_keys=True)
        self.h5.flush()
        final = _ckpt_name(n)
        if final in group:
            del group[final]
        group.move(tmp, final)
        group[final].attrs["complete"] = True
        self.h5.flush()
        if keep is not None:
            for old in self.checkpoints():
                if old != n and old not in keep:
                    del group[_ckpt_name(old)]
            self.h5.flush()

    def read_checkpoint(self, n: int) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
        g = self.h5[CHECKPOINTS][_ckpt_name(n)]
        states = {part: {key: np.asarray(ds[()]) for key, ds in sub.items()} for part, sub in g.items()}
        return states, json.loads(g.attrs["extra"])

    # ------------------------------------------------------------------ evaluations
    def plant_diagnostics(self) -> dict[str, float]:
        """The plant's counters (``ReportsDiagnostics``) as of the latest checkpoint; empty if it keeps none."""
        ckpts = self.checkpoints()
        if not ckpts:
            return {}
        _, extra = self.read_checkpoint(ckpts[-1])
        return dict(extra.get("plant_diagnostics", {}))

    def write_evaluation(self, name: str, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None:
        """Store (or replace, atomically) evaluation ``name`` under ``evaluations/<name>``."""
        self._write_group(self.h5["evaluations"], name, arrays, attrs)

    def _write_group(self, parent: h5py.Group, name: str, arrays: Mapping[str, np.ndarray],
                     attrs: Mapping[str, Any]) -> None:
        """Build ``parent/.tmp-<name>``, flush, then move it to ``name``: a kill leaves the old group or the new one."""
        tmp = TMP_PREFIX + name
        if tmp in parent:
            del parent[tmp]
        g = parent.create_group(tmp)
        for key, value in arrays.items():
            g.create_dataset(key, data=np.asarray(value))
        for key, value in attrs.items():
            g.attrs[key] = json.dumps(value) if isinstance(value, dict | list | tuple) else value
        self.h5.flush()
        if name in parent:
            del parent[name]
        parent.move(tmp, name)
        self.h5.flush()

    def evaluations(self) -> list[str]:
        return sorted(k for k in self.h5["evaluations"] if not k.startswith(TMP_PREFIX))

    def write_experiment(self, name: str, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None:
        """Store (or replace, atomically) the results of experiment ``name`` under ``experiments/<name>``.

        Keys of ``arrays`` may contain ``/`` for sub-groups (one per trajectory, say); dict and list
        attributes are stored as JSON.
        """
        self._write_group(self.h5.require_group("experiments"), name, arrays, attrs)

    def experiments(self) -> list[str]:
        """Names of the stored experiments (``experiments/`` is absent in files that never ran one)."""
        if "experiments" not in self.h5:
            return []
        return sorted(k for k in self.h5["experiments"] if not k.startswith(TMP_PREFIX))

    def read_experiment(self, name: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Arrays (keys with ``/`` for sub-groups) and attributes of experiment ``name``."""
        group = self.h5["experiments"][name]
        arrays: dict[str, np.ndarray] = {}
        group.visititems(lambda key, obj: arrays.__setitem__(key, obj[()]) if isinstance(obj, h5py.Dataset) else None)
        attrs = {}
        for key, value in group.attrs.items():
            try:
                attrs[key] = json.loads(value) if isinstance(value, str) else value
            except json.JSONDecodeError:
                attrs[key] = value
        return arrays, attrs

    def evaluation_summary(self, name: str) -> dict[str, Any]:
        """The summary statistics stored with evaluation ``name`` (see :func:`aiml.evaluate.summarise`)."""
        return json.loads(self.h5["evaluations"][name].attrs["summary"])

    def read_evaluation(self, name: str) -> dict[str, np.ndarray]:
        """The per-target arrays of evaluation ``name``: targets, u, reached, error, estimate, ..."""
        group = self.h5["evaluations"][name]
        return {key: group[key][()] for key in group}


def fsync_path(path: Path) -> None:
    """Force a file's contents to disk (used before reporting a run as finished)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
