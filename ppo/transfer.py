"""Curriculum transfer: start a run from the trained policy of an easier task.

The thesis builds its tasks one on another (§3.3: grasp extraction, then extraction with distractors)
and proposes to carry what a task taught into the next one (§6.4, future work). A task whose observation extends an easier
task's (the same first entries, more after them) can start from that task's policy: every layer is
copied, and the first layer's weights from the new entries start at zero, so that the new run begins
by acting exactly as the old policy did and learns to use the new entries from there (the "function-
preserving" widening of Net2Net, Chen et al. 2016). Grasp extraction's observation (robot 32, cube 3,
zone centre 3) is the first 38 entries of every distractor task's (robot 32, target 3, zone centre 3,
then the distractors).

The observation statistics of the shared entries are copied too, with their sample count capped (at one
update's batch, by the trainer) so that the new task's own data soon dominate them; the new entries'
statistics are those of the new run's first observations.
"""

from __future__ import annotations

import jax
import numpy as np

from ppo.config import PPOConfig
from ppo.evaluate import Policy


def check_compatible(source: Policy, observation_size: int, action_size: int, config: PPOConfig) -> None:
  """Raises ValueError naming the mismatch if `source` cannot start a run of `config` of this shape."""
  meta, trained = source.meta, source.config
  if trained.network != "mlp" or config.network != "mlp":
    raise ValueError(f"init_policy: only MLP policies transfer, got network={trained.network!r} -> "
                     f"{config.network!r}")
  if int(meta["action_size"]) != action_size:
    raise ValueError(f"init_policy: action_size {meta['action_size']} != this task's {action_size}")
  if tuple(trained.hidden_sizes) != tuple(config.hidden_sizes) or trained.activation != config.activation:
    raise ValueError(f"init_policy: hidden_sizes/activation {list(trained.hidden_sizes)}/{trained.activation} "
                     f"!= this run's {list(config.hidden_sizes)}/{config.activation}")
  if int(meta["observation_size"]) > observation_size:
    raise ValueError(f"init_policy: its observation ({meta['observation_size']}) is longer than this task's "
                     f"({observation_size}); it must be a prefix of it")


def widen_inputs(source, target):
  """The `source` network's parameters laid into `target`'s shapes: leaves of equal shape copied, the
  first layer's kernel [D_source, H] into rows 0..D_source-1 of a zero [D_target, H] kernel.

  Args:
    source, target: parameter trees of the same structure (one network, unbatched).
  """
  def one(path, s, t):
    s, t = np.asarray(s), np.asarray(t)
    if s.shape == t.shape:
      return s.astype(t.dtype)
    if s.ndim == 2 and s.shape[1:] == t.shape[1:] and s.shape[0] < t.shape[0]:
      widened = np.zeros(t.shape, t.dtype)
      widened[:s.shape[0]] = s
      return widened
    raise ValueError(f"init_policy: parameter {jax.tree_util.keystr(path)} has shape {s.shape}, "
                     f"this run's {t.shape}")

  return jax.tree_util.tree_map_with_path(one, source, target)


def warm_start(params, obs_stats, source: Policy, max_count: float):
  """Every run of a sweep started from `source`.

  Args:
    params: PolicyParams with leaves [R, ...] (R runs), as the trainer's `init` made them.
    obs_stats: RunningStats with leaves [R, D] / [R], including the new run's first observations.
    source: the easier task's policy (checked with `check_compatible` beforehand).
    max_count: cap of the copied statistics' sample count.

  Returns:
    (params, obs_stats) as host arrays of the same shapes.
  """
  runs = np.shape(params.log_std)[0]
  first = jax.tree.map(lambda x: np.asarray(x)[0], params)
  widened = type(params)(
      actor=widen_inputs(source.params.actor, first.actor),
      critic=widen_inputs(source.params.critic, first.critic),
      log_std=widen_inputs(source.params.log_std, first.log_std),
  )
  params = jax.tree.map(lambda x: np.broadcast_to(x, (runs,) + x.shape).copy(), widened)
  mean, var = np.array(obs_stats.mean), np.array(obs_stats.var)
  shared = np.shape(source.obs_stats.mean)[0]
  mean[:, :shared] = np.asarray(source.obs_stats.mean)
  var[:, :shared] = np.asarray(source.obs_stats.var)
  count = np.full(np.shape(obs_stats.count), min(float(source.obs_stats.count), float(max_count)), np.float32)
  return params, type(obs_stats)(mean=mean, var=var, count=count)
