"""Evaluations and experiments in the run file: groups of arrays and attributes, replaced atomically.

An evaluation (``/evaluations/<name>``) or experiment (``/experiments/<name>``) is built as a temporary
sibling group, flushed and then moved over the old one, so a kill leaves the old results or the new ones.
The code is a mixin of :class:`~aiml.store.runfile.RunFile` (:class:`ResultGroups`), kept apart from the
rows and checkpoints so that reading and writing results is in one place.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import Any

import h5py
import numpy as np

from aiml.store.checkpoints import TMP_PREFIX


class ResultGroups:
    """The evaluations and experiments of a run file (a mixin of :class:`~aiml.store.runfile.RunFile`)."""

    h5: h5py.File
    _flush: Callable[[], None]  # RunFile._flush: h5.flush() with the writer's headroom kept

    def write_evaluation(self, name: str, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None:
        """Store (or replace, atomically) evaluation ``name`` under ``evaluations/<name>``."""
        self._write_group(self.h5["evaluations"], name, arrays, attrs)

    def _write_group(
        self, parent: h5py.Group, name: str, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]
    ) -> None:
        """Build ``parent/.tmp-<name>``, flush, then move it to ``name``: a kill leaves the old group or the new one."""
        tmp = TMP_PREFIX + name
        if tmp in parent:
            del parent[tmp]
        g = parent.create_group(tmp)
        for key, value in arrays.items():
            g.create_dataset(key, data=np.asarray(value))
        for key, value in attrs.items():
            g.attrs[key] = json.dumps(value) if isinstance(value, dict | list | tuple) else value
        self._flush()
        if name in parent:
            del parent[name]
        parent.move(tmp, name)
        self._flush()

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
        """The summary statistics stored with evaluation ``name`` (see :func:`aiml.analysis.evaluate.summarise`)."""
        summary: dict[str, Any] = json.loads(self.h5["evaluations"][name].attrs["summary"])
        return summary

    def read_evaluation(self, name: str) -> dict[str, np.ndarray]:
        """The per-target arrays of evaluation ``name``: targets, u, reached, error, estimate, ..."""
        group = self.h5["evaluations"][name]
        return {key: group[key][()] for key in group}
