"""Our tasks as Gymnasium environments: one `Env`, and a `VectorEnv` stepped as one batch.

    env = GymEnv("grasp_extraction", backend="native")           # gymnasium.Env
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    venv = GymVectorEnv("reach_random_cube", num_envs=64, backend="native")  # gymnasium VectorEnv

Both hold the task's state on the JAX device and step it with one jitted call (`Env.step`, or
`BatchedEnv.step` for all `num_envs` at once: no Python loop over environments). Observations are
float32 arrays, actions float32 in [-1, 1]^action_size (the task clips them).

Episode ends follow Gymnasium: `terminated` is success, failure or unstable physics; `truncated` is
the task's time limit. `GymEnv` stops there (call `reset`). `GymVectorEnv` resets finished
environments itself, to fresh random initial states (never a cached one), in either of Gymnasium
1.x's autoreset modes (`autoreset_mode`, https://farama.org/Vector-Autoreset-Mode), with the infos
that Gymnasium's own `SyncVectorEnv` gives in that mode:

* `SAME_STEP` (default, as `BatchedEnv`): a finished env's returned observation is the new episode's
  first; `infos["final_obs"]` (an object array, the finished episode's last observation where
  `infos["_final_obs"]`, None elsewhere) and `infos["final_info"]` (that step's info, batched, with
  its own `_key` masks; `infos["_final_info"]` says which envs have one) hold what ended. The envs
  that did not finish have their step's info at the top level (masked `_key`), the finished ones
  their reset's, which is empty.
* `NEXT_STEP`: the step that ends an episode returns its last observation and info; the next `step`
  ignores that env's action and returns the new episode's first observation, reward 0, neither
  terminated nor truncated, and an empty info (masks False).

A step's info carries the task's metrics (reward terms, `success`, flags) as floats, and
`is_success` (the name Stable-Baselines3 reads) equal to `success`.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.vector import AutoresetMode

import mjx_envs
from mjx_envs.interop import resolve_task


def _spaces(env: mjx_envs.Env) -> tuple[gymnasium.spaces.Box, gymnasium.spaces.Box]:
  observation = gymnasium.spaces.Box(-np.inf, np.inf, (env.observation_size,), np.float32)
  action = gymnasium.spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
  return observation, action


def _seed_key(seed: int | None) -> jax.Array:
  if seed is None:
    seed = int(np.random.SeedSequence().generate_state(1)[0])
  return jax.random.PRNGKey(seed)


class GymEnv(gymnasium.Env):
  """One task as a `gymnasium.Env` (no auto-reset: `reset` after `terminated` or `truncated`).

  Args:
    task: a registered task name (built with `mjx_envs.make(task, **options)`) or an `Env`.
    **options: task config overrides, e.g. `backend="native"`, `episode_length=30`.
  """

  metadata = {"render_modes": []}

  def __init__(self, task: str | mjx_envs.Env, **options):
    self.task = resolve_task(task, options)
    self.observation_space, self.action_space = _spaces(self.task)
    self._reset = jax.jit(self.task.reset)
    self._step = jax.jit(self.task.step)
    self._key = None
    self._state = None

  def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
    """Starts a fresh episode; `seed` restarts the key stream (None: continue it, or draw one)."""
    super().reset(seed=seed)
    if seed is not None or self._key is None:
      self._key = _seed_key(seed)
    self._key, key = jax.random.split(self._key)
    self._state = self._reset(key)
    return np.array(self._state.obs, np.float32), {}

  def step(self, action):
    """One control step -> (obs [D], reward, terminated, truncated, info with the metrics)."""
    if self._state is None:
      raise RuntimeError("call reset() before step()")
    action = np.asarray(action, np.float32)
    mjx_envs.check_action(action, self.task.action_size)  # as the core env: no reshaping of (2, 4) to (8,)
    action = jnp.asarray(action)
    self._state = s = self._step(self._state, action)
    obs, reward, done, truncated, metrics = jax.device_get(
        (s.obs, s.reward, s.done, s.truncated, s.metrics))
    info = {k: float(v) for k, v in metrics.items()}
    info["is_success"] = bool(metrics["success"] > 0)
    terminated = bool(done > 0 and truncated == 0)
    return np.array(obs, np.float32), float(reward), terminated, bool(truncated > 0), info

  @property
  def state(self) -> mjx_envs.State:
    """The task's current `State` (on the JAX device), e.g. for a scripted policy or rendering."""
    return self._state


