"""The model zoo: one trained policy per task, shipped with the repository as data.

    zoo/index.json                        one entry per task (the fields of `Entry`)
    zoo/<task>/best_policy.msgpack        the policy, with its PPOConfig, task and task options

A zoo folder is a run directory as far as `scripts/evaluate.py --policy` and `scripts/render.py
--policy` are concerned (they read the `best_policy.msgpack` inside it), and `ppo.load_policy` loads
its file. `add_entry` puts a trained policy in: it copies the file, measures the deterministic policy
on fresh episodes of the task (the current code, native backend on the CPU) and writes the index
atomically, the training numbers taken from the `scripts/curriculum.py` row that made the policy.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from typing import Any

import jax

import atomicio
import mjx_envs
from ppo import checkpoint
from ppo.evaluate import evaluate, load

ROOT = pathlib.Path(__file__).resolve().parents[1] / "zoo"  # the repository's zoo/ (an editable install)
POLICY_FILE = "best_policy.msgpack"


@dataclasses.dataclass(frozen=True)
class Entry:
  """One zoo policy and where its numbers come from."""

  task: str
  """Registered task (mjx_envs.registered()); the policy lives in zoo/<task>/."""
  task_options: dict[str, Any]
  """The task options it was trained with (as stored in the policy file)."""
  backend: str
  """Physics backend it was trained on."""
  seeds: list[int]
  """The seeds trained (one per task for the zoo: not a spread, see docs/results.md for those)."""
  env_steps: int
  """Env steps the policy was trained for."""
  init_from: str | None
  """The policy its training started from (ppo.transfer), or None for fresh networks."""
  train_success: float
  """Training success: the stochastic policy's episodes over the last 10 % of updates."""
  deterministic_success: float
  """Success of the deterministic policy over `eval_episodes` fresh episodes of the current code."""
  eval_episodes: int
  """Fresh episodes behind `deterministic_success`."""
  eval_seed: int
  """Seed of those episodes' initial states (a test draws others)."""
  command: str
  """The command that trained it."""

  @property
  def policy(self) -> pathlib.Path:
    """The policy file, relative to the zoo folder."""
    return pathlib.Path(self.task) / POLICY_FILE


_FIELD_TYPES = {f.name: f.type for f in dataclasses.fields(Entry)}


def _check(entry: dict[str, Any], where: str) -> Entry:
  """The index entry `entry` as an Entry; a ValueError naming `where`, the field and what is allowed."""
  missing = sorted(set(_FIELD_TYPES) - set(entry))
  unknown = sorted(set(entry) - set(_FIELD_TYPES))
  if missing or unknown:
    raise ValueError(f"{where}: fields missing {missing}, unknown {unknown}; an entry has exactly "
                     f"{sorted(_FIELD_TYPES)}")
  registered = mjx_envs.registered()
  if entry["task"] not in registered:
    raise ValueError(f"{where}: task {entry['task']!r} is not registered; registered tasks: {registered}")
  for name in ("train_success", "deterministic_success"):
    value = entry[name]
    if not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
      raise ValueError(f"{where}: {name} must be a number in [0, 1], got {value!r}")
  for name in ("env_steps", "eval_episodes", "eval_seed"):
    if not isinstance(entry[name], int) or entry[name] < (0 if name == "eval_seed" else 1):
      raise ValueError(f"{where}: {name} must be a positive integer, got {entry[name]!r}")
  if not isinstance(entry["task_options"], dict):
    raise ValueError(f"{where}: task_options must be a JSON object, got {entry['task_options']!r}")
  if entry["backend"] != entry["task_options"].get("backend"):
    raise ValueError(f"{where}: backend {entry['backend']!r} differs from task_options' "
                     f"{entry['task_options'].get('backend')!r}")
  if not entry["seeds"] or not all(isinstance(s, int) for s in entry["seeds"]):
    raise ValueError(f"{where}: seeds must be a non-empty list of integers, got {entry['seeds']!r}")
  if not isinstance(entry["command"], str) or not entry["command"].startswith("python "):
    raise ValueError(f"{where}: command must be the python command that trained it, got {entry['command']!r}")
  return Entry(**entry)


