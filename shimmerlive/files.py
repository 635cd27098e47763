"""Files that are never half-written under their final name.

:class:`PendingFile` reserves ``NAME.part`` beside the final ``NAME`` (same folder, so the rename
is atomic), holds an exclusive lock on it while it is written (a second writer of the same output
is refused at once), and on :meth:`PendingFile.commit` renames it over ``NAME``. Until then an
existing ``NAME`` is untouched; :meth:`PendingFile.discard` removes the partial file.

A writer that is killed leaves ``NAME.part`` behind, complete up to its last flush; its message
names it.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from shimmerlive.errors import OutputError

logger = logging.getLogger(__name__)

try:  # POSIX advisory locks; Windows has no fcntl (msvcrt below)
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

PART_SUFFIX = ".part"


def part_path(path: str | os.PathLike[str]) -> str:
    """The temporary name ``path`` is written under: ``NAME.part`` in the same folder."""
    return os.fspath(path) + PART_SUFFIX


def describe_os_error(exc: OSError) -> str:
    """An OS error in words, with what to do about a full disk."""
    reason = exc.strerror or str(exc)
    if exc.errno == errno.ENOSPC:
        reason += " (free some disk space or write elsewhere)"
    return reason


class PendingFile:
    """A file being written under ``NAME.part``, locked, renamed to ``NAME`` on commit.

    ``binary`` opens the file object in binary mode; :attr:`file` is the open file object (the
    writer may also reopen :attr:`temp` by name, e.g. a library that takes a path, as long as it
    writes nothing after :meth:`commit`).
    """

    def __init__(self, path: str | os.PathLike[str], *, binary: bool = True) -> None:
        self.path = os.fspath(path)
        self.temp = part_path(self.path)
        self.committed = False
        fd = self._open_locked()
        if os.fstat(fd).st_size > 0:
            # what a run that was killed (SIGKILL, power) left: often the only copy of its
            # recording. It is kept under a name of its own, never truncated
            aside = _unfinished_name(self.temp)
            try:
                os.rename(self.temp, aside)
            except OSError as exc:
                os.close(fd)
                raise OutputError(
                    f"{self.path}: {self.temp} holds what an earlier run left unfinished and "
                    f"cannot be moved aside ({describe_os_error(exc)}); rename or remove it"
                ) from None
            os.close(fd)
            logger.warning(
                "%s: an earlier run that did not finish left %s; it is kept as %s (%s)",
                self.path,
                os.path.basename(self.temp),
                aside,
                "it can be processed as it is: shimmerlive process " + aside
                if self.path.lower().endswith(".mcap")
                else "what that run wrote before it ended, incomplete; its .mcap recording, "
                "if it made one, holds everything",
            )
            fd = self._open_locked()
        os.ftruncate(fd, 0)
        self.file: IO[Any] = (
            os.fdopen(fd, "w+b") if binary else os.fdopen(fd, "w+", encoding="utf-8", newline="")
        )

    def _open_locked(self) -> int:
        try:
            fd = os.open(self.temp, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {describe_os_error(exc)}") from None
        try:
            _lock(fd)
        except OSError:
            os.close(fd)
            raise OutputError(
                f"{self.path}: another shimmerlive run is writing it now ({self.temp} is locked); "
                "wait for it to end or choose another name"
            ) from None
        return fd

    def commit(self) -> None:
        """Flush, close and rename the file to its final name (replacing an older one)."""
        if self.committed:
            return
        try:
            if not self.file.closed:
                self.file.flush()
                os.fsync(self.file.fileno())
            os.replace(self.temp, self.path)
        except OSError as exc:
            self._close()
            raise OutputError(f"cannot finish {self.path}: {describe_os_error(exc)}") from None
        self.committed = True
        self._close()

    def discard(self) -> None:
        """Close and remove the partial file; the final name is left as it was."""
        self._close()
        if not self.committed:
            with contextlib.suppress(OSError):
                os.remove(self.temp)

    def _close(self) -> None:
        with contextlib.suppress(OSError):
            self.file.close()  # closing the descriptor releases the lock


def _unfinished_name(temp: str) -> str:
    """``NAME.unfinished-N.part``, the first N that is free."""
    base = temp[: -len(PART_SUFFIX)]
    n = 1
    while os.path.lexists(f"{base}.unfinished-{n}{PART_SUFFIX}"):
        n += 1
    return f"{base}.unfinished-{n}{PART_SUFFIX}"


def _lock(fd: int) -> None:
    if fcntl is not None:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    else:  # pragma: no cover - Windows
        import msvcrt

        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)


@contextlib.contextmanager
def write_atomically(path: str | os.PathLike[str], *, binary: bool = False) -> Iterator[IO[Any]]:
    """``with write_atomically(p) as f: …`` — the whole file or nothing under ``p``."""
    pending = PendingFile(path, binary=binary)
    try:
        yield pending.file
        pending.commit()  # a full disk often shows only here, at the flush
    except BaseException:
        pending.discard()
        raise


def being_written(path: str | os.PathLike[str]) -> bool:
    """Whether a shimmerlive run holds ``path`` open for writing now (its lock is taken)."""
    if fcntl is None:  # pragma: no cover - Windows
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing the descriptor releases a lock it took
    return False


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether two paths name the same file (real paths; symlinks and ``..`` resolved)."""
    return Path(a).resolve() == Path(b).resolve()


__all__ = [
    "PART_SUFFIX",
    "PendingFile",
    "being_written",
    "part_path",
    "same_file",
    "write_atomically",
]
