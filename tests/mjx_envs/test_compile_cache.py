"""The persistent compilation cache: a second launch of the same sweep compiles nothing, the folder is the
one config.json names, the variable overrides it or turns it off."""

import json
import os
import pathlib
import re
import subprocess
import sys

import pytest

from mjx_envs import compile_cache

ROOT = pathlib.Path(__file__).resolve().parents[2]

# A sweep in a fresh process; prints the modules that missed the persistent cache (JAX names them when
# jax_explain_cache_misses is on) as one JSON line.
SWEEP = r"""
import json, logging, pathlib, sys
import mjx_envs
mjx_envs.configure_cpu()
import jax
jax.config.update("jax_explain_cache_misses", True)
import ppo
misses = []
class Misses(logging.Handler):
  def emit(self, record):
    text = record.getMessage()
    if text.startswith("PERSISTENT COMPILATION CACHE MISS for"):
      misses.append(text.split("'")[1])
logging.getLogger("jax._src.compiler").addHandler(Misses())
cfg = ppo.SweepConfig(task="point_reach", seeds=1, total_steps=2 * 8 * 20, updates_per_chunk=2,
                      ent_coefs=(float(sys.argv[2]),), task_options={"episode_length": 20}, eval_episodes=8,
                      tensorboard=False, out=pathlib.Path(sys.argv[1]),
                      ppo=ppo.PPOConfig(num_envs=8, n_steps=20, n_epochs=1, num_minibatches=2))
ppo.run_sweep(cfg, progress=False)
print("MISSES " + json.dumps(misses))
"""


def _sweep(out: pathlib.Path, cache: str, ent_coef: float) -> list[str]:
  env = dict(os.environ, PYTHONPATH=str(ROOT), **{compile_cache.ENV_VAR: cache})
  done = subprocess.run([sys.executable, "-c", SWEEP, str(out), str(ent_coef)], cwd=ROOT, env=env,
                        capture_output=True, text=True, timeout=600)
  assert done.returncode == 0, done.stderr[-3000:]
  line = [l for l in done.stdout.splitlines() if l.startswith("MISSES ")][-1]
  return json.loads(line[len("MISSES "):])


def _entries(folder: pathlib.Path) -> set[str]:
  return {p.name for p in folder.iterdir()}


def test_second_launch_of_a_sweep_compiles_nothing_and_config_names_the_folder(tmp_path, rng):
  cache = tmp_path / "cache"
  first = _sweep(tmp_path / "first", str(cache), 0.0)
  written = _entries(cache)
  # the training chunk (shard_map of vmap of run_chunk) and the evaluation are among what was written
  assert first and written and any(re.search(r"run_chunk|shmap|shard_map", n) for n in written), written
  # a new sweep over another traced value (a relaunch with other --ent-coefs) loads every one of them
  second = _sweep(tmp_path / "second", str(cache), float(rng.uniform(0.001, 0.1)))
  cached = {n.rsplit("-", 2)[0] for n in written}
  assert not cached & set(second), (cached & set(second))
  assert _entries(cache) == written  # nothing new compiled worth keeping
  for run in ("first", "second"):
    assert json.loads((tmp_path / run / "config.json").read_text())["compile_cache"] == str(cache)


def test_off_turns_the_cache_off(monkeypatch):
  monkeypatch.setenv(compile_cache.ENV_VAR, compile_cache.OFF)  # as conftest has it: nothing else changes
  assert compile_cache.configure() is None and compile_cache.current_dir() is None


def test_default_folder_is_under_the_user_cache_directory(monkeypatch, tmp_path):
  monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
  assert compile_cache.default_dir() == tmp_path / "xdg" / "clutter-rl" / "jax"
  monkeypatch.delenv("XDG_CACHE_HOME")
  assert compile_cache.default_dir() == pathlib.Path.home() / ".cache" / "clutter-rl" / "jax"


def test_a_folder_that_is_a_file_is_named(tmp_path):
  blocker = tmp_path / "file"
  blocker.write_text("")
  with pytest.raises(ValueError, match=rf"{re.escape(str(blocker))}.*{compile_cache.ENV_VAR}"):
    compile_cache.configure(blocker / "jax")
