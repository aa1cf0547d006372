"""Brax and MuJoCo Playground interop, both ways.

**Our tasks under Brax's trainer.** `BraxEnv` is a task as a `brax.envs.Env`; pass
`wrap_for_training` as `wrap_env_fn`, so that Brax's trainer gets our auto-reset to *fresh random*
initial states (Brax's own `AutoResetWrapper` returns every env to the first state it drew):

    from brax.training.agents.ppo import train as brax_ppo
    env = BraxEnv("reach_random_cube", backend="native")
    with brax_trainer_compat():
      make_policy, params, metrics = brax_ppo.train(
          environment=env, wrap_env_fn=wrap_for_training, episode_length=env.episode_length,
          num_timesteps=1_000_000, num_envs=256, ...)

Brax 0.14's trainers call `jax.device_put_replicated`, which JAX 0.10 removed (google/brax#671),
so on the JAX versions this project supports, call them inside `with brax_trainer_compat():` (a
replacement, present only while the block runs); `wrap_for_training` says so with a clear error
otherwise. The adapter's own code uses no removed or deprecated API.

Brax's trainers also run with their default wrapping (`brax.envs.training.wrap`, no `wrap_env_fn`;
its auto-reset returns to a cached first state). `BraxEnv.step` updates `state.metrics` with the task's
and keeps what wrappers added (`EvalWrapper`'s `reward`).

`BraxEnv.step` reports `done` for a termination only (success, failure, unstable physics), as Brax
envs do: the time limit is the `episode_length` given to Brax, which must equal the task's. All of our state (physics and `info`) is the Brax
`pipeline_state`, so Brax's own wrappers (whose reset restores `pipeline_state` and `obs`) also
keep it consistent.

**Brax / Playground envs under our PPO.** `FromBrax(env, episode_length)` is any object with Brax's
`reset(rng)` / `step(state, action)` returning a state with `obs`, `reward`, `done` and `metrics`
(a `brax.envs.Env`, or a MuJoCo Playground `MjxEnv`) as our `mjx_envs.Env`, so `ppo.make_train`
and `BatchedEnv` train it:

    from mujoco_playground import registry
    pick = registry.load("PandaPickCube", config_overrides={"impl": "jax"})
    env = FromBrax(pick, episode_length=150)
    trainer = ppo.make_train(env, ppo.PPOConfig(num_envs=1024), total_steps=10_000_000)
"""

from __future__ import annotations

import contextlib
from typing import Any

import jax
import jax.numpy as jnp
from brax import envs as brax_envs

import mjx_envs
from mjx_envs.interop import resolve_task

_TRAINER_NEEDS = (
    "Brax's trainers (brax.training.agents.*.train, brax 0.14) call jax.device_put_replicated, which "
    "this JAX ({version}) no longer has (removed in JAX 0.10; google/brax#671). Call the trainer "
    "inside `with mjx_envs.interop.brax_env.brax_trainer_compat():`, which provides a replacement "
    "while the block runs, or install jax<=0.9.2."
)


def _device_put_replicated(tree: Any, devices: list) -> Any:
  """A replacement for the removed `jax.device_put_replicated`: every leaf stacked once per device
  along a new leading axis (the axis Brax's `pmap` maps; `pmap` places each slice on its device)."""
  return jax.tree.map(lambda x: jnp.stack([jnp.asarray(x)] * len(devices)), tree)


@contextlib.contextmanager
def brax_trainer_compat():
  """Lets Brax 0.14's trainers run on a JAX without `jax.device_put_replicated`.

  While the block runs, `jax.device_put_replicated` is a replacement that stacks a copy per
  device (only where JAX lacks it; it is removed again on exit). Nothing else is changed, and this
  project's own code never calls it.
  """
  if hasattr(jax, "device_put_replicated"):
    yield
    return
  jax.device_put_replicated = _device_put_replicated
  try:
    yield
  finally:
    del jax.device_put_replicated


def require_brax_trainer() -> None:
  """Raises RuntimeError, saying what is needed, where Brax's trainers cannot run as things stand."""
  if not hasattr(jax, "device_put_replicated"):
    raise RuntimeError(_TRAINER_NEEDS.format(version=jax.__version__))


