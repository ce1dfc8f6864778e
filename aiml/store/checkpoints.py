"""Checkpoints in the run file: atomic writes of learner states, listing, reading, clean-up of temporaries.

A checkpoint is a group ``/checkpoints/<n>`` (``n`` = data rows, zero-padded) of ``part/key`` arrays with
the JSON ``extra``; it is filled under ``/checkpoints/.tmp-<n>``, flushed, moved into place and only then
marked ``complete``, so a kill leaves the previous checkpoints intact. The code is a mixin of
:class:`~aiml.store.runfile.RunFile` (:class:`CheckpointStore`), kept apart from the row storage so that
the checkpoint (de)serialisation is in one place.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Mapping
from typing import Any

import h5py
import numpy as np

CHECKPOINTS = "checkpoints"
TMP_PREFIX = ".tmp-"
#: a checkpoints group with entries that HDF5 can neither delete nor move is set aside under this prefix
DAMAGED_PREFIX = ".damaged-"


log = logging.getLogger("aiml")


def _ckpt_name(n: int) -> str:
    return f"{n:08d}"


def _is_complete(group: h5py.Group, name: str) -> bool:
    """Whether checkpoint ``name`` was marked complete and can be opened at all."""
    try:
        return bool(group[name].attrs.get("complete", False))
    except (KeyError, OSError):
        return False


class CheckpointStore:
    """The checkpoints of a run file (a mixin of :class:`~aiml.store.runfile.RunFile`, which sets ``h5``)."""

    h5: h5py.File
    _flush: Callable[[], None]  # RunFile._flush: h5.flush() with the writer's headroom kept
    _checkpoint_bytes: int  # bytes of the latest checkpoint written (for the free-space reserve)

    def _remove_stale_temporaries(self) -> None:
        """Delete temporary and incomplete checkpoint entries (on opening for writing).

        An entry whose object a kill mid-flush left unreadable cannot be deleted (HDF5 reads an
        object's header to unlink it: "bad object header version number") nor moved; then the whole
        ``/checkpoints`` group is set aside as ``/.damaged-checkpoints-<k>`` and a new one is made
        from copies of the readable, complete checkpoints (their bytes, a few MB, are written again;
        those of the old group are lost, not freed).
        """
        group = self.h5[CHECKPOINTS]
        undeletable = False
        for name in [k for k in group if k.startswith(TMP_PREFIX) or not _is_complete(group, k)]:
            try:
                del group[name]
            except (KeyError, OSError, ValueError):
                undeletable = True
        if undeletable:
            self._rebuild_checkpoints()
        self._flush()

    def _rebuild_checkpoints(self) -> None:
        old_name = next(
            f"{DAMAGED_PREFIX}{CHECKPOINTS}-{k}"
            for k in range(1000)
            if f"{DAMAGED_PREFIX}{CHECKPOINTS}-{k}" not in self.h5
        )
        self.h5.move(CHECKPOINTS, old_name)
        old, new = self.h5[old_name], self.h5.create_group(CHECKPOINTS)
        readable = [k for k in old if not k.startswith(TMP_PREFIX) and _is_complete(old, k)]
        for name in readable:
            old.copy(old[name], new, name=name)
        log.warning(
            "run file: damaged checkpoint entries set aside with %r; %d readable checkpoints kept",
            old_name,
            len(readable),
        )

    def checkpoints(self) -> list[int]:
        """Numbers of data rows of every complete, readable checkpoint, ascending.

        A SIGKILL while HDF5 rewrites the group's index can, rarely, leave a name whose object
        cannot be opened; such an entry is skipped, so a resume starts from the latest readable
        checkpoint and replays the rows after it (the rows live in ``/samples``, not here).
        """
        group = self.h5[CHECKPOINTS]
        return sorted(int(k) for k in group if not k.startswith(TMP_PREFIX) and _is_complete(group, k))

    def write_checkpoint(
        self,
        n: int,
        states: Mapping[str, Mapping[str, np.ndarray]],
        extra: Mapping[str, Any],
        keep: set[int] | None = None,
    ) -> None:
        """Store the learner state after ``n`` rows; then delete checkpoints not in ``keep``."""
        group = self.h5[CHECKPOINTS]
        tmp = TMP_PREFIX + _ckpt_name(n)
        if tmp in group:
            del group[tmp]
        g = group.create_group(tmp)
        size = 0
        for part, state in states.items():
            sub = g.create_group(part)
            for key, value in state.items():
                array = np.asarray(value)
                size += array.nbytes
                sub.create_dataset(key, data=array)
        self._checkpoint_bytes = size
        g.attrs["n"] = n
        g.attrs["extra"] = json.dumps(extra, sort_keys=True)
        self._flush()
        final = _ckpt_name(n)
        if final in group:
            del group[final]
        group.move(tmp, final)
        group[final].attrs["complete"] = True
        self._flush()
        if keep is not None:
            for old in self.checkpoints():
                if old != n and old not in keep:
                    del group[_ckpt_name(old)]
            self._flush()

    def read_checkpoint(self, n: int) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
        g = self.h5[CHECKPOINTS][_ckpt_name(n)]
        states = {part: {key: np.asarray(ds[()]) for key, ds in sub.items()} for part, sub in g.items()}
        return states, json.loads(g.attrs["extra"])

    def plant_diagnostics(self) -> dict[str, float]:
        """The plant's counters (``ReportsDiagnostics``) as of the latest checkpoint; empty if it keeps none."""
        ckpts = self.checkpoints()
        if not ckpts:
            return {}
        _, extra = self.read_checkpoint(ckpts[-1])
        return dict(extra.get("plant_diagnostics", {}))
