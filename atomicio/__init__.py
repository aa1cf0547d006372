"""One atomic file write for every package of the project (runs, checkpoints, agents, results).

`atomic_write(path, write)` calls `write(file)` on a temporary file in `path`'s directory, fsyncs it,
renames it onto `path` (`os.replace`, atomic on POSIX and Windows) and fsyncs the directory so that
the rename itself survives a power cut: a kill at any moment leaves either the previous file or the
new one, never a torn one, and no temporary file. The file gets the mode `open` would give it (0666
less the umask). `write_json` and `write_npz` are the two formats the project writes through it.

A file that still cannot be read back (a copy cut short, a disk error, another program's file) is a
`CorruptFileError` naming it and what to do, never a bare zip, zlib or pickle error: read it inside
`with reading(path, what, advice):`.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import secrets
import zipfile
import zlib
from typing import Any, Callable, Iterator

import numpy as np

__all__ = ["CorruptFileError", "atomic_write", "reading", "write_json", "write_npz"]


class CorruptFileError(ValueError):
  """A file that cannot be read as what it should be; the message names it and what to do."""


@contextlib.contextmanager
def reading(path: str | os.PathLike, what: str, advice: str) -> Iterator[None]:
  """Turns the errors of reading a damaged `path` as `what` into a CorruptFileError naming it and
  ending in `advice` (numpy's hint to pass allow_pickle=True is wrong for our files: they hold no
  objects, so one that asks is not ours). A missing file stays a FileNotFoundError."""
  try:
    yield
  except (FileNotFoundError, CorruptFileError):
    raise
  except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, KeyError, TypeError) as e:
    if isinstance(e, ValueError) and "allow_pickle" in str(e):
      e = ValueError("it holds Python objects, which no file of ours does")
    raise CorruptFileError(f"{path} cannot be read as {what} ({type(e).__name__}: {e}): it is damaged "
                           f"(a truncated copy?) or not one. {advice}") from None


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], mode: str = "wb") -> None:
  """Calls `write(file)` on a temporary file next to `path` (opened with `mode`, "wb" or "w"), then
  renames it onto `path`; the parent directories are created. An exception in `write` leaves `path`
  as it was and removes the temporary file."""
  if mode not in ("wb", "w"):
    raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
  path = pathlib.Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  # O_EXCL on a random name, as mkstemp does, but with the mode `open` gives (0666 less the umask;
  # mkstemp's 0600 would hide results from the group).
  tmp = str(path.parent / f".{path.name}.{secrets.token_hex(8)}.tmp")
  fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
  try:
    with os.fdopen(fd, mode) as f:
      write(f)
      f.flush()
      os.fsync(f.fileno())
    os.replace(tmp, path)
  except BaseException:
    if os.path.exists(tmp):
      os.unlink(tmp)
    raise
  if hasattr(os, "O_DIRECTORY"):  # make the rename itself durable
    dir_fd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
    try:
      os.fsync(dir_fd)
    finally:
      os.close(dir_fd)


def write_json(path: str | os.PathLike, obj: Any, *, indent: int = 2, allow_nan: bool = False) -> None:
  """`obj` as JSON (ending in a newline), atomically. NaN and inf are refused unless `allow_nan`
  (benchmarks record a measurement that could not be made as NaN)."""
  atomic_write(path, lambda f: f.write(json.dumps(obj, indent=indent, allow_nan=allow_nan) + "\n"),
               mode="w")


def write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray], *, compress: bool = False) -> None:
  """`arrays` as an .npz, atomically; deflated where `compress` (metrics and logs kept as results: the
  files under results/ took half the bytes; `np.load` reads both), stored where not (checkpoints and
  other per-chunk rewrites: a deflated write of a 0.4 MB metrics file took 17 ms against 2 ms)."""
  atomic_write(path, lambda f: (np.savez_compressed if compress else np.savez)(f, **arrays))
