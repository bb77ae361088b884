"""Files written whole or not at all.

Each writer builds its file under a temporary name beside the target (``.NAME.PID.tmp``), flushes
it to disk (fsync) and renames it over the target with ``os.replace``, an atomic step on POSIX
file systems; on an exception the temporary file is removed and the target is left as it was. A
run killed mid-write therefore leaves the previous file intact and at most a stale
``.NAME.PID.tmp``, which :func:`remove_stale` deletes (a run calls it when it starts or resumes).
A directory of many files (:func:`directory`) is built the same way, as ``.NAME.PID.tmp`` beside
the target, and renamed into place when every file in it is complete.
"""

import contextlib
import os
import shutil
from pathlib import Path


@contextlib.contextmanager
def replacing(path):
    """Yield the temporary path of ``path`` (``.NAME.PID.tmp`` beside it) for any writer to create;
    when the block completes the file is flushed to disk and renamed over ``path``; on an
    exception it is removed and ``path`` is left as it was."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def remove_stale(path):
    """Delete the temporary files ``.NAME.PID.tmp`` of ``path`` left by writers that no longer run
    (a process killed mid-write); return their paths."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        pid = tmp.name[len(path.name) + 2:-len(".tmp")]
        if pid.isdigit() and not _running(int(pid)):
            if tmp.is_dir() and not tmp.is_symlink():
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def _running(pid):
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def write_text(path, text):
    """Write ``text`` (str) to ``path``."""
    with replacing(path) as tmp:
        tmp.write_text(text)


def write_with(path, write):
    """Write ``path`` by calling ``write(tmp)``, which writes a whole file at the temporary path
    ``tmp`` (a Path) it is given; return ``path``. For library writers (meshio, matplotlib) that
    take a file name: give them the format explicitly, as ``tmp`` ends in ``.tmp``."""
    with replacing(path) as tmp:
        write(tmp)
    return Path(path)


@contextlib.contextmanager
def h5_file(path):
    """An ``h5py.File`` open for writing that becomes ``path`` when the block completes."""
    import h5py
    with replacing(path) as tmp:
        with h5py.File(tmp, "w") as f:
            yield f


def _fsync(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def directory(path):
    """Yield an empty temporary directory that becomes ``path`` when the block completes.

    The files written into it are flushed to disk and the directory is renamed over ``path``; a
    directory already at ``path`` is moved aside first and deleted after the rename, so ``path``
    holds either the old directory or the complete new one. On an exception the temporary
    directory is deleted and ``path`` is left as it was.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    old = path.with_name(f".{path.name}.{os.getpid()}.old")
    shutil.rmtree(tmp, ignore_errors=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp.mkdir()
    moved = False
    try:
        yield tmp
        for f in tmp.rglob("*"):
            if f.is_file():
                _fsync(f)
        if path.exists():
            os.replace(path, old)
            moved = True
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if moved and not path.exists():
            os.replace(old, path)
        raise
    if moved:
        shutil.rmtree(old, ignore_errors=True)
