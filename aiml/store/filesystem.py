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


#: bytes the writer keeps allocated past HDF5's end of allocation (sparse zeros; see :func:`keep_headroom`)
HEADROOM = 8 << 20


def keep_headroom(fd: int, end_of_allocation: int) -> None:
    """Keep the file of ``fd`` (the writer's) at least :data:`HEADROOM` bytes past ``end_of_allocation``.

    Called before every flush. HDF5 writes the superblock, with the new end of allocation, before
    the last blocks of a flush; a kill between the two leaves a file shorter than its superblock
    says, which every HDF5 reader refuses ("truncated file: eof = ..., stored_eof = ..."), although
    all earlier flushes are intact (measured: 3 of 460 SIGKILLs of a writer doing only aiml's row
    and checkpoint writes). With the file already longer than any end the flush can record, the
    blocks the kill cut off read as zeros: the checkpoint they belonged to is incomplete and is
    dropped on the next open, everything else reads as before. The headroom is a sparse hole on
    common file systems (no disk blocks) and is cut off again at close (:func:`drop_headroom`).
    """
    if os.fstat(fd).st_size < end_of_allocation + HEADROOM // 2:
        os.ftruncate(fd, end_of_allocation + HEADROOM)


def drop_headroom(fd: int, end_of_allocation: int) -> None:
    """Cut the file of ``fd`` back to HDF5's ``end_of_allocation`` (before a clean close)."""
    if os.fstat(fd).st_size > end_of_allocation:
        os.ftruncate(fd, end_of_allocation)


def fsync_path(path: Path) -> None:
    """Force a file's contents to disk (used before reporting a run as finished)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
