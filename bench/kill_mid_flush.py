"""How often does a SIGKILL leave an HDF5 file that no reader opens? (the run file's crash safety)

A child process repeats the run file's write pattern in a tight loop, with nothing else to do:
append a row to resizable datasets, flush, raise the row count, flush; build a checkpoint group
under a temporary name, flush, move it into place, flush, delete superseded ones, flush. The
parent SIGKILLs it at a random moment and tries to open the file with h5py. Modes:

* ``--persist``: the file-space settings aiml used before 2026-12-20 (``fs_strategy="fsm",
  fs_persist=True``);
* ``--headroom``: before every flush the file is kept 8 MiB longer than HDF5's end of allocation,
  as :func:`aiml.store.filesystem.keep_headroom` does.

Measured on the development machine with this loop (run then from a scratch copy of it, same
write pattern and kill timing; 200 kills each, seed 7; and 60 with persist, seed 1):
persist 1 of 200 and 1 of 60 unreadable, default 1 of 200, default with headroom 0 of 200. Every
unreadable file was "truncated file: eof = ..., stored_eof = ..." and opened once extended with zeros.

Usage: ``python bench/kill_mid_flush.py --trials 200 [--persist] [--headroom] [--seed 7]``.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HEADROOM = 8 << 20


def write_forever(path: str, persist: bool, headroom: bool) -> None:
    import h5py
    import numpy as np

    options = {"fs_strategy": "fsm", "fs_persist": True, "fs_threshold": 1} if persist else {}
    with h5py.File(path, "w", locking=False, **options) as h5:
        samples = h5.create_group("samples")
        samples.attrs["committed"] = 0
        for key, width in (("u", 6), ("x", 2), ("target", 2)):
            samples.create_dataset(key, shape=(0, width), maxshape=(None, width), chunks=(64, width), dtype="f8")
        h5.create_group("checkpoints")
    h5 = h5py.File(path, "r+", locking=False)
    fd = os.open(path, os.O_RDWR)

    def flush() -> None:
        if headroom and os.fstat(fd).st_size < h5.id.get_filesize() + HEADROOM // 2:
            os.ftruncate(fd, h5.id.get_filesize() + HEADROOM)
        h5.flush()

    rng = np.random.default_rng(0)
    n = 0
    while True:
        samples = h5["samples"]
        for key in ("u", "x", "target"):
            ds = samples[key]
            ds.resize(n + 1, axis=0)
            ds[n] = rng.random(ds.shape[1])
        flush()
        samples.attrs["committed"] = n + 1
        flush()
        n += 1
        group, tmp, final = h5["checkpoints"], f".tmp-{n:08d}", f"{n:08d}"
        checkpoint = group.create_group(tmp)
        for part in ("forward", "inverse", "explorer"):
            sub = checkpoint.create_group(part)
            sub.create_dataset("a", data=rng.random((n, 6)))
            sub.create_dataset("w", data=rng.random(2000 + n))
        flush()
        group.move(tmp, final)
        group[final].attrs["complete"] = True
        flush()
        for old in list(group):
            if old != final and not old.startswith(".") and int(old) % 10 != 0:
                del group[old]
        flush()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--persist", action="store_true")
    parser.add_argument("--headroom", action="store_true")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        write_forever(args.child, args.persist, args.headroom)
        return
    import h5py

    rng = random.Random(args.seed)
    unreadable = 0
    with tempfile.TemporaryDirectory() as folder:
        for trial in range(args.trials):
            path = Path(folder) / f"f{trial}.h5"
            flags = [*(["--persist"] if args.persist else []), *(["--headroom"] if args.headroom else [])]
            child = subprocess.Popen([sys.executable, __file__, "--child", str(path), *flags])
            while not path.exists():
                time.sleep(0.01)
            time.sleep(rng.uniform(0.3, 1.5))
            os.kill(child.pid, signal.SIGKILL)
            child.wait()
            try:
                with h5py.File(path, "r", locking=False) as f:
                    int(f["samples"].attrs["committed"])
            except OSError as exc:
                unreadable += 1
                print(f"kill {trial}: unreadable: {exc}", flush=True)
            path.unlink()
    print(f"persist={args.persist} headroom={args.headroom}: {unreadable} of {args.trials} files unreadable")


if __name__ == "__main__":
    main()
