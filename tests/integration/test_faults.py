"""Faults of the environment: a full disk, a crash while the file is created, SIGTERM, readers of a running run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import namedtuple

import h5py
import numpy as np
import pytest

from aiml.errors import StorageFullError
from aiml.running.assemble import resolve
from aiml.running.session import create, explore, reopen
from aiml.store import runfile
from aiml.store.runfile import RunFile
from aiml.store.snapshot import consistent_copy

DiskUsage = namedtuple("DiskUsage", "total used free")


def _explore_to_end(raw: dict, path) -> None:
    """A new run of config ``raw`` at ``path``, explored to its budget in this process."""
    session = create(resolve(raw), path)
    try:
        explore(session)
    finally:
        session.close()


FAST_SETS = ["--set", "method.n_noisy=5", "--set", "method.integral_grid=15", "--set", "method.explore_grid=40"]


def _wait_for_rows(path, rows, timeout=120):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if path.exists():
            with RunFile.open(path) as run:
                if run.n_rows >= rows:
                    return
        time.sleep(0.1)
    raise AssertionError(f"{path} never reached {rows} rows")


def test_a_filling_disk_stops_the_run_before_a_point_and_it_resumes_once_space_is_freed(
    tmp_path, fast_raw, monkeypatch
):
    real = runfile.shutil.disk_usage
    state = {"calls": 0}

    def filling(path):  # plenty of space for 6 points, then less than the reserve
        state["calls"] += 1
        free = 10 * runfile.MIN_FREE_BYTES if state["calls"] <= 6 else runfile.MIN_FREE_BYTES // 2
        return DiskUsage(real(path).total, 0, free)

    monkeypatch.setattr(runfile.shutil, "disk_usage", filling)
    path = tmp_path / "run.h5"
    session = create(resolve({**fast_raw, "run": {**fast_raw["run"], "budget": 12}}), path)
    try:
        with pytest.raises(StorageFullError, match="free space, then `aiml resume"):
            explore(session)
    finally:
        session.close()
    with h5py.File(path, "r") as f:  # readable by any HDF5 reader, every committed row intact
        assert f["samples"].attrs["committed"] == 6 and f.attrs["status"] == "interrupted"
    monkeypatch.setattr(runfile.shutil, "disk_usage", real)  # space freed
    resumed = reopen(path, writable=True)
    try:
        explore(resumed)
    finally:
        resumed.close()
    reference = tmp_path / "reference.h5"
    _explore_to_end({**fast_raw, "run": {**fast_raw["run"], "budget": 12}}, reference)
    with RunFile.open(path) as a, RunFile.open(reference) as b:
        assert a.n_rows == 12 and np.array_equal(a.samples()["u"], b.samples()["u"])


def test_a_crash_while_the_file_is_created_leaves_no_file(tmp_path, monkeypatch):
    def crash(*args, **kwargs):
        raise KeyboardInterrupt  # e.g. killed between creating the groups

    monkeypatch.setattr(RunFile, "_layout", staticmethod(crash))
    path = tmp_path / "run.h5"
    with pytest.raises(KeyboardInterrupt):
        RunFile.create(path, {"run": {}}, {}, m=2, d=2)
    assert list(tmp_path.iterdir()) == []  # neither the run file nor its temporary


def test_sigterm_marks_the_run_interrupted_exits_143_and_it_resumes(tmp_path):
    path = tmp_path / "run.h5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "aiml.cli.main", "explore", "--budget", "400", "-q", "--out", str(path), *FAST_SETS],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for_rows(path, 3)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "terminated" in stderr and "Traceback" not in stderr
    with RunFile.open(path) as run:
        assert run.status == "interrupted"
        n = run.n_rows
    resumed = subprocess.run(
        [sys.executable, "-m", "aiml.cli.main", "resume", str(path), "--budget", str(n + 2), "-q"],
        capture_output=True,
        text=True,
    )
    assert resumed.returncode == 0, resumed.stderr
    with RunFile.open(path) as run:
        assert run.n_rows == n + 2 and run.status == "complete"


def test_any_hdf5_reader_can_read_a_running_run_and_a_second_writer_is_refused(tmp_path):
    path = tmp_path / "run.h5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "aiml.cli.main", "explore", "--budget", "400", "-q", "--out", str(path), *FAST_SETS],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait_for_rows(path, 3)
        env = {k: v for k, v in os.environ.items() if k != "HDF5_USE_FILE_LOCKING"}
        plain = (
            "import h5py, sys\nwith h5py.File(sys.argv[1], 'r') as f:\n"  # h5py's defaults: locking on
            "    print(int(f['samples'].attrs['committed']))"
        )
        out = subprocess.run([sys.executable, "-c", plain, str(path)], capture_output=True, text=True, env=env)
        assert out.returncode == 0 and int(out.stdout) >= 3, out.stderr
        for _ in range(5):  # aiml's whole-file readers (report, summarize) work on a verified copy
            with consistent_copy(path) as (copy, is_copy):
                assert is_copy
                with RunFile.open(copy) as run:  # a row is committed before training, its checkpoint after
                    assert run.n_rows >= 3 and run.n_rows - 1 <= run.checkpoints()[-1] <= run.n_rows
            time.sleep(0.3)
        second = subprocess.run(
            [sys.executable, "-m", "aiml.cli.main", "resume", str(path), "-q"], capture_output=True, text=True
        )
        assert second.returncode == 2 and "open for writing by another process" in second.stderr
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)


def test_a_sigterm_whose_exception_python_swallows_still_stops_the_run_and_exits_143(tmp_path, monkeypatch, capsys):
    """CI once saw SIGTERM arrive while a weakref callback ran: Python printed "Exception ignored" and
    the run went on to its budget with exit 0. Reproduced deterministically: the installed SIGTERM
    handler is called from inside a weakref callback at the third point."""
    import weakref

    from aiml.cli.main import invoke
    from aiml.running.callbacks import RichProgress

    original = RichProgress.on_point

    def on_point(self, report):
        original(self, report)
        if report.n_rows == 3:
            handler = signal.getsignal(signal.SIGTERM)

            class Resource:
                pass

            resource = Resource()
            keep = weakref.ref(resource, lambda _: handler(signal.SIGTERM, None))
            del resource  # the callback runs here and its Terminated is swallowed
            assert keep() is None

    monkeypatch.setattr(RichProgress, "on_point", on_point)
    path = tmp_path / "run.h5"
    code = invoke(["explore", "--budget", "50", "-q", "--out", str(path), *FAST_SETS])
    err = capsys.readouterr().err
    assert code == 143, err
    assert "terminated" in err and "Exception ignored" not in err
    with RunFile.open(path) as run:
        assert run.status == "interrupted" and run.n_rows == 3  # stopped before the next point


def test_a_kill_mid_flush_leaves_a_readable_file_that_resumes_to_the_uninterrupted_run(tmp_path, fast_raw):
    """HDF5 writes the superblock (with the new end of file) before the last blocks of a flush; a
    SIGKILL between the two used to leave a file every HDF5 reader refuses ("truncated file", 3 of
    460 kills of a writer that only writes). Made here on purpose, for the first flush of a
    checkpoint: the file as the kill leaves it has that flush's new blocks missing."""
    from tests.conftest import run_cli_in_process

    raw = {**fast_raw, "run": {**fast_raw["run"], "budget": 8, "snapshot_every": 4}}
    path = tmp_path / "run.h5"
    _explore_to_end(raw, path)
    killed, cut = tmp_path / "killed.h5", tmp_path / "cut.h5"
    with RunFile.open(path, writable=True) as run:
        run._flush()
        start = run.h5.id.get_filesize()  # HDF5's end of allocation before the checkpoint
        real_flush = run._flush

        def flush_then_kill():
            real_flush()
            run._flush = real_flush  # only the first flush is cut
            end = run.h5.id.get_filesize()
            assert end > start, "the flush wrote nothing past the old end: nothing to cut"
            image = bytearray(path.read_bytes())  # what a kill leaves: every write so far ...
            assert len(image) >= end  # ... in a file longer than the end its superblock records
            image[start:end] = bytes(end - start)  # ... except the blocks the flush had not written
            killed.write_bytes(bytes(image))
            cut.write_bytes(bytes(image[:start]))  # the same kill without the writer's headroom

        run._flush = flush_then_kill
        states, extra = run.read_checkpoint(8)
        run.write_checkpoint(8, states, extra, keep={4, 8})
    with pytest.raises(OSError, match="truncated file"):  # what the headroom prevents
        h5py.File(cut, "r", locking=False)
    with h5py.File(killed, "r", locking=False) as f:  # any HDF5 reader opens the killed file
        assert f["samples"].attrs["committed"] == 8
    resumed = run_cli_in_process("resume", str(killed), "--budget", "12", "-q")
    assert resumed.returncode == 0, resumed.stderr
    reference = tmp_path / "reference.h5"
    _explore_to_end({**raw, "run": {**raw["run"], "budget": 12}}, reference)
    with RunFile.open(killed) as a, RunFile.open(reference) as b:
        assert a.n_rows == 12 and np.array_equal(a.samples()["u"], b.samples()["u"])
        assert np.array_equal(a.samples()["x"], b.samples()["x"])
    assert killed.stat().st_size < path.stat().st_size + (4 << 20)  # the headroom is cut off at close


def test_a_closed_run_file_has_no_headroom_left(tmp_path, fast_raw):
    path = tmp_path / "run.h5"
    _explore_to_end(fast_raw, path)
    from aiml.store.filesystem import HEADROOM

    assert path.stat().st_size < HEADROOM // 4  # a 12-point run is a few hundred kB; the headroom is 8 MiB
