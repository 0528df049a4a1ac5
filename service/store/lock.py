"""An exclusive operating-system lock on a data folder, so that one process at a time owns its memory.

Two processes appending to one memory file would each keep their own copy of a cell's network and each
acknowledge learns the other never sees; after a restart only the log's replay survives. So every process that
opens a data folder (``artgrid serve``, ``artgrid replay``, the store tools and the :class:`~service.store.Store`
itself) first takes ``<data folder>/artgrid.lock`` with ``flock(LOCK_EX | LOCK_NB)``:

- a second process is refused at once with :class:`DataDirInUse`, whose one-line message names the folder and
  the process id written into the lock file by its holder;
- the kernel drops the lock when the holder exits, however it exits (SIGKILL included), so a stale lock file
  never blocks a restart;
- within one process the lock is re-entrant (a count per folder): ``serve`` holds it for its whole life while
  the service's store opens and closes inside it.
"""

from __future__ import annotations

import errno
import fcntl
import os
import threading
from pathlib import Path
from types import TracebackType

__all__ = ["LOCK_NAME", "DataDirInUse", "DataDirLock", "DataDirUnusable"]

LOCK_NAME = "artgrid.lock"

_guard = threading.Lock()
#: folder (resolved) -> [file descriptor, holders in this process]
_held: dict[Path, list[int]] = {}


class DataDirInUse(RuntimeError):
    """Another process holds the data folder's lock."""


class DataDirUnusable(RuntimeError):
    """The data folder cannot be created, written or locked (read-only, not a folder, permissions)."""


def _holder(path: Path) -> str:
    try:
        text = path.read_text(encoding="ascii", errors="replace").strip()
    except OSError:
        return "another process"
    return f"process {text}" if text.isdigit() else "another process"


class DataDirLock:
    """The lock of one data folder; use as a context manager or with :meth:`acquire` / :meth:`release`."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = Path(data_dir)
        self._key: Path | None = None

    @property
    def path(self) -> Path:
        """The lock file."""
        return self.data_dir / LOCK_NAME

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._key is not None

    def acquire(self) -> DataDirLock:
        """Take the lock (creating the folder when missing); DataDirInUse or DataDirUnusable if that fails."""
        if self._key is not None:
            return self
        try:
            self.data_dir.mkdir(parents=True, exist_ok=True)
            key = self.data_dir.resolve()
        except OSError as exc:
            raise DataDirUnusable(f"cannot use the data folder {self.data_dir}: {exc.strerror or exc}") from None
        with _guard:
            entry = _held.get(key)
            if entry is not None:
                entry[1] += 1
                self._key = key
                return self
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                if exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
                    raise DataDirUnusable(
                        f"the data folder {self.data_dir} is read-only: its lock file {LOCK_NAME} cannot be opened "
                        f"for writing ({exc.strerror or exc}); make the folder writable or choose another folder"
                    ) from None
                raise DataDirUnusable(
                    f"cannot use the data folder {self.data_dir}: its lock file cannot be opened for writing "
                    f"({exc.strerror or exc})"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise DataDirInUse(
                        f"the data folder {self.data_dir} is in use by {_holder(self.path)} "
                        "(another artgrid serve, replay or store tool); stop it first or choose another folder"
                    ) from None
                raise DataDirUnusable(f"cannot lock the data folder {self.data_dir}: {exc.strerror or exc}") from None
            try:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode("ascii"))
            except OSError:
                pass  # the pid is only a courtesy for the refusal message
            _held[key] = [fd, 1]
            self._key = key
        return self

    def release(self) -> None:
        """Give the lock back (the file stays; the kernel lock is what counts)."""
        key, self._key = self._key, None
        if key is None:
            return
        with _guard:
            entry = _held.get(key)
            if entry is None:
                return
            entry[1] -= 1
            if entry[1] <= 0:
                del _held[key]
                os.close(entry[0])  # closing the descriptor drops the flock

    def __enter__(self) -> DataDirLock:
        return self.acquire()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()
