"""One writer per run folder: a training holds an exclusive lock on ``DIR/.lock`` while it writes there.

The lock is ``fcntl.flock`` on the open file, which the kernel drops when the holder's file is closed
or the holder dies, however it dies (SIGKILL included). So a lock file left behind by a killed run
blocks nothing, and its content (the holder's pid and host) is only read to name the holder while it
holds it. The file is never deleted: deleting it while another process is about to lock it would let
two processes hold locks on two different files of one name. Under ``torchrun`` only process 0 takes
it, being the only process that writes into the run folder (:class:`~lanegraph.training.trainer.Trainer`).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
from pathlib import Path

from lanegraph.errors import InputError

LOCK_NAME = ".lock"


class RunLock:
    """``with RunLock(folder):`` or :meth:`acquire` / :meth:`release`; acquiring a lock held elsewhere (by
    another process, or another RunLock of this one) raises an InputError naming the folder and the holder."""

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> RunLock:
        """Take the lock (creating the folder), at once or not at all; a no-op while this RunLock holds it."""
        if self._fd is not None:
            return self
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            # Not O_TRUNC: opening must not wipe the holder's pid before the lock is known to be ours.
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise InputError(f"{self.folder}: cannot lock the run folder ({e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise InputError(f"{self.folder}: another training (pid {holder}) is writing into this run folder; "
                             "wait for it to end or give another --out") from None
        except OSError as e:
            os.close(fd)
            raise InputError(f"{self.folder}: cannot lock the run folder ({e.strerror})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname()}).encode() + b"\n", 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Let go of the lock (a no-op when not held); the file stays, empty."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        with contextlib.suppress(OSError):  # no pid should claim a lock that nobody holds
            os.ftruncate(fd, 0)
        os.close(fd)  # closing the file releases the flock

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __del__(self) -> None:  # a holder dropped without release (the file's closing would do it too)
        with contextlib.suppress(Exception):
            self.release()


def _holder(fd: int) -> str:
    """The holder's pid as its lock file gives it ("… on HOST" when another machine's), or "unknown"."""
    for _ in range(20):  # the holder writes its pid just after locking: give it a moment
        try:
            data = json.loads(os.pread(fd, 4096, 0) or b"null")
        except (OSError, ValueError):
            data = None
        if isinstance(data, dict) and isinstance(data.get("pid"), int):
            host = data.get("host")
            return str(data["pid"]) + (f" on {host}" if isinstance(host, str) and host != socket.gethostname() else "")
        time.sleep(0.01)
    return "unknown"
