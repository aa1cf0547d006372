"""The functional env API: registry errors, jit(vmap(step)), and fresh random auto-resets."""

import dataclasses
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_envs


def test_unknown_task_name_lists_the_registered_ones():
  with pytest.raises(ValueError, match="unknown task 'reach_random_cub'.*reach_random_cube"):
    mjx_envs.make("reach_random_cub")


def test_unknown_option_lists_the_valid_ones():
  with pytest.raises(ValueError, match="unknown option.*'episode_lenght'.*episode_length"):
    mjx_envs.make("reach_random_cube", episode_lenght=10)
  with pytest.raises(ValueError, match="unknown option.*'episode_lenght'.*episode_length"):
    mjx_envs.default_config("reach_random_cube", episode_lenght=10)


def _edit_distance(a: str, b: str) -> int:
  """Levenshtein distance by the textbook dynamic programme (the reference for the suggestions)."""
  row = list(range(len(b) + 1))
  for i, ca in enumerate(a, 1):
    prev, row[0] = row[0], i
    for j, cb in enumerate(b, 1):
      prev, row[j] = row[j], min(row[j] + 1, row[j - 1] + 1, prev + (ca != cb))
  return row[-1]


def _typos(names, rng, count):
  """(typo, name) pairs: one random deletion, insertion, substitution or swap in a random name, kept
  where that name is the only one within 2 edits of the typo (so that it is the one to suggest)."""
  letters = "abcdefghijklmnopqrstuvwxyz_"
  pairs = []
  while len(pairs) < count:
    name = names[int(rng.integers(len(names)))]
    i = int(rng.integers(len(name) - 1))
    c = letters[int(rng.integers(len(letters)))]
    typo = [name[:i] + name[i + 1:], name[:i] + c + name[i:], name[:i] + c + name[i + 1:],
            name[:i] + name[i + 1] + name[i] + name[i + 2:]][int(rng.integers(4))]
    if typo != name and [n for n in names if _edit_distance(typo, n) <= 2] == [name]:
      pairs.append((typo, name))
  return pairs


def test_a_misspelt_task_or_option_gets_a_suggestion(rng):
  """Issue 35, item 4: the error lists every name and suggests the intended one; a name close to
  none gets no suggestion."""
  names = mjx_envs.registered()
  for typo, name in _typos(names, rng, 8) + [("grasp_extration", "grasp_extraction")]:
    with pytest.raises(ValueError) as e:
      mjx_envs.make(typo)
    message = str(e.value)
    assert f"unknown task {typo!r}; did you mean {name!r}?" in message and str(names) in message, message
  task = names[int(rng.integers(len(names)))]
  fields = sorted(f.name for f in dataclasses.fields(type(mjx_envs.default_config(task))))
  for typo, name in _typos(fields, rng, 8):
    with pytest.raises(ValueError) as e:
      mjx_envs.default_config(task, **{typo: 1})
    message = str(e.value)
    assert f"did you mean {name!r} for {typo!r}?" in message and str(fields) in message, message
  with pytest.raises(ValueError) as e:
    mjx_envs.make("qqqqqqqqqq")
  assert "did you mean" not in str(e.value) and str(names) in str(e.value)
  with pytest.raises(ValueError, match=r"did you mean 'backend' for 'bakend', "
                                       r"'episode_length' for 'episode_lenght'\? valid options"):
    mjx_envs.default_config("reach_random_cube", episode_lenght=5, bakend="native", qqqqqqqq=1)


def test_default_config_applies_overrides_as_make_does():
  config = mjx_envs.default_config("grasp_extraction", episode_length=17, backend="native")
  assert config.episode_length == 17 == mjx_envs.make("grasp_extraction", episode_length=17,
                                                      backend="native").episode_length
  assert mjx_envs.default_config("grasp_extraction").episode_length == 50


def test_unknown_reward_term_is_an_error():
  with pytest.raises(ValueError, match="reward_scales name unknown term"):
    mjx_envs.make("reach_random_cube", reward_scales={"gripper_to_cub": 1.0})


def test_registered_and_sizes():
  assert "reach_random_cube" in mjx_envs.registered()
  env = mjx_envs.make("reach_random_cube")
  assert env.action_size == 8
  assert env.episode_length == 60
  assert env.observation_size == 32 + 6  # Table 3.1 robot part + cube position and zone centre


def test_batched_action_shape_is_checked():
  env = mjx_envs.BatchedEnv(mjx_envs.make("reach_random_cube"), 4)
  state = env.reset(jax.random.key(0))
  with pytest.raises(ValueError, match="action must have shape"):
    env.step(state, jnp.zeros((3, 8)))


@pytest.fixture(scope="module")
def short_rollout():
  """8 envs, 200 random steps of `jit(vmap(step))` with auto-reset, episodes of 5 steps."""
  n, steps = 8, 200
  env = mjx_envs.BatchedEnv(mjx_envs.make("reach_random_cube", episode_length=5), n)

  @jax.jit
  def rollout(key):
    state = env.reset(key)

    def body(state, k):
      action = jax.random.uniform(k, (n, env.action_size), minval=-1.0, maxval=1.0)
      nxt = env.step(state, action)
      return nxt, (nxt.obs, nxt.info["final_obs"], nxt.done, nxt.truncated, nxt.info["step"])

    return jax.lax.scan(body, state, jax.random.split(key, steps))

  return env, rollout(jax.random.key(42))


def test_vmapped_random_rollout_is_finite(short_rollout):
  env, (state, (obs, final_obs, done, truncated, step)) = short_rollout
  assert obs.shape == (200, 8, env.observation_size)
  assert np.all(np.isfinite(np.asarray(obs)))
  assert float(jnp.max(state.metrics["physics_unstable"])) == 0.0