def read_index(root: str | os.PathLike = ROOT) -> list[Entry]:
  """The entries of `root`/index.json, checked: fields, registered tasks, one entry per task, and every
  entry's policy file present and trained on its task with its options.

  Raises:
    FileNotFoundError: no index or a policy file missing. ValueError: a bad field, naming it.
  """
  root = pathlib.Path(root)
  path = root / "index.json"
  with atomicio.reading(path, "a zoo index (JSON)", "Restore zoo/index.json from git."):
    raw = json.loads(path.read_text())
  if not isinstance(raw, dict) or not isinstance(raw.get("entries"), list):
    raise ValueError(f"{path}: expected a JSON object with a list 'entries', got {type(raw).__name__}")
  entries, seen = [], set()
  for i, item in enumerate(raw["entries"]):
    where = f"{path} entries[{i}]"
    if not isinstance(item, dict):
      raise ValueError(f"{where}: an entry is a JSON object, got {item!r}")
    entry = _check(item, where)
    if entry.task in seen:
      raise ValueError(f"{where}: task {entry.task!r} has two entries; keep one per task")
    seen.add(entry.task)
    meta, _, _ = checkpoint.load_policy(root / entry.policy)
    if meta.get("task") != entry.task or meta.get("task_options", {}) != entry.task_options:
      raise ValueError(f"{where}: {root / entry.policy} was trained on {meta.get('task')!r} with "
                       f"{meta.get('task_options')}, the entry says {entry.task!r} with {entry.task_options}")
    entries.append(entry)
  return entries


def _write_index(root: pathlib.Path, entries: list[Entry]) -> None:
  items = [dataclasses.asdict(e) for e in sorted(entries, key=lambda e: e.task)]
  checkpoint.write_json(root / "index.json", {
      "about": "One trained policy per task (one seed each, not a spread over seeds): zoo/<task>/"
               "best_policy.msgpack. deterministic_success is measured on eval_episodes fresh episodes "
               "of the current code on the CPU (native backend); train_success is the training run's "
               "stochastic policy over its last 10 % of updates.",
      "entries": items,
  })


def add_entry(row_path: str | os.PathLike, policy_path: str | os.PathLike, root: str | os.PathLike = ROOT,
              eval_episodes: int = 200, eval_seed: int = 2026) -> Entry:
  """Puts the policy `policy_path`, trained by the curriculum row `row_path` (its JSON), in the zoo
  `root`, replacing the task's entry if there is one, and returns its entry.

  Raises:
    ValueError: the row and the policy disagree on the task or options, or the row has several runs.
  """
  row = json.loads(pathlib.Path(row_path).read_text())
  policy = load(policy_path)
  task, options = policy.meta["task"], policy.meta.get("task_options", {})
  if row["task"] != task or row["task_options"] != options:
    raise ValueError(f"{row_path} trained {row['task']!r} with {row['task_options']}, but {policy_path} "
                     f"holds {task!r} with {options}: give the row of the run that wrote the policy")
  if len(row["configs"]) != 1 or len(row["best"]["train_final_success_per_seed"]) != 1:
    raise ValueError(f"{row_path} holds {row['runs']} runs; a zoo entry is one run (--seeds 1, one "
                     "entropy coefficient and clip range)")
  result = evaluate(policy.make_env(eval_episodes), policy, jax.random.PRNGKey(eval_seed), eval_episodes)
  train = row["best"]["train_final_success_per_seed"][0]
  entry = Entry(
      task=task, task_options=options, backend=options.get("backend", "auto"),
      seeds=[int(policy.meta.get("seed", row.get("seeds", [0])[0]))], env_steps=int(row["env_steps_per_run"]),
      init_from=row.get("init_policy"), train_success=round(float(train), 4) if train is not None else 0.0,
      deterministic_success=round(result["success_rate"], 4), eval_episodes=eval_episodes, eval_seed=eval_seed,
      command=row["command"])
  root = pathlib.Path(root)
  checkpoint.atomic_write(root / entry.policy, lambda f: f.write(pathlib.Path(policy_path).read_bytes()))
  others = [e for e in read_index(root) if e.task != task] if (root / "index.json").exists() else []
  _write_index(root, others + [entry])
  return entry


def successes(entry: Entry) -> int:
  """The successful episodes behind `entry.deterministic_success`."""
  return round(entry.deterministic_success * entry.eval_episodes)


__all__ = ["Entry", "POLICY_FILE", "ROOT", "add_entry", "read_index", "successes"]
