"""Atomic files: checkpoints of a (gridded) train state, metrics, and saved policies.

Every file is written to a temporary sibling and moved into place with `os.replace`, so a run killed at
any moment leaves either the previous complete file or the new complete file, never a torn one.
A checkpoint also holds the identity of the run that wrote it (`run_config`, a JSON record of every
setting that shapes the result, and its hash `run_hash`), so that a resume can refuse another run's.
A file that cannot be read (truncated, damaged, not ours) is a `CorruptFileError` naming it and saying
what to do, never a bare zip, pickle or msgpack error.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pathlib
import zipfile
from typing import Any

import jax
import numpy as np
from flax import serialization

import atomicio

from ppo.networks import PolicyParams
from ppo.normalization import RunningStats

_STATE_PREFIX = "state/"
_METRICS_PREFIX = "metrics/"


# The project's one atomic write and its two formats (re-exported here).
atomic_write, write_json, write_npz = atomicio.atomic_write, atomicio.write_json, atomicio.write_npz


def _host_leaves(tree: Any) -> list[np.ndarray]:
  leaves = []
  for leaf in jax.tree.leaves(tree):
    if isinstance(leaf, jax.Array) and jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
      raise TypeError("checkpoints hold raw uint32 PRNG keys (jax.random.PRNGKey), not typed keys")
    leaves.append(np.asarray(leaf))
  return leaves


# One error for every damaged file of the project, and one way to raise it (atomicio): a caller of the
# sweep and of the clutter learner catches the same class.
CorruptFileError = atomicio.CorruptFileError
_reading = atomicio.reading


def config_hash(run_config: dict[str, Any]) -> str:
  """The SHA-256 of a run's identity record (canonical JSON)."""
  return hashlib.sha256(json.dumps(run_config, sort_keys=True).encode()).hexdigest()


@dataclasses.dataclass(frozen=True)
class CheckpointHeader:
  """What a checkpoint says about itself, read without loading the state."""

  run_config: dict[str, Any] | None  # None: written before checkpoints held it
  run_hash: str | None
  chunks_done: int


_CHECKPOINT_ADVICE = ("Restore it from a copy; or, to train this run from the start, delete it (metrics.npz holds "
                      "the metrics up to it) and run without --resume.")


def save_checkpoint(
    path: str | os.PathLike, state: Any, metrics: dict[str, np.ndarray], chunks_done: int,
    run_config: dict[str, Any] | None = None,
) -> None:
  """Writes the train state's leaves, the metrics history, the chunk count and the run's identity record
  (`run_config`, with its `config_hash`) as one atomic .npz."""
  arrays = {f"{_STATE_PREFIX}{i:05d}": leaf for i, leaf in enumerate(_host_leaves(state))}
  arrays.update({f"{_METRICS_PREFIX}{k}": np.asarray(v) for k, v in metrics.items()})
  arrays["chunks_done"] = np.asarray(chunks_done)
  if run_config is not None:
    arrays["run_config"] = np.asarray(json.dumps(run_config, sort_keys=True))
    arrays["run_hash"] = np.asarray(config_hash(run_config))
  write_npz(path, arrays)


def read_header(path: str | os.PathLike) -> CheckpointHeader:
  """The identity and progress of the checkpoint at `path` (cheap: the state is not read).

  Raises:
    CorruptFileError: if it cannot be read.
  """
  with _reading(path, "a checkpoint", _CHECKPOINT_ADVICE), np.load(path) as data:
    damaged = data.zip.testzip()  # every array's CRC-32, so that damage is found before anything compiles
    if damaged is not None:
      raise zipfile.BadZipFile(f"the CRC-32 of {damaged} does not match its data")
    run_config = json.loads(str(data["run_config"])) if "run_config" in data.files else None
    run_hash = str(data["run_hash"]) if "run_hash" in data.files else None
    return CheckpointHeader(run_config, run_hash, int(data["chunks_done"]))


def load_checkpoint(path: str | os.PathLike, template: Any) -> tuple[Any, dict[str, np.ndarray], int]:
  """Reads a checkpoint into the structure of `template` (e.g. `jax.eval_shape` of the init).

  Raises:
    CorruptFileError: if the file cannot be read.
    ValueError: if the stored leaves do not match the template's shapes and dtypes.
  """
  with _reading(path, "a checkpoint", _CHECKPOINT_ADVICE), np.load(path) as data:
    keys = sorted(k for k in data.files if k.startswith(_STATE_PREFIX))
    leaves = [data[k] for k in keys]
    metrics = {k[len(_METRICS_PREFIX):]: data[k] for k in data.files if k.startswith(_METRICS_PREFIX)}
    chunks_done = int(data["chunks_done"])
  expected, treedef = jax.tree.flatten(template)
  if len(leaves) != len(expected):
    raise ValueError(f"checkpoint {path} has {len(leaves)} state arrays, the run expects {len(expected)}")
  for i, (leaf, want) in enumerate(zip(leaves, expected)):
    if leaf.shape != tuple(want.shape) or leaf.dtype != want.dtype:
      raise ValueError(
          f"checkpoint {path}: state array {i} is {leaf.dtype}{list(leaf.shape)}, "
          f"the run expects {want.dtype}{list(want.shape)}"
      )
  return jax.tree.unflatten(treedef, leaves), metrics, chunks_done


def save_policy(
    path: str | os.PathLike, params: PolicyParams, obs_stats: RunningStats, meta: dict[str, Any]
) -> None:
  """Writes one run's policy (parameters, observation statistics) and its `meta` description."""
  payload = {
      "meta": json.dumps(meta),
      "params": serialization.to_state_dict(jax.device_get(params)),
      "obs_stats": serialization.to_state_dict(jax.device_get(obs_stats)),
  }
  atomic_write(path, lambda f: f.write(serialization.msgpack_serialize(payload)))


def load_policy(path: str | os.PathLike) -> tuple[dict[str, Any], Any, Any]:
  """Reads (meta, params state dict, obs_stats state dict) written by `save_policy`.

  Raises:
    CorruptFileError: if the file is not a policy written by `save_policy`, or is damaged.
  """
  advice = ("A sweep's best_policy.msgpack is rewritten from its checkpoint by running the sweep's command "
            "again with --resume.")
  data = pathlib.Path(path).read_bytes()
  try:
    payload = serialization.msgpack_restore(data)
    return json.loads(payload["meta"]), payload["params"], payload["obs_stats"]
  except Exception as e:  # msgpack's errors (ExtraData, UnpackValueError, ...) derive from ValueError or not
    raise CorruptFileError(f"{path} cannot be read as a saved policy ({type(e).__name__}: {e}): it is damaged "
                           f"(a truncated copy?) or not one. {advice}") from None


def load_metrics(path: str | os.PathLike) -> dict[str, np.ndarray]:
  """Every array of a sweep's metrics.npz (per metric [C, S, U], and the grid's axes).

  Raises:
    CorruptFileError: if it cannot be read.
  """
  advice = "The sweep rewrites it from its checkpoint when its command is run again with --resume."
  with _reading(path, "a sweep's metrics", advice), np.load(path) as data:
    return {k: data[k] for k in data.files}