def test_auto_reset_draws_a_fresh_random_cube(short_rollout):
  env, (_, (obs, final_obs, done, truncated, step)) = short_rollout
  obs, done, step = np.asarray(obs), np.asarray(done), np.asarray(step)
  cube = obs[..., 32:35]
  # Every 5th step the time limit ends the episode (unless it ended earlier by success).
  assert done.sum() >= 8 * 200 // 5 - 8
  assert np.all(step[done > 0] == 0)
  # Truncation is flagged apart from termination.
  assert np.all(np.asarray(truncated) <= done)
  # After each reset the cube is at a new random position: never the same one twice per env,
  # and different across envs.
  reset_cubes = [cube[t, e] for t, e in zip(*np.nonzero(done))]
  rounded = {tuple(np.round(c, 5)) for c in reset_cubes}
  assert len(rounded) == len(reset_cubes)
  # The observation before the reset is kept for bootstrapping.
  t, e = np.argwhere(done > 0)[0]
  assert not np.allclose(np.asarray(final_obs)[t, e], obs[t, e])


def test_reset_each_starts_env_i_from_key_i():
  env = mjx_envs.make("reach_random_cube", backend="native")
  batched = mjx_envs.BatchedEnv(env, 3)
  keys = jax.random.split(jax.random.key(int(np.random.default_rng().integers(2**31))), 3)
  state = jax.jit(batched.reset_each)(keys)
  for i in range(3):  # the reference: each env's own reset from its key
    np.testing.assert_array_equal(state.obs[i], jax.jit(env.reset)(keys[i]).obs)
  np.testing.assert_array_equal(state.info["final_obs"], state.obs)
  with pytest.raises(ValueError, match="3 keys"):
    batched.reset_each(keys[:2])


def test_task_options_are_typed_and_range_checked():
  """Options of the wrong type or out of range are a ValueError naming the field (issue 17, item 6:
  {"attach": "false"} turned attach on, episode_length 2.5 and solver_iterations 0 passed,
  episode_length "abc" and image_size 0 raised a TypeError naming no field)."""
  rng = np.random.default_rng()
  task = "reach_random_cube"
  bad = {
      "attach": ("false", r"attach must be true or false, got 'false'"),
      "episode_length": (float(rng.integers(1, 100)) + 0.5, r"episode_length must be an integer, got \d+\.5"),
      "solver_iterations": (0, r"solver_iterations must be >= 1, got 0"),
      "n_substeps": (-int(rng.integers(0, 5)), r"n_substeps must be >= 1"),
      "image_size": (0, r"image_size must be a list of 2 integers, got 0"),
      "image_channels": ("rgb", r"image_channels must be a list of strings, got 'rgb'"),
      "reward_scales": ({"gripper_to_cube": "2"}, r"reward_scales\['gripper_to_cube'\] must be a number"),
      "backend": ("gpu", r"backend must be one of \["),
      "timestep": (True, r"timestep must be a number, got True"),
  }
  for field, (value, message) in bad.items():
    with pytest.raises(ValueError, match=message):
      mjx_envs.default_config(task, **{field: value})
    with pytest.raises(ValueError, match=message):
      mjx_envs.make(task, **{field: value})
  for value, message in (("abc", "episode_length must be an integer, got 'abc'"),
                         (0, "episode_length must be >= 1, got 0")):
    with pytest.raises(ValueError, match=message):
      mjx_envs.default_config(task, episode_length=value)
  with pytest.raises(ValueError, match=r"image_size\[1\] must be an integer, got 'a'"):
    mjx_envs.default_config(task, image_size=[8, "a"])
  with pytest.raises(ValueError, match=r"image_size must be \(height, width\), each >= 1, got \(0, 8\)"):
    mjx_envs.default_config(task, image_size=[0, 8])
  with pytest.raises(ValueError, match="max_speed must be > 0"):
    mjx_envs.default_config("point_reach", max_speed=0)
  # JSON's spellings of the right types are taken, as the field's type.
  length = int(rng.integers(1, 100))
  config = mjx_envs.default_config(task, attach=True, image_size=[8, 12], timestep=1, episode_length=length,
                                   reward_scales={"gripper_to_cube": 2})
  assert config.attach is True and config.image_size == (8, 12) and config.episode_length == length
  assert isinstance(config.timestep, float) and config.reward_scales == {"gripper_to_cube": 2.0}


def test_every_task_default_config_is_of_its_declared_types():
  """The checker accepts every registered task's defaults unchanged (the annotations say what they hold)."""
  import dataclasses  # pylint: disable=import-outside-toplevel

  from mjx_envs import options

  for task in mjx_envs.registered():
    config = mjx_envs.default_config(task)
    values = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    assert options.typed(type(config), values) == values, task
    config.validate()


def test_no_warp_message_without_warp_lang():
  """Without warp-lang every start printed MJX's "Failed to import warp" (issue 17, item 11): the
  import and a native env now say nothing, and only asking for backend="warp" fails, saying what to
  install. warp-lang is hidden from a fresh interpreter (None in sys.modules)."""
  code = (
      "import sys; sys.modules['warp'] = None\n"
      "import mjx_envs, ppo, clutter, kernel_rl\n"
      "mjx_envs.make('reach_random_cube', backend='native')\n"
      "try:\n"
      "  mjx_envs.make('reach_random_cube', backend='warp')\n"
      "except ValueError as e:\n"
      "  print('ERROR:', e)\n"
  )
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                       cwd=pathlib.Path(__file__).parents[2])
  assert out.returncode == 0, out.stderr[-3000:]
  assert "Failed to import" not in out.stdout + out.stderr, out.stdout + out.stderr
  assert out.stdout.startswith("ERROR: backend 'warp' needs the warp-lang package"), out.stdout
