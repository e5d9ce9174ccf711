"""Atomic writes: write aside, then rename into place (DEVELOPERS.md: a failed write never
leaves a half file and never touches the earlier output).

``atomic_path`` is for one file, ``atomic_dir_write`` for a directory store (zarr).

Crash safety. A directory cannot be swapped in one rename, so a swap is two renames
(``target -> .target.old-*``, ``.target.tmp-* -> target``); a crash between them leaves no
``target`` but a whole ``.old-*``. ``recover_dir`` puts that store back; every write and
every reader (``ensure_dir_store``) calls it first, so a reader always finds a whole store.
Temporaries carry their writer's process id (``.target.tmp-<pid>-<random>``); those of dead
writers, and ``.old-*`` stores left beside a whole ``target``, are removed at the next
write. Recovery, cleaning and the swap run under an advisory lock of the parent directory,
so they never race each other. Files and directories are fsynced before the rename that
publishes them, and the parent directory after it.
"""
from __future__ import annotations

import fcntl
import os
import shutil
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator


def fsync_path(path: str | os.PathLike) -> None:
    """fsync a file (its bytes) or a directory (makes renames and new entries in it durable)."""
    fd = os.open(str(path), os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(root: str | os.PathLike) -> None:
    """fsync every file and directory under ``root`` (files first, then their directories)."""
    for dirpath, _dirs, files in os.walk(root, topdown=False):
        for name in files:
            fsync_path(os.path.join(dirpath, name))
        fsync_path(dirpath)


def _tmp_name(target: Path, suffix: str = "") -> Path:
    stem = target.stem if suffix else target.name
    return target.with_name(f".{stem}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{suffix}")


def _writer_alive(tmp: Path) -> bool:
    """Whether the process that named ``tmp`` (``...tmp-<pid>-...``) still runs."""
    try:
        pid = int(tmp.name.split(".tmp-", 1)[1].split("-", 1)[0])
    except (IndexError, ValueError):
        return False  # a temporary of the old naming scheme: no writer can own it any more
    if pid == os.getpid():
        return True  # one of our own threads may be writing it
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def dir_lock(directory: str | os.PathLike) -> Iterator[None]:
    """Exclusive advisory lock of a directory (held briefly: recovery, cleaning, a swap)."""
    fd = os.open(str(directory), os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _siblings(target: Path, kind: str, suffix: str = "") -> list[Path]:
    """``.tmp-*`` or ``.old-*`` siblings of ``target``, oldest name first by mtime."""
    if not target.parent.is_dir():
        return []
    stem = target.stem if suffix else target.name
    found = list(target.parent.glob(f".{stem}.{kind}-*{suffix}"))
    return sorted(found, key=lambda p: p.lstat().st_mtime)


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


def recover_dir(target: str | os.PathLike) -> bool:
    """Caller holds ``dir_lock(target.parent)``. If a crash between the two renames of a swap
    left no ``target`` but a whole earlier store (``.old-*``), rename it back; True then."""
    target = Path(target)
    if target.exists():
        return False
    olds = _siblings(target, "old")
    if not olds:
        return False
    os.replace(olds[-1], target)  # the newest earlier store: it was whole when it was moved aside
    fsync_path(target.parent)
    return True


def clean_leftovers(target: str | os.PathLike, suffix: str = "") -> list[Path]:
    """Caller holds ``dir_lock(target.parent)`` and ran ``recover_dir``: remove the
    temporaries of dead writers and stale ``.old-*`` stores of ``target``; returns them."""
    target = Path(target)
    removed = [p for p in _siblings(target, "tmp", suffix) if not _writer_alive(p)]
    if not suffix and target.exists():
        removed += _siblings(target, "old")
    for p in removed:
        _remove(p)
    return removed


def ensure_dir_store(target: str | os.PathLike) -> Path:
    """Readers call this before opening a directory store: it finishes an interrupted swap."""
    target = Path(target)
    if not target.exists() and _siblings(target, "old"):
        with dir_lock(target.parent):
            recover_dir(target)
    return target


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix, hidden name); when the block
    ends without error it is fsynced and replaces ``path`` in one rename, otherwise it is
    deleted. Temporaries of killed earlier writers of ``path`` are removed first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix or ".tmp"
    with dir_lock(path.parent):
        clean_leftovers(path, suffix)
    tmp = _tmp_name(path, suffix)
    try:
        yield tmp
        if tmp.exists():
            fsync_path(tmp)
        os.replace(tmp, path)
        fsync_path(path.parent)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def _swap_in(tmp: Path, target: Path) -> None:
    """Publish the complete store ``tmp`` as ``target`` (caller holds the parent's lock)."""
    if target.exists():
        old = target.parent / f".{target.name}.old-{uuid.uuid4().hex[:8]}"
        os.replace(target, old)
        os.replace(tmp, target)
        fsync_path(target.parent)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, target)
        fsync_path(target.parent)


def atomic_dir_write(target: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Write a directory store aside, then rename it into place.

    ``write(tmp_path)`` fills a fresh directory; an existing ``target`` is replaced only
    after the new one is complete and fsynced. An interrupted earlier swap is recovered and
    orphaned temporaries are removed first.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    with dir_lock(target.parent):
        recover_dir(target)
        clean_leftovers(target)
    tmp = _tmp_name(target)
    try:
        write(tmp)
        fsync_tree(tmp)
        with dir_lock(target.parent):
            recover_dir(target)
            _swap_in(tmp, target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target
