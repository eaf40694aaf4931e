"""A run's output folder that never lies: written aside, locked, renamed into place whole.

A run writes into a temporary sibling of its ``--out`` folder (``.NAME.partial-PID``) and
renames it into place only when everything is written, so ``--out`` holds either the whole
previous run, or the whole new one, never a mix and never half of one. An interrupted or
failed run leaves nothing (its temporary folder is removed; a ``kill -9`` leaves at most a
``.partial`` sibling, never a folder that looks finished). A second writer to the same
``--out`` is refused while the first holds the lock (``fcntl.flock`` on a hidden sibling
``.NAME.lock``, released by the kernel if the process dies).
"""

from __future__ import annotations

import fcntl
import os
import shutil
from pathlib import Path
from types import TracebackType

from wam_mic.errors import InputError


class OutputFolder:
    """``with OutputFolder(out) as folder:`` write into ``folder.path``, then ``commit()``.

    Checks happen on entry, before any simulation: ``out`` must not be a file, its parent
    must be creatable and writable, and no other process may be writing it.

    Raises:
        InputError: ``out`` is a file, cannot be created or written, or is locked by
            another run (the message names it).
    """

    def __init__(self, out: str | os.PathLike) -> None:
        self.out = Path(out)
        self.path = self.out.parent / f".{self.out.name}.partial-{os.getpid()}"
        self._lock_fd: int | None = None
        self._committed = False

    def __enter__(self) -> OutputFolder:
        out = self.out
        if out.exists() and not out.is_dir():
            raise InputError(f"--out: {out} exists and is not a folder")
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(out.parent / f".{out.name}.lock", os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise InputError(f"--out: {out}: cannot write there ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise InputError(f"--out: {out} is being written by another run") from None
        self._lock_fd = fd
        try:
            shutil.rmtree(self.path, ignore_errors=True)
            self.path.mkdir()
            probe = self.path / ".write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            self._release()
            raise InputError(f"--out: {out}: cannot write there ({exc.strerror})") from None
        return self

    def commit(self) -> Path:
        """Put the written folder in place of ``out`` (replacing a previous run's whole)."""
        old = self.out.parent / f".{self.out.name}.old-{os.getpid()}"
        if self.out.exists():
            os.replace(self.out, old)
        os.replace(self.path, self.out)
        shutil.rmtree(old, ignore_errors=True)
        self._committed = True
        return self.out

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._committed:
            shutil.rmtree(self.path, ignore_errors=True)
        self._release()

    def _release(self) -> None:
        if self._lock_fd is not None:
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None
