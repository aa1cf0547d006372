"""BatchedEnv's compacted auto-reset against the reset-everything reference it replaced.

The reference below is the earlier `BatchedEnv._auto_reset`: whenever any env is done, `reset` runs for
*every* env (a second image of the whole batch for vision observations) and a `where` keeps the fresh
states of the envs that ended. The compacted auto-reset must give the same observations, episode
boundaries and states bit for bit (native backend: per-env C physics, so batch sizes cannot change the
rounding), while rendering `num_envs` images per step plus `reset_slots` per chunk of ended episodes,
counted at run time inside the compiled program.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjx_envs

N, LENGTH, STEPS = 8, 6, 14


def reference_step(env, state, action):
  """The earlier BatchedEnv.step: vmap(step), then reset all envs whenever one is done."""
  info = {k: v for k, v in state.info.items() if k != "final_obs"}
  state = jax.vmap(env.step)(state.replace(info=info), action)
  keys = jax.vmap(jax.random.split)(state.info["rng"])
  carry_rng, reset_key = keys[:, 0], keys[:, 1]

  def with_resets(state):
    fresh = jax.vmap(env.reset)(reset_key)
    done = state.done.astype(bool)

    def pick(new, old):
      return jnp.where(done.reshape(done.shape + (1,) * (old.ndim - 1)), new, old)

    return (jax.tree.map(pick, fresh.data, state.data), pick(fresh.obs, state.obs),
            jax.tree.map(pick, fresh.info, state.info))

  data, obs, info = jax.lax.cond(jnp.any(state.done > 0), with_resets,
                                 lambda s: (s.data, s.obs, s.info), state)
  return state.replace(data=data, obs=obs, info=dict(info, rng=carry_rng, final_obs=state.obs))


class ImageCounter:
  """Wraps env.image_observation in a host callback that counts the images rendered at run time."""

  def __init__(self, env):
    self.images = 0
    render = env.image_observation

    def counted(data):
      image = render(data)
      return jax.pure_callback(self._count, jax.ShapeDtypeStruct(image.shape, image.dtype), image,
                               vmap_method="broadcast_all")

    env.image_observation = counted

  def _count(self, image):
    self.images += int(np.prod(image.shape[:-3]))
    return image


def _desynchronised(batched, key):
  """A batch whose envs are at different steps of their episodes, so that they end at different steps."""
  state = batched.reset(key)
  step = jnp.arange(N, dtype=jnp.int32) % LENGTH
  return state.replace(info=dict(state.info, step=step))


@pytest.fixture(scope="module")
def env():
  # A random cube per episode (the vision tasks' fixed layout would render one image for all resets).
  return mjx_envs.make("reach_random_cube", backend="native", obs_mode="vision", episode_length=LENGTH,
                       image_size=(12, 12))


def test_compacted_auto_reset_equals_the_reference_and_renders_once(env):
  counter = ImageCounter(env)
  batched = mjx_envs.BatchedEnv(env, N)
  assert batched.reset_slots == -(-2 * N // LENGTH) + 1  # the default: ceil(2 N / length) + 1
  step = jax.jit(batched.step)
  ref_step = jax.jit(lambda s, a: reference_step(env, s, a))
  seed = int(np.random.default_rng().integers(1 << 30))
  state = _desynchronised(batched, jax.random.key(seed))
  ref = state
  actions = jax.random.uniform(jax.random.key(seed + 1), (STEPS, N, 8), minval=-1, maxval=1)
  step(state, actions[0])  # compile (its images are not counted below)
  ref_step(ref, actions[0])
  ended = 0
  for t in range(STEPS):
    before = counter.images
    state = step(state, actions[t])
    new_images = counter.images - before
    before = counter.images
    ref = ref_step(ref, actions[t])
    ref_images = counter.images - before
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(ref)):
      if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
        a, b = jax.random.key_data(a), jax.random.key_data(b)
      np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    n_done = int(np.asarray(state.done).sum())
    ended += n_done
    chunks = -(-n_done // batched.reset_slots)
    assert new_images == N + chunks * batched.reset_slots, (t, n_done)
    assert ref_images == (2 * N if n_done else N)
  assert ended >= N * STEPS // LENGTH - N  # episodes really ended, desynchronised
  assert batched.reset_slots < N


def test_reset_slots_is_checked(env):
  with pytest.raises(ValueError, match="reset_slots"):
    mjx_envs.BatchedEnv(env, 4, reset_slots=0)
  with pytest.raises(ValueError, match="num_envs"):
    mjx_envs.BatchedEnv(env, 2.5)