def _our_state(state: brax_envs.State, truncated: jax.Array) -> mjx_envs.State:
  physics = state.pipeline_state
  return mjx_envs.State(physics["data"], state.obs, state.reward, state.done, truncated,
                        state.metrics, physics["info"])


def _pipeline_state(state: mjx_envs.State) -> dict[str, Any]:
  return {"data": state.data, "info": state.info}


class BraxEnv(brax_envs.Env):
  """One of our tasks as a `brax.envs.Env` (see the module docstring).

  Args:
    task: a registered task name (`mjx_envs.make(task, **options)`) or an `Env`.
    **options: task config overrides, e.g. `backend="native"`.
  """

  def __init__(self, task: str | mjx_envs.Env, **options):
    self.task = resolve_task(task, options)

  def reset(self, rng: jax.Array) -> brax_envs.State:
    state = self.task.reset(rng)
    return brax_envs.State(_pipeline_state(state), state.obs, state.reward, state.done,
                           dict(state.metrics), {})

  def step(self, state: brax_envs.State, action: jax.Array) -> brax_envs.State:
    stepped = self.task.step(_our_state(state, jnp.zeros_like(state.done)), action)
    terminated = stepped.done * (1.0 - stepped.truncated)
    # Metrics updated, not replaced: Brax's wrappers add their own (EvalWrapper: `reward`), and a scan
    # over the step needs the same keys in as out.
    return state.replace(pipeline_state=_pipeline_state(stepped), obs=stepped.obs,
                         reward=stepped.reward, done=terminated, metrics={**state.metrics, **stepped.metrics})

  observation_size = property(lambda self: self.task.observation_size)
  action_size = property(lambda self: self.task.action_size)
  backend = property(lambda self: getattr(getattr(self.task, "config", None), "backend", "jax"))

  @property
  def episode_length(self) -> int:
    return self.task.episode_length


class _FreshResetTraining(brax_envs.Env):
  """A batch of `BraxEnv`s for Brax's trainer: our `BatchedEnv` (time limit, fresh auto-reset)
  with the `info` that Brax's `EpisodeWrapper` keeps (`steps`, `truncation`, `episode_done`,
  `episode_metrics`), read by Brax's PPO and evaluator. The batch size is that of the keys."""

  def __init__(self, env: BraxEnv):
    self.env = env

  observation_size = property(lambda self: self.env.observation_size)
  action_size = property(lambda self: self.env.action_size)
  backend = property(lambda self: self.env.backend)
  unwrapped = property(lambda self: self.env)

  def reset(self, rng: jax.Array) -> brax_envs.State:
    state = mjx_envs.BatchedEnv(self.env.task, rng.shape[0]).reset_each(rng)
    zeros = jnp.zeros(rng.shape[0])
    episode_metrics = {"sum_reward": zeros, "length": zeros, **{k: zeros for k in state.metrics}}
    info = {"steps": zeros, "truncation": zeros, "episode_done": zeros,
            "episode_metrics": episode_metrics}
    return brax_envs.State(_pipeline_state(state), state.obs, state.reward, state.done,
                           dict(state.metrics), info)

  def step(self, state: brax_envs.State, action: jax.Array) -> brax_envs.State:
    batched = mjx_envs.BatchedEnv(self.env.task, action.shape[0])
    stepped = batched.step(_our_state(state, state.info["truncation"]), action)
    # As Brax's EpisodeWrapper and AutoResetWrapper: counts restart after a finished episode.
    keep = 1.0 - state.info["episode_done"]
    sums = {k: v * keep for k, v in state.info["episode_metrics"].items()}
    sums["sum_reward"] = sums["sum_reward"] + stepped.reward
    sums["length"] = sums["length"] + 1.0
    for k, v in stepped.metrics.items():
      sums[k] = sums[k] + v
    info = dict(state.info, steps=state.info["steps"] * keep + 1.0, truncation=stepped.truncated,
                episode_done=stepped.done, episode_metrics=sums)
    return state.replace(pipeline_state=_pipeline_state(stepped), obs=stepped.obs,
                         reward=stepped.reward, done=stepped.done,
                         metrics={**state.metrics, **stepped.metrics}, info=info)


