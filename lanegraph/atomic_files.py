"""Writing files so that readers never see half of one.

Everything the project writes for later use (datasets, checkpoints, predictions) goes through
these functions: the content goes to a temporary file in the destination folder, is flushed to
disk and then renamed over the destination, which POSIX makes atomic; the folder is flushed too,
so that the rename itself survives a crash. Outputs of several files (``lanegraph predict``) are
written into a staging folder beside their destination (:func:`staging_folder`) and moved into
place at the end (:func:`move_into_place`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

# Folder fsync is a no-op or refused on some file systems (and not possible on Windows): the data
# itself is already flushed then, so these errors mean "cannot make the rename durable", not failure.
_FOLDER_FSYNC_UNSUPPORTED = {errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EBADF, errno.EACCES, errno.EPERM}


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (all or nothing), creating parent folders.

    A failure raises the :class:`OSError` naming ``path`` (not the temporary file, whose name means
    nothing to the reader of the error).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise _naming(e, path) from e
    try:
        try:
            os.fchmod(fd, 0o666 & ~_current_umask())  # mkstemp makes 0600; give what open() would
            f = os.fdopen(fd, "wb")
        except BaseException:
            with contextlib.suppress(OSError):  # not yet owned by a file object: close it here
                os.close(fd)
            raise
        with f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp_name, path)
    except BaseException as e:
        # Also on KeyboardInterrupt: never leave the temporary file behind.
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        if isinstance(e, OSError):
            raise _naming(e, path) from e
        raise
    fsync_folder(path.parent)


def _naming(e: OSError, path: Path) -> OSError:
    """``e`` as the same kind of error naming ``path``, where it named the temporary file instead."""
    if e.errno is None or e.filename == str(path):
        return e
    return OSError(e.errno, e.strerror, str(path))  # OSError(errno, ...) gives the matching subclass


def fsync_folder(folder: str | os.PathLike) -> None:
    """Flush a folder's entries (a rename into it) to disk, where the file system supports it."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError as e:
        if e.errno in _FOLDER_FSYNC_UNSUPPORTED:
            return
        raise
    try:
        os.fsync(fd)
    except OSError as e:
        if e.errno not in _FOLDER_FSYNC_UNSUPPORTED:
            raise
    finally:
        os.close(fd)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def check_can_create(path: str | os.PathLike, folder: bool = False) -> None:
    """Raise the :class:`OSError` that writing ``path`` (a file, or with ``folder`` a folder) would
    raise because of where it is — a file in the way of a folder, a file name taken by a folder, a
    read-only place — without creating anything: a long run checks its outputs before it starts."""
    path = Path(path)
    if path.exists():
        if folder and not path.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(path))
        if not folder and path.is_dir():
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        place = path if folder else path.parent
    else:
        place = path.parent
        while not place.exists() and place != place.parent:
            place = place.parent
        if not place.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(place))
    if not os.access(place, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(place))


@contextlib.contextmanager
def staging_folder(out: str | os.PathLike, name: str) -> Iterator[Path]:
    """A fresh, empty ``out/.NAME.partial`` for outputs in the making, removed if the block raises
    (also on Ctrl-C). One left by a killed run is cleared first. Move its content into place with
    :func:`move_into_place`; the folder is removed when the block ends."""
    staging = Path(out) / f".{name}.partial"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def move_into_place(staging: Path, out: Path, names: list[str]) -> None:
    """Rename ``staging/NAME`` to ``out/NAME`` for each NAME, in order, where it exists; a folder's files
    move one by one into ``out/NAME`` (which may hold other files). Put the file that marks the whole
    as complete last: a reader who finds it finds everything before it in place."""
    for name in names:
        src, dst = staging / name, out / name
        if src.is_dir():
            dst.mkdir(exist_ok=True)
            for f in sorted(src.iterdir()):
                os.replace(f, dst / f.name)
            fsync_folder(dst)
        elif src.exists():
            os.replace(src, dst)
    fsync_folder(out)