class GymVectorEnv(gymnasium.vector.VectorEnv):
  """`num_envs` copies of a task as one `gymnasium.vector.VectorEnv` over `mjx_envs.BatchedEnv`.

  Args:
    task: a registered task name or an `Env`.
    num_envs: environments stepped side by side in one jitted call.
    autoreset_mode: `AutoresetMode.SAME_STEP` or `NEXT_STEP` (or their values "SameStep", "NextStep");
      see the module docstring.
    **options: task config overrides (as `GymEnv`).
  """

  def __init__(self, task: str | mjx_envs.Env, num_envs: int,
               autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP, **options):
    try:
      mode = AutoresetMode(autoreset_mode)
    except ValueError:
      mode = None
    if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
      raise ValueError(f"autoreset_mode must be AutoresetMode.SAME_STEP or NEXT_STEP (the batch always "
                       f"resets finished envs), got {autoreset_mode!r}")
    self.metadata = {"autoreset_mode": mode}
    self.task = resolve_task(task, options)
    self.batched = mjx_envs.BatchedEnv(self.task, num_envs)
    self.num_envs = self.batched.num_envs
    self.single_observation_space, self.single_action_space = _spaces(self.task)
    self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space,
                                                                num_envs)
    self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
    self._reset = jax.jit(self.batched.reset)
    self._step = jax.jit(self.batched.step if mode == AutoresetMode.SAME_STEP else self._step_or_hold)
    self._key = None
    self._state = None
    self._resetting = np.zeros(self.num_envs, bool)  # NEXT_STEP: envs whose next step is their reset

  @property
  def autoreset_mode(self) -> AutoresetMode:
    return self.metadata["autoreset_mode"]

  def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
    """Fresh episodes in every environment (`seed` as `GymEnv.reset`; a list takes its first)."""
    if isinstance(seed, (list, tuple)):
      seed = seed[0]
    if seed is not None or self._key is None:
      self._key = _seed_key(seed)
    self._key, key = jax.random.split(self._key)
    self._state = self._reset(key)
    self._resetting[:] = False
    return np.array(self._state.obs, np.float32), {}

  def step(self, actions):
    """Steps every env ([num_envs, A] actions) -> (obs, reward, terminated, truncated, infos), each
    [num_envs]; finished envs restart as `autoreset_mode` says (see the module docstring)."""
    if self._state is None:
      raise RuntimeError("call reset() before step()")
    actions = np.asarray(actions, np.float32)
    if actions.shape != self.action_space.shape:  # never reshaped: a flat or transposed batch is a mistake
      raise ValueError(f"actions must have shape {self.action_space.shape} (num_envs, action_size), "
                       f"got {actions.shape}")
    actions = jnp.asarray(actions)
    resetting = self._resetting.copy()
    if self.autoreset_mode == AutoresetMode.SAME_STEP:
      self._state = self._step(self._state, actions)
    else:
      self._state = self._step(self._state, actions, jnp.asarray(resetting))
    s = self._state
    obs, reward, done, truncated, final_obs, metrics = jax.device_get(
        (s.obs, s.reward, s.done, s.truncated, s.info["final_obs"], s.metrics))
    done, truncated = done > 0, truncated > 0
    obs, reward = np.array(obs, np.float32), np.array(reward, np.float64)
    step_info = {k: np.asarray(v, np.float64) for k, v in metrics.items()}
    step_info["is_success"] = metrics["success"] > 0
    if self.autoreset_mode == AutoresetMode.SAME_STEP:
      infos = _masked(step_info, ~done)
      if done.any():
        infos["final_obs"] = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(done):
          infos["final_obs"][i] = np.array(final_obs[i], np.float32)
        infos["_final_obs"] = done.copy()
        infos["final_info"], infos["_final_info"] = _masked(step_info, done), done.copy()
      return obs, reward, done & ~truncated, truncated, infos
    # NEXT_STEP: an ending step shows the episode's last observation; the env's next step, its reset.
    done, truncated = done & ~resetting, truncated & ~resetting
    obs = np.where(done[:, None], np.asarray(final_obs, np.float32), obs)
    reward[resetting] = 0.0
    self._resetting = done
    return obs, reward, done & ~truncated, truncated, _masked(step_info, ~resetting)

  def _step_or_hold(self, state: mjx_envs.State, actions: jax.Array, resetting: jax.Array) -> mjx_envs.State:
    """NEXT_STEP: every env steps except those in `resetting` ([num_envs] bool), which keep their state:
    the new episode's first, drawn when their episode ended (as SAME_STEP draws it)."""
    stepped = self.batched.step(state, actions)
    hold = lambda new, old: jnp.where(resetting.reshape(resetting.shape + (1,) * (new.ndim - 1)), old, new)
    return jax.tree.map(hold, stepped, state)

  @property
  def state(self) -> mjx_envs.State:
    """The batched `State` (leaves [num_envs, ...]) on the JAX device."""
    return self._state


def _masked(info: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
  """The batched info of the envs in `mask` as Gymnasium's `VectorEnv._add_info` builds it: every key with
  its `_key` mask, zero where the mask is False; no keys at all when no env is in `mask`."""
  if not mask.any():
    return {}
  out = {}
  for key, value in info.items():
    out[key] = np.where(mask, value, np.zeros((), value.dtype))
    out[f"_{key}"] = mask.copy()
  return out


def first_episode_success(venv: GymVectorEnv, act, seed: int = 12345) -> dict[str, float]:
  """Success rate and mean return of `act` (obs [N, D] -> actions [N, A]) over the first episode
  of each of the `num_envs` environments from `reset(seed=seed)` (fresh initial states).

  `success` is the `is_success` of an episode's last step, as `ppo.evaluate` counts it (in
  `infos["final_info"]` under SAME_STEP autoreset, at the top level under NEXT_STEP).
  """
  obs, _ = venv.reset(seed=seed)
  running = np.ones(venv.num_envs, bool)
  success = np.zeros(venv.num_envs, bool)
  episode_return = np.zeros(venv.num_envs)
  while running.any():
    obs, reward, terminated, truncated, infos = venv.step(act(obs))
    episode_return += running * reward
    ended = running & (terminated | truncated)
    last = infos.get("final_info", {}) if venv.autoreset_mode == AutoresetMode.SAME_STEP else infos
    if ended.any():
      success[ended] = last["is_success"][ended]
    running &= ~ended
  return {"success_rate": float(success.mean()), "mean_return": float(episode_return.mean()),
          "episodes": venv.num_envs}
