"""The rollout of training and of evaluation: one transition of a batch of envs under a policy, and an
unroll as a `lax.scan` over it (Brax's `acting.actor_step` / `generate_unroll`).

    env_state, carry, outputs = generate_unroll(step, env_state, policy, record, carry, key, length)

`policy(carry, obs, key)` acts; `record(carry, transition)` keeps what the caller needs of each step
(training: observation and return statistics, episode sums and the `Rollout`; evaluation: which
episodes still run and their totals). The carry is what the rollout holds beside the envs' state.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
from flax import struct

import mjx_envs

StepFn = Callable[[mjx_envs.State, jax.Array], mjx_envs.State]
PolicyFn = Callable[[Any, jax.Array, jax.Array], tuple[jax.Array, Any]]
RecordFn = Callable[[Any, "Transition"], tuple[Any, Any]]


@struct.dataclass
class Transition:
  """One step of B envs.

  Attributes:
    obs: [B, D] the observation acted on, as the envs gave it.
    action: [B, A] the action the envs received.
    extras: what the policy returned beside the action (training: the normalised observation, the raw
      Gaussian sample and its log-prob).
    next_state: the envs' state after the step, leaves [B, ...].
  """

  obs: jax.Array
  action: jax.Array
  extras: Any
  next_state: mjx_envs.State


def actor_step(step: StepFn, env_state: mjx_envs.State, policy: PolicyFn, carry: Any,
               key: jax.Array) -> tuple[mjx_envs.State, Transition]:
  """One transition: `policy(carry, obs, key)` -> (action [B, A], extras), then `step(env_state, action)`."""
  action, extras = policy(carry, env_state.obs, key)
  next_state = step(env_state, action)
  return next_state, Transition(env_state.obs, action, extras, next_state)


def generate_unroll(step: StepFn, env_state: mjx_envs.State, policy: PolicyFn, record: RecordFn, carry: Any,
                    key: jax.Array, length: int) -> tuple[mjx_envs.State, Any, Any]:
  """`length` transitions from `env_state` (step t acts with key `split(key, length)[t]`), each given to
  `record(carry, transition) -> (carry, output)`.

  Returns:
    (env_state, carry) after the last step, and the outputs stacked, leaves [T, ...].
  """

  def one(state_and_carry, step_key):
    env_state, carry = state_and_carry
    env_state, transition = actor_step(step, env_state, policy, carry, step_key)
    carry, output = record(carry, transition)
    return (env_state, carry), output

  (env_state, carry), outputs = jax.lax.scan(one, (env_state, carry), jax.random.split(key, length))
  return env_state, carry, outputs
