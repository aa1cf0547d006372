"""What happens in a task's episodes under a policy: reward terms, grasps, flags, value targets, observations.

    python scripts/diagnose.py --task extraction_distractors_a --policy scripted \
        --task-options '{"backend": "native", "attach": true}' --episodes 32
    python scripts/diagnose.py --policy runs/a/extraction_distractors_a --stochastic   # a saved policy

`--policy` is `scripted` (`mjx_envs.scripted.task_policy`), `random` (the untrained PPO policy's actions,
N(0, 1) clipped to [-1, 1]), `zero`, or a saved policy (a `best_policy.msgpack` or a run directory holding
one; deterministic actions, or sampled with `--stochastic`). Prints (and with `--json` writes) one record:

  success / failure / truncated    share of the episodes ending that way
  return                           mean, std of the unscaled episode return
  terms                            each reward term's scaled episode sum (mean over episodes) and its share
                                   of the summed absolute terms
  flags                            each 0/1 metric (grasped, distractor_left, ...): share of episodes where
                                   it ever held, median first step, mean steps held
  value_targets                    discounted returns x reward_scale (what the critic regresses on,
                                   before any normalisation) over every step of every episode, and at t = 0
  observations                     per-dimension raw mean / std over every step; with a saved policy the
                                   share of its normalised entries at the +-10 clip
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

from typing import Annotated

import numpy as np
import tyro

from ppo.config import HParams
from ppo.sweep import TaskOptions


@dataclasses.dataclass(frozen=True)
class DiagnoseConfig:
  policy: str = "scripted"
  """'scripted', 'random', 'zero', or a saved policy (best_policy.msgpack or its run directory)."""
  task: str | None = None
  """Registered task (a saved policy's own task when omitted)."""
  task_options: TaskOptions = dataclasses.field(default_factory=dict)
  """Task config overrides, a JSON object on the command line (a saved policy's own options when omitted)."""
  episodes: int = 32
  """Episodes, run side by side."""
  seed: int = 0
  """Seed of the initial states and of sampled actions."""
  stochastic: bool = False
  """Sample a saved policy's actions from its Gaussian instead of taking its mean."""
  hparams: Annotated[HParams, tyro.conf.OmitArgPrefixes] = HParams(reward_scale=0.01)
  """The PPO run's hyperparameters: its reward_scale and gamma make the value targets."""
  json: pathlib.Path | None = None
  """Also write the record here."""


def rollout(env, act, state, steps: int, step_fn):
  """Steps a batch of episodes to their first end; `act(state, t)` -> [N, A] actions.

  Returns:
    per-step arrays [T, N] of every metric and the reward, `alive` [T, N] (1 up to and including each
    episode's last transition), the done flags and the observations [T, N, D] before each action.
  """
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel

  n = state.obs.shape[0]
  alive, trace = np.ones(n), []
  for t in range(steps):
    obs = np.asarray(state.obs)
    state = step_fn(state, jnp.asarray(act(state, t), jnp.float32))
    record = {k: np.asarray(v) for k, v in state.metrics.items()}
    record.update(reward=np.asarray(state.reward), done=np.asarray(state.done),
                  truncated=np.asarray(state.truncated), alive=alive.copy(), obs=obs)
    trace.append(record)
    alive = alive * (1.0 - record["done"])
    if not alive.any():
      break
  return {k: np.stack([r[k] for r in trace]) for k in trace[0]}


def summarize(trace, scales, reward_scale: float, gamma: float, clip_share=None):
  """The record described in the module docstring, from `rollout`'s trace."""
  alive = trace["alive"]
  last = alive * trace["done"]  # [T, N] the last transition of each episode
  ended = last.sum(0) > 0
  final = lambda k: (last * trace[k]).sum(0)
  record = {
      "episodes": int(alive.shape[1]),
      "success": float(final("success").mean()),
      "failure": float(final("failure").mean()) if "failure" in trace else 0.0,
      "truncated": float(final("truncated").mean()),
      "unfinished": float((~ended).mean()),
      "length_mean": float(alive.sum(0).mean()),
  }
  returns = (alive * trace["reward"]).sum(0)
  record["return"] = {"mean": float(returns.mean()), "std": float(returns.std())}
  sums = {k: s * (alive * trace[k]).sum(0) for k, s in scales.items()}
  total = sum(np.abs(v).mean() for v in sums.values()) or 1.0
  record["terms"] = {k: {"mean": float(v.mean()), "share": float(np.abs(v).mean() / total)}
                     for k, v in sums.items()}
  flags = {}
  for k, v in trace.items():
    if k in scales or k in ("reward", "done", "truncated", "alive", "obs", "success") or v.ndim != 2:
      continue
    held = (alive * v) > 0
    if not np.all(np.isin(v, (0.0, 1.0))):
      flags[k] = {"mean_per_step": float((alive * v).sum() / alive.sum())}
      continue
    ever = held.any(0)
    first = np.argmax(held, 0)
    flags[k] = {"ever": float(ever.mean()),
                "first_step_median": float(np.median(first[ever]) + 1) if ever.any() else None,
                "steps_mean": float(held.sum(0).mean())}
  record["flags"] = flags
  # Discounted returns-to-go of every step within its episode (a time-limit end is not bootstrapped here).
  scaled = reward_scale * alive * trace["reward"]
  to_go = np.zeros_like(scaled)
  running = np.zeros(scaled.shape[1])
  for t in range(scaled.shape[0] - 1, -1, -1):
    running = scaled[t] + gamma * running * (1.0 - trace["done"][t])
    to_go[t] = running
  mask = alive > 0
  record["value_targets"] = {"mean": float(to_go[mask].mean()), "std": float(to_go[mask].std()),
                             "max": float(to_go[mask].max()), "min": float(to_go[mask].min()),
                             "t0_mean": float(to_go[0].mean()), "t0_std": float(to_go[0].std())}
  obs = trace["obs"][mask]
  std = obs.std(0)
  record["observations"] = {"dims": int(obs.shape[-1]), "mean": obs.mean(0).round(4).tolist(),
                            "std": std.round(4).tolist(), "constant_dims": int((std < 1e-6).sum())}
  if clip_share is not None:
    record["observations"]["normalised_clipped_share"] = float(clip_share(obs))
  return record


def saved_policy_action(saved, observation_size: int, action_size: int, stochastic: bool):
  """jit(obs [N, D], key) -> [N, A] env actions of a saved policy on a task whose observation has D
  entries. A policy of an easier task whose observation is a prefix of this one's (`ppo.transfer`)
  acts on the first entries: what the same policy widened by `--init-from` does before training; one
  that could not be widened so (another action size, network or a longer observation) is refused."""
  import jax  # pylint: disable=import-outside-toplevel

  from ppo import normalization, transfer  # pylint: disable=import-outside-toplevel
  from ppo.networks import env_action, sample_action  # pylint: disable=import-outside-toplevel

  size = int(saved.meta["observation_size"])
  if size != observation_size:
    try:
      transfer.check_compatible(saved, observation_size, action_size, saved.config)
    except ValueError as error:
      reason = str(error).removeprefix("init_policy: ")
      raise ValueError(f"--policy: {reason} (a policy of another task acts only where ppo.transfer "
                       "could widen it)") from None

  @jax.jit
  def policy_action(obs, key):
    obs = obs[..., :size]
    norm = normalization.normalize(saved.obs_stats, obs) if saved.normalize_observations else obs
    mean, log_std = saved.networks.policy(saved.params, norm)
    if stochastic:
      mean = sample_action(key, mean, log_std)[0]
    return env_action(mean)

  return policy_action


def main(cfg: DiagnoseConfig) -> dict:
  import mjx_envs  # pylint: disable=import-outside-toplevel

  mjx_envs.configure_cpu()
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel

  import ppo  # pylint: disable=import-outside-toplevel
  from ppo import normalization  # pylint: disable=import-outside-toplevel
  from mjx_envs import scripted  # pylint: disable=import-outside-toplevel

  if cfg.episodes < 1:
    raise ValueError(f"episodes must be >= 1, got {cfg.episodes}")
  builtin = cfg.policy in ("scripted", "random", "zero")
  saved = None
  if not builtin:
    path = pathlib.Path(cfg.policy)
    path = path / "best_policy.msgpack" if path.is_dir() else path
    if not path.exists():
      raise ValueError(f"policy must be 'scripted', 'random', 'zero' or a saved policy; {path} does not exist")
    saved = ppo.load_policy(path)
  task = cfg.task or (saved.meta["task"] if saved else None)
  if task is None:
    raise ValueError("--task is needed unless --policy is a saved policy")
  options = cfg.task_options if cfg.task_options or not saved else saved.meta["task_options"]
  env = mjx_envs.make(task, **options)
  reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
  reset_key, action_key = jax.random.split(jax.random.PRNGKey(cfg.seed))
  state = reset(jax.random.split(reset_key, cfg.episodes))
  rng = np.random.default_rng(cfg.seed)
  clip_share = None

  if cfg.policy == "scripted":
    scripts = [None] * cfg.episodes

    def act(state, t):
      actions = []
      for e in range(cfg.episodes):
        one = jax.tree.map(lambda x, e=e: x[e], state)
        if t == 0 or scripts[e] is None:
          scripts[e] = scripted.task_policy(env)
        actions.append(scripts[e](one))
      return np.stack(actions)
  elif cfg.policy == "random":
    act = lambda state, t: np.clip(rng.normal(size=(cfg.episodes, env.action_size)), -1.0, 1.0)
  elif cfg.policy == "zero":
    act = lambda state, t: np.zeros((cfg.episodes, env.action_size))
  else:
    policy_action = saved_policy_action(saved, env.observation_size, env.action_size, cfg.stochastic)
    act = lambda state, t: np.asarray(policy_action(state.obs, jax.random.fold_in(action_key, t)))
    if saved.normalize_observations:
      size = int(saved.meta["observation_size"])
      clip_share = lambda obs: (np.abs(np.asarray(normalization.normalize(saved.obs_stats, jnp.asarray(obs)[..., :size])))
                                >= normalization.CLIP_OBS - 1e-6).mean()

  trace = rollout(env, act, state, env.episode_length, step)
  record = {"task": task, "task_options": options, "policy": cfg.policy, "stochastic": cfg.stochastic,
            **({"policy_observation_size": int(saved.meta["observation_size"])} if saved else {}),
            **summarize(trace, env.config.reward_scales, cfg.hparams.reward_scale, cfg.hparams.gamma, clip_share)}
  brief = {k: v for k, v in record.items() if k != "observations"}
  brief["observations"] = {k: v for k, v in record["observations"].items() if k not in ("mean", "std")}
  print(json.dumps(brief, indent=1))
  if cfg.json is not None:
    from ppo import checkpoint  # pylint: disable=import-outside-toplevel

    cfg.json.parent.mkdir(parents=True, exist_ok=True)
    checkpoint.write_json(cfg.json, record)
  return record


if __name__ == "__main__":
  main(tyro.cli(DiagnoseConfig))
