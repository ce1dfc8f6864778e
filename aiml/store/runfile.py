"""One HDF5 file per run: samples, metrics, checkpoints, evaluations, the resolved config.

Crash safety (measured with 20 SIGKILLs per write mode, docs/file-format.md): every appended row is
followed by ``flush()``, and the committed row count (root attribute of the group) is
written last, so a kill loses at most the row in flight. Checkpoints are never written in
place: a new group ``/checkpoints/.tmp-<n>`` is filled, flushed, moved to
``/checkpoints/<n>`` and only then marked ``complete``; stale temporaries are removed on
open. The writer keeps the file longer than any end of file a flush records
(:func:`aiml.store.filesystem.keep_headroom`), so a kill mid-flush cannot leave it "truncated"
for HDF5. HDF5's default file-space strategy is
used: persistent free-space tracking (``fs_persist``, in files created before 2026-12-20)
adds a superblock message that such a kill could leave undecodable ("invalid file
space strategy", seen once in a killed Dask sweep). Nothing is pickled: states are arrays and JSON.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from aiml.errors import RunFileError, StorageFullError
from aiml.store import filesystem
from aiml.store.checkpoints import CHECKPOINTS, TMP_PREFIX, CheckpointStore
from aiml.store.filesystem import fsync_path
from aiml.store.results import ResultGroups
from aiml.store.schema import (
    MAX_EXTRA_SIZE,
    METRIC_COLUMNS,
    PARAMETERS,
    SAMPLE_COLUMNS,
    SCHEMA_NAME,
    SCHEMA_VERSION,
)

__all__ = ["CHECKPOINTS", "CHECKPOINT_RESERVE_FACTOR", "MIN_FREE_BYTES", "TMP_PREFIX", "RunFile", "fsync_path"]

#: Free disk space below which no further point is written (bytes; see :meth:`RunFile.check_free_space`).
MIN_FREE_BYTES = 8 * 2**20
#: The reserve is also at least this many times the bytes of the latest checkpoint.
CHECKPOINT_RESERVE_FACTOR = 4


class RunFile(CheckpointStore, ResultGroups):
    """Reader and single writer of a run file. Use as a context manager.

    The checkpoints are in :class:`~aiml.store.checkpoints.CheckpointStore`, the evaluations and
    experiments in :class:`~aiml.store.results.ResultGroups`, the locking and path checks in
    :mod:`aiml.store.filesystem` (exposed here as static methods); this class keeps opening, creating,
    the metadata, the free-space guard and the rows.
    """

    check_creatable = staticmethod(filesystem.check_creatable)
    is_being_written = staticmethod(filesystem.is_being_written)
    _lock_for_writing = staticmethod(filesystem.lock_for_writing)
    _unlock = staticmethod(filesystem.unlock)
    _open_reader = staticmethod(filesystem.open_reader)

    def __init__(self, handle: h5py.File, path: Path, lock_fd: int | None = None) -> None:
        self.h5 = handle
        self.path = path
        self._lock_fd = lock_fd  # the writer's POSIX lock on the file (None for readers)
        self._checkpoint_bytes = 0

    # ------------------------------------------------------------------ open/create
    @classmethod
    def create(cls, path: str | Path, config: Mapping[str, Any], meta: Mapping[str, Any], m: int, d: int) -> RunFile:
        """A new run file; refuses to overwrite an existing one.

        The file is written complete under a temporary name in the same folder and then linked to
        ``path`` (which fails if ``path`` appeared meanwhile): a kill at any moment leaves either no
        run file or a complete empty one, never a half-created file that blocks ``--out`` and resume.
        """
        p = Path(path)
        cls.check_creatable(p)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.name}.creating-{os.getpid()}")
        try:
            try:
                with h5py.File(tmp, "w", locking=False) as h5:  # HDF5's default file-space strategy (module docstring)
                    cls._layout(h5, config, meta, m, d)
            except OSError as exc:
                if exc.errno == errno.ENOSPC or "No space left" in str(exc):
                    raise StorageFullError(f"cannot create {str(p)!r}: no space left on its disk") from None
                raise RunFileError(f"cannot create {str(p)!r} ({exc})") from None
            try:
                os.link(tmp, p)
            except FileExistsError:
                raise RunFileError(f"run file {str(p)!r} already exists; use `aiml resume` or another --out") from None
        finally:
            tmp.unlink(missing_ok=True)
        return cls.open(p, writable=True)

    @staticmethod
    def _layout(h5: h5py.File, config: Mapping[str, Any], meta: Mapping[str, Any], m: int, d: int) -> None:
        """The groups, datasets and attributes of an empty run (schema in :mod:`aiml.store.schema`)."""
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
            samples.create_dataset(
                name, shape=(0, *dims[dim]), maxshape=(None, *dims[dim]), dtype=dtype, chunks=(256, *dims[dim])
            )
        samples.attrs["committed"] = 0
        metrics = h5.create_group("metrics")
        metrics.attrs["committed"] = 0
        for name, dtype in METRIC_COLUMNS.items():
            metrics.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(256,))
        h5.create_group(CHECKPOINTS)
        h5.create_group("evaluations")

    @classmethod
    def open(cls, path: str | Path, writable: bool = False) -> RunFile:
        """Open an existing run file after checking its schema and version.

        Locking: the one writer holds an exclusive record lock on the file
        (:func:`aiml.store.filesystem.exclusive_lock`) and opens it with HDF5's own file locking off; readers
        take no lock. So any HDF5 reader (h5py's defaults, HDFView) can look at a running run, while a second
        writer is refused.
        """
        p = Path(path)
        if not p.is_file():
            raise RunFileError(f"run file {str(p)!r} does not exist")
        lock_fd = cls._lock_for_writing(p) if writable else None
        try:
            h5 = h5py.File(p, "r+", locking=False) if writable else cls._open_reader(p)
        except OSError as exc:
            cls._unlock(lock_fd)
            raise RunFileError(
                f"run file {str(p)!r} is not a readable HDF5 file (truncated or damaged?): {exc}"
            ) from exc
        try:
            cls._check_schema(h5, p)
        except BaseException:
            h5.close()
            cls._unlock(lock_fd)
            raise
        run = cls(h5, p, lock_fd)
        if writable:
            run._remove_stale_temporaries()
        return run

    @staticmethod
    def _check_schema(h5: h5py.File, p: Path) -> None:
        schema, version = h5.attrs.get("schema"), h5.attrs.get("schema_version")
        if schema != SCHEMA_NAME:
            raise RunFileError(f"{str(p)!r} is not an aiml run file (schema {schema!r}, expected {SCHEMA_NAME!r})")
        try:
            number = int(version)
        except (TypeError, ValueError):
            raise RunFileError(f"{str(p)!r}: schema_version {version!r} is not a version number") from None
        if number > SCHEMA_VERSION:
            raise RunFileError(
                f"{str(p)!r} has schema version {number}, newer than this aiml supports ({SCHEMA_VERSION}); "
                "upgrade aiml to read it"
            )

    def _flush(self) -> None:
        """``h5.flush()``, the writer's file first kept longer than any end of file the flush records."""
        if self._lock_fd is not None:
            filesystem.keep_headroom(self._lock_fd, self.h5.id.get_filesize())
        self.h5.flush()

    def close(self) -> None:
        if self.h5.id.valid:
            self._flush()
            if self._lock_fd is not None:
                filesystem.drop_headroom(self._lock_fd, self.h5.id.get_filesize())
            self.h5.close()
        self._unlock(self._lock_fd)
        self._lock_fd = None

    def __enter__(self) -> RunFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ metadata
    @property
    def config(self) -> dict[str, Any]:
        try:
            config = json.loads(self.h5.attrs["config"])
        except (KeyError, TypeError, ValueError) as exc:
            raise RunFileError(f"{str(self.path)!r}: the stored config is not readable JSON ({exc})") from None
        if not isinstance(config, dict) or not isinstance(config.get("run"), dict):
            raise RunFileError(f"{str(self.path)!r}: the stored config is not a run config (no [run] table)")
        return config

    def set_config(self, config: Mapping[str, Any]) -> None:
        """Replace the stored config (only the budget changes, when a run is resumed to a new one)."""
        self.h5.attrs["config"] = json.dumps(config, sort_keys=True)
        self._flush()

    @property
    def meta(self) -> dict[str, Any]:
        meta: dict[str, Any] = json.loads(self.h5.attrs["meta"])
        return meta

    @property
    def status(self) -> str:
        return str(self.h5.attrs["status"])

    def set_status(self, status: str) -> None:
        self.h5.attrs["status"] = status
        self._flush()

    def set_meta(self, key: str, value: Any) -> None:
        meta = self.meta
        meta[key] = value
        self.h5.attrs["meta"] = json.dumps(meta, sort_keys=True)
        self._flush()

    # ------------------------------------------------------------------ free space
    def required_free_bytes(self) -> int:
        """Free space needed before the next point: ``MIN_FREE_BYTES`` or a few checkpoints' worth."""
        return max(MIN_FREE_BYTES, CHECKPOINT_RESERVE_FACTOR * self._checkpoint_bytes)

    def check_free_space(self) -> None:
        """Raise :class:`StorageFullError` unless the disk holding the file has room for the next point.

        HDF5 does not survive running out of space mid-write (the file's metadata is left
        inconsistent, committed rows included), so the loop stops *before* writing a point it
        might not be able to finish; the file stays complete and resumable once space is freed.
        """
        free = shutil.disk_usage(self.path.resolve().parent).free
        need = self.required_free_bytes()
        if free < need:
            raise StorageFullError(
                f"only {free / 2**20:.1f} MiB free on the disk holding {str(self.path)!r}, below the "
                f"{need / 2**20:.1f} MiB the next point may need; stopped before writing it, the run keeps its "
                f"{self.n_rows} committed rows: free space, then `aiml resume {self.path}`"
            )

    # ------------------------------------------------------------------ rows
    @property
    def n_rows(self) -> int:
        return int(self.h5["samples"].attrs["committed"])

    def append_sample(
        self,
        sample: Mapping[str, Any],
        extras: Mapping[str, Any] | None = None,
        parameters: np.ndarray | None = None,
    ) -> None:
        """Append one sample row and commit it (flush, then the row count, then flush).

        ``extras``: the plant's :attr:`Outcome.extras`; numeric values of a fixed shape are stored
        in ``/samples/extras/<name>`` (schema version 3), others are skipped.
        ``parameters``: the row's task parameters ``p`` ``(k,)`` (an inverse with task parameters,
        thesis 5.6), stored in ``/samples/parameters``; ``None`` (a plain inverse) writes nothing.
        """
        n = self.n_rows
        self._write_extras(n, extras or {})
        if parameters is not None:
            self._write_parameters(n, np.asarray(parameters, dtype=np.float64).reshape(-1))
        self._write_row("samples", SAMPLE_COLUMNS, n, sample)
        self.h5["samples"].attrs["committed"] = n + 1
        self._flush()

    @property
    def n_metrics(self) -> int:
        return int(self.h5["metrics"].attrs.get("committed", 0))

    def append_metrics(self, metrics: Mapping[str, Any]) -> None:
        """Append the metrics row of the latest learner update (committed like samples)."""
        n = self.n_metrics
        self._write_row("metrics", METRIC_COLUMNS, n, metrics)
        self.h5["metrics"].attrs["committed"] = n + 1
        self._flush()

    def _write_extras(self, n: int, extras: Mapping[str, Any]) -> None:
        if not extras or int(self.h5.attrs["schema_version"]) < 3:  # an older file keeps its layout
            return
        group = self.h5["samples"].require_group("extras")
        for name, value in extras.items():
            array = np.asarray(value)
            if array.dtype.kind not in "biuf" or array.size > MAX_EXTRA_SIZE or "/" in name:
                continue
            if name not in group:
                fill = np.nan if array.dtype.kind == "f" else 0
                group.create_dataset(
                    name,
                    shape=(n + 1, *array.shape),
                    maxshape=(None, *array.shape),
                    dtype=array.dtype,
                    chunks=(256, *array.shape),
                    fillvalue=fill,
                )
            ds = group[name]
            if ds.shape[1:] != array.shape:
                continue  # another shape than in earlier rows: not stored
            if ds.shape[0] < n + 1:
                ds.resize(max(n + 1, 2 * ds.shape[0]), axis=0)
            ds[n] = array
        for ds in group.values():  # rows without a value read as the fill value
            if ds.shape[0] < n + 1:
                ds.resize(max(n + 1, 2 * ds.shape[0]), axis=0)

    def _write_parameters(self, n: int, p: np.ndarray) -> None:
        samples = self.h5["samples"]
        if PARAMETERS not in samples:
            samples.create_dataset(
                PARAMETERS,
                shape=(n + 1, p.size),
                maxshape=(None, p.size),
                dtype="f8",
                chunks=(256, p.size),
                fillvalue=np.nan,
            )
        ds = samples[PARAMETERS]
        if ds.shape[1] != p.size:
            raise RunFileError(f"{str(self.path)!r}: rows hold {ds.shape[1]} task parameters, got {p.size}")
        if ds.shape[0] < n + 1:
            ds.resize(max(n + 1, 2 * ds.shape[0]), axis=0)
        ds[n] = p

    def parameters(self) -> np.ndarray | None:
        """The task parameters ``p`` of every committed row ``(n_rows, k)``, or ``None`` (a plain inverse's run)."""
        if PARAMETERS not in self.h5["samples"]:
            return None
        values: np.ndarray = self.h5["samples"][PARAMETERS][: self.n_rows]
        return values

    def extras(self) -> dict[str, np.ndarray]:
        """The stored per-row extras ``{name: (n_rows, ...)}`` (empty for files without them)."""
        if "extras" not in self.h5["samples"]:
            return {}
        n = self.n_rows
        out = {}
        for name, ds in self.h5["samples"]["extras"].items():
            values = ds[:n]
            if len(values) < n:  # trailing rows that reported no extras at all
                pad = np.full((n - len(values), *ds.shape[1:]), ds.fillvalue, dtype=ds.dtype)
                values = np.concatenate([values, pad])
            out[name] = values
        return out

    def _write_row(self, group: str, columns: Mapping[str, Any], n: int, row: Mapping[str, Any]) -> None:
        for name in columns:
            ds = self.h5[group][name]
            if ds.shape[0] < n + 1:
                ds.resize(max(n + 1, 2 * ds.shape[0]), axis=0)  # grow geometrically; rows past n are not committed
            ds[n] = row[name]
        self._flush()

    def truncate(self, n: int) -> None:
        """Forget rows after the first ``n`` (resume from an earlier point)."""
        datasets = [*self.h5["samples"].values(), *self.h5["metrics"].values()]
        if "extras" in self.h5["samples"]:
            datasets += list(self.h5["samples"]["extras"].values())
        datasets = [ds for ds in datasets if isinstance(ds, h5py.Dataset)]
        for ds in datasets:
            if isinstance(ds, h5py.Dataset) and ds.shape[0] > n:
                ds.resize(n, axis=0)
        self.h5["samples"].attrs["committed"] = min(n, self.n_rows)
        self.h5["metrics"].attrs["committed"] = min(n, self.n_metrics)
        self._flush()

    def truncate_metrics(self, n: int) -> None:
        """Forget metrics rows after the first ``n`` (they are recomputed when rows are replayed)."""
        self.h5["metrics"].attrs["committed"] = min(n, self.n_metrics)
        self._flush()

    def samples(self) -> dict[str, np.ndarray]:
        """The committed rows by column; with ``"parameters"`` ``(n, k)`` when the run stores task parameters."""
        n = self.n_rows
        rows = {name: self.h5["samples"][name][:n] for name in SAMPLE_COLUMNS}
        parameters = self.parameters()
        if parameters is not None:
            rows["parameters"] = parameters
        return rows

    def metrics(self) -> dict[str, np.ndarray]:
        n = self.n_metrics
        return {name: self.h5["metrics"][name][:n] for name in METRIC_COLUMNS}

    # ------------------------------------------------------------------ checkpoints
