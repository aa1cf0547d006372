"""A sweep's output folder: held by one process at a time, and checked before anything compiles.

`claim(out, resume, run_config, num_chunks)` does, in this order and before any program is built:

1. `out` must be a folder that can be written (created if missing; a file, or a folder this user may
   not write, is refused);
2. an exclusive lock on `out/.lock` (`fcntl.flock`), so that a second process on the same folder is
   refused at once, naming the process that holds it; the lock is the process's until `release()`, and
   the OS drops it when the process ends, however it ends (kill -9 included), so it is never stale;
3. a checkpoint in `out` is continued only with `resume`, and only if it was written by this very run:
   the identity record in the checkpoint (`ppo.checkpoint.config_hash` of every setting that shapes the
   result) must equal this run's, and it may not be further along than the run has chunks.

So two sweeps started on one folder cannot interleave their files, and a resume cannot continue (or
relabel) another run's checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any

from atomicio import lock
from ppo import checkpoint

LOCK_NAME = lock.LOCK_NAME
CHECKPOINT_NAME = "checkpoint.npz"
OutputInUseError = lock.FolderInUseError  # another process holds the output folder


@dataclasses.dataclass
class RunDir:
  """A claimed output folder; `resuming` says whether its checkpoint is to be continued."""

  path: pathlib.Path
  resuming: bool
  _lock: lock.FolderLock | None = None

  @property
  def released(self) -> bool:
    return self._lock is None or self._lock.released

  def release(self) -> None:
    """Lets another process take the folder (also done by the OS when this process ends)."""
    if self._lock is not None:
      self._lock.release()


def claim(out: pathlib.Path, resume: bool, run_config: dict[str, Any], num_chunks: int) -> RunDir:
  """Checks and locks `out` for the run whose identity record is `run_config` (see the module docstring).

  Raises:
    NotADirectoryError: if `out` is a file.
    PermissionError: if `out` cannot be created or written.
    OutputInUseError: if another process holds `out`.
    FileExistsError: if `out` holds a checkpoint and `resume` is False.
    ValueError: if the checkpoint is another run's, or further along than this run.
    ppo.checkpoint.CorruptFileError: if the checkpoint cannot be read.
  """
  out = pathlib.Path(out)
  if out.exists() and not out.is_dir():
    raise NotADirectoryError(f"--out {out} is a file, not a folder: choose another --out")
  try:
    out.mkdir(parents=True, exist_ok=True)
    held = lock.hold(out)  # OutputInUseError at once if another process holds it
  except OSError as e:
    raise PermissionError(f"--out {out} cannot be written ({e.strerror}): choose a folder you can write, "
                          f"or fix its permissions") from None
  run = RunDir(out, resuming=False, _lock=held)
  try:
    run.resuming = _check_checkpoint(out, resume, run_config, num_chunks)
  except BaseException:
    run.release()
    raise
  return run


def _check_checkpoint(out: pathlib.Path, resume: bool, run_config: dict[str, Any], num_chunks: int) -> bool:
  path = out / CHECKPOINT_NAME
  if not path.exists():
    return False
  if not resume:
    raise FileExistsError(f"{out} already holds a run: pass --resume to continue it, or choose another --out")
  header = checkpoint.read_header(path)
  if header.run_hash is None:
    raise ValueError(f"{path} predates the run records that checkpoints hold, so it cannot be checked to "
                     f"be this run's: resume it with the version of this code that wrote it, or choose "
                     f"another --out")
  if header.run_hash != checkpoint.config_hash(run_config):
    changed = _differences(header.run_config or {}, run_config)
    raise ValueError(f"--resume of another run: {path} was written with other settings ({'; '.join(changed)}). "
                     f"Resume it with the settings it was written with, or choose another --out")
  if header.chunks_done > num_chunks:
    raise ValueError(f"{path} is further along ({header.chunks_done} chunks done) than this run has chunks "
                     f"({num_chunks}): it is not this run's checkpoint; choose another --out")
  return True


def _differences(stored: Any, current: Any, prefix: str = "") -> list[str]:
  """'key: stored there, current here' for every leaf that differs between two JSON records."""
  if isinstance(stored, dict) and isinstance(current, dict):
    out = []
    for key in sorted(set(stored) | set(current)):
      out += _differences(stored.get(key), current.get(key), f"{prefix}{key}.")
    return out
  if stored != current:
    return [f"{prefix[:-1]}: {json.dumps(stored)} there, {json.dumps(current)} here"]
  return []