def wrap_for_training(env: BraxEnv, episode_length: int, action_repeat: int = 1,
                      randomization_fn=None) -> brax_envs.Env:
  """Brax's `wrap_env_fn` for our tasks: batched, time-limited, reset to fresh random states.

  Raises:
    RuntimeError: where Brax's trainer cannot run on the installed JAX (`require_brax_trainer`).
    ValueError: for what the adapter does not do (another episode length, action repeat, domain
      randomisation), or an env that is not a `BraxEnv`.
  """
  require_brax_trainer()
  if not isinstance(env, BraxEnv):
    raise ValueError(f"wrap_for_training wraps a BraxEnv (one of our tasks), got {type(env).__name__}")
  if episode_length != env.episode_length:
    raise ValueError(
        f"episode_length={episode_length} differs from the task's {env.episode_length}: build the "
        f"task with episode_length={episode_length}, or pass episode_length=env.episode_length")
  if action_repeat != 1:
    raise ValueError(f"action_repeat must be 1 (a control step is the task's), got {action_repeat}")
  if randomization_fn is not None:
    raise ValueError("domain randomisation (randomization_fn) is not supported for our tasks")
  return _FreshResetTraining(env)


class FromBrax(mjx_envs.Env):
  """A Brax or MuJoCo Playground env as our `Env` (see the module docstring).

  Args:
    env: has `reset(rng)`, `step(state, action)`, `observation_size`, `action_size`; its states
      have `obs`, `reward`, `done` (termination) and `metrics`.
    episode_length: the time limit (Brax envs have none of their own).
    success_metric: the name of the env's metric that is 1 on success (our `success`); None: 0.
    obs_key: for an env with dict observations, the entry to observe (e.g. Playground's "state").
  """

  def __init__(self, env: Any, episode_length: int, success_metric: str | None = None,
               obs_key: str | None = None):
    if episode_length < 1:
      raise ValueError(f"episode_length must be >= 1, got {episode_length}")
    self.env = env
    self._episode_length = int(episode_length)
    self.success_metric = success_metric
    self.obs_key = obs_key
    first = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    if success_metric is not None and success_metric not in first.metrics:
      raise ValueError(f"the env has no metric {success_metric!r}; metrics: {sorted(first.metrics)}")
    self._observation_size = int(self._observe(first.obs).shape[-1])

  observation_size = property(lambda self: self._observation_size)
  action_size = property(lambda self: int(self.env.action_size))
  episode_length = property(lambda self: self._episode_length)

  def _observe(self, obs) -> jax.Array:
    if isinstance(obs, dict):
      if self.obs_key not in obs:
        raise ValueError(f"the env observes a dict {sorted(obs)}: pass obs_key=one of them")
      obs = obs[self.obs_key]
    return obs

  def _metrics(self, metrics: dict[str, jax.Array]) -> dict[str, jax.Array]:
    out = {k: jnp.asarray(v, jnp.float32) for k, v in metrics.items()}
    out["success"] = out[self.success_metric] if self.success_metric else jnp.zeros(())
    return out

  def reset(self, key: jax.Array) -> mjx_envs.State:
    key, env_key = jax.random.split(key)
    inner = self.env.reset(env_key)
    zero = jnp.zeros(())
    info = {"step": jnp.zeros((), jnp.int32), "rng": key}
    return mjx_envs.State(inner, self._observe(inner.obs), zero, zero, zero,
                          self._metrics(inner.metrics), info)

  def step(self, state: mjx_envs.State, action: jax.Array) -> mjx_envs.State:
    mjx_envs.check_action(action, self.action_size)
    inner = self.env.step(state.data, action)
    step = state.info["step"] + 1
    terminated = jnp.asarray(inner.done, jnp.float32) > 0
    truncated = (step >= self._episode_length) & ~terminated
    return state.replace(
        data=inner, obs=self._observe(inner.obs), reward=jnp.asarray(inner.reward, jnp.float32),
        done=(terminated | truncated).astype(jnp.float32), truncated=truncated.astype(jnp.float32),
        metrics=self._metrics(inner.metrics), info=dict(state.info, step=step))
