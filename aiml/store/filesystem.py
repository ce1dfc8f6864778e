"""Filesystem helpers of the run file: the single writer's lock, creatability checks, safe reading, fsync.

:class:`~aiml.store.runfile.RunFile` keeps one writer per file with an open-file-description lock
(:func:`exclusive_lock`), lets any HDF5 reader look at a running run, and checks before creating a run
that the path is free and its folder writable. These are pure functions of paths and descriptors, kept
apart from the HDF5 layout so that the locking rules are in one place; ``RunFile`` exposes them as its
static methods (``RunFile.check_creatable``, ``RunFile.is_being_written``, ...).
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import struct
from pathlib import Path

import h5py

from aiml.errors import RunFileError


def exclusive_lock(fd: int) -> None:
    """Take an exclusive, non-blocking lock on the whole file behind ``fd`` (``OSError`` EAGAIN if taken).

    An open-file-description lock (Linux ``F_OFD_SETLK``) where there is one: unlike a classic
    POSIX lock it is not dropped when *another* descriptor of the same file closes in this process
    (h5py opening and closing the file for reading, say), and unlike ``flock`` it does not collide
    with the shared ``flock`` an HDF5 reader with default settings takes. Elsewhere ``lockf``.
    """
    ofd = getattr(fcntl, "F_OFD_SETLK", None)
    if ofd is None:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return
    # struct flock {short l_type; short l_whence; off_t l_start; off_t l_len; pid_t l_pid} (l_pid 0 for OFD)
    request = struct.pack("hhxxxxqqixxxx", fcntl.F_WRLCK, os.SEEK_SET, 0, 0, 0)
    fcntl.fcntl(fd, ofd, request)


def check_creatable(path: Path) -> None:
    """Raise :class:`RunFileError` (bad input) unless a new run file can be created at ``path``."""
    if path.exists() or path.is_symlink():
        raise RunFileError(f"run file {str(path)!r} already exists; use `aiml resume` or another --out")
    folder = path.parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise RunFileError(f"cannot create {str(path)!r}: {str(folder)!r} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise RunFileError(
            f"cannot create {str(path)!r}: the folder {str(folder)!r} is not writable "
            "(read-only file system or no permission)"
        )


def lock_for_writing(path: Path) -> int:
    """A descriptor of ``path`` holding the writer's lock; :class:`RunFileError` if another process holds it."""
    fd = os.open(path, os.O_RDWR)
    try:
        exclusive_lock(fd)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.EAGAIN, errno.EACCES):
            raise RunFileError(
                f"run file {str(path)!r} is open for writing by another process (a running `aiml explore` or `resume`?)"
            ) from exc
        raise
    return fd


def is_being_written(path: Path) -> bool:
    """Whether another process holds the writer's lock on ``path`` (a running explore or resume)."""
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError:
        return False  # read-only for us: nobody here can be writing through aiml's lock either
    try:
        exclusive_lock(fd)
    except OSError as exc:
        if exc.errno in (errno.EAGAIN, errno.EACCES):
            return True
        raise
    finally:
        os.close(fd)
    return False


def unlock(fd: int | None) -> None:
    """Release the writer's lock ``fd`` from :func:`lock_for_writing` (nothing for ``None``, a reader)."""
    if fd is not None:
        os.close(fd)  # closing the descriptor releases the lock


def open_reader(path: Path) -> h5py.File:
    """Open ``path`` read-only without HDF5 file locking (or with it, where this process already has it open)."""
    try:
        return h5py.File(path, "r", locking=False)
    except OSError as exc:  # already open in this process with locking: HDF5 wants the same flags
        if "flag values don't match" not in str(exc):
            raise
        return h5py.File(path, "r")


_TRUNCATED = re.compile(r"truncated file: eof = (\d+).*stored_eof = (\d+)")


def missing_tail(exc: OSError) -> int | None:
    """The size HDF5 expected of a file it refused as truncated (``stored_eof``), else ``None``.

    A kill while HDF5 flushes can land after the superblock (which records the new end of file)
    was written and before the blocks at the end were: the file is then shorter than its
    superblock says and HDF5 refuses to open it, although every earlier flush is intact. Measured
    here: 3 of 460 SIGKILLs of a writer that does nothing but aiml's row and checkpoint writes.
    """
    match = _TRUNCATED.search(str(exc))
    if match is None or int(match.group(2)) <= int(match.group(1)):
        return None
    return int(match.group(2))


def extend_to(fd: int, size: int) -> bool:
    """Extend the file of descriptor ``fd`` (the writer's lock) with zeros to ``size`` bytes.

    The repair of a file cut short by a kill mid-flush (:func:`missing_tail`): the blocks of the
    interrupted flush read as zeros, so what that flush was writing (a checkpoint in progress) is
    unreadable and is skipped or deleted as incomplete; rows and checkpoints of earlier flushes
    read as before. Never shrinks; ``False`` if the file already has that size.
    """
    if os.fstat(fd).st_size >= size:
        return False
    os.ftruncate(fd, size)
    os.fsync(fd)
    return True


def fsync_path(path: Path) -> None:
    """Force a file's contents to disk (used before reporting a run as finished)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
