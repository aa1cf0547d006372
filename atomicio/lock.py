"""One process per output folder: an exclusive lock on `<folder>/.lock` (`fcntl.flock`).

    held = lock.hold(folder)     # FolderInUseError at once if another process holds it
    ...                          # write the run's files
    held.release()               # or let the process end: the OS drops the lock however it ends

The lock belongs to the open file, so a second `hold` of the same folder is refused within one
process too; the OS drops it when the process ends, kill -9 included, so it is never stale. The
holder writes who it is (pid, host, command line) into the file, which the refusal quotes. Used by
the sweep (`ppo.run_dir.claim`) and the clutter experiment (`clutter.experiment.run`).
"""

from __future__ import annotations

import errno
import fcntl
import os
import pathlib
import socket
import sys

LOCK_NAME = ".lock"


class FolderInUseError(RuntimeError):
  """Another process holds the output folder."""


class FolderLock:
  """A held folder; `release()` lets another process take it."""

  def __init__(self, folder: pathlib.Path, fd: int):
    self.folder, self._fd = folder, fd

  @property
  def released(self) -> bool:
    return self._fd is None

  def release(self) -> None:
    if self._fd is not None:
      fcntl.flock(self._fd, fcntl.LOCK_UN)
      os.close(self._fd)
      self._fd = None

  def __enter__(self) -> "FolderLock":
    return self

  def __exit__(self, *exc) -> None:
    self.release()


def hold(folder: str | os.PathLike, flag: str = "--out") -> FolderLock:
  """Locks the existing `folder` for this process (`flag`: how the user named it, for the message).

  Raises:
    FolderInUseError: if another process (or another `hold` in this one) holds it, naming the
      folder and the holder.
    OSError: if the lock file cannot be created (the folder is missing or not writable).
  """
  folder = pathlib.Path(folder)
  fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
  try:
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
  except OSError as e:
    holder = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "unknown"
    os.close(fd)
    if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
      raise
    raise FolderInUseError(f"{flag} {folder} is in use by another process ({holder}): two runs in one "
                           f"folder would mix their files. Wait for it to end, or choose another "
                           f"{flag}") from None
  os.ftruncate(fd, 0)
  os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}: {' '.join(sys.argv)}".encode(), 0)
  return FolderLock(folder, fd)
