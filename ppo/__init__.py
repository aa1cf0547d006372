"""PPO (thesis §2.5, Stable-Baselines3 defaults) as pure JAX functions; sweeps in one compiled program.

    trainer = ppo.make_train(env, ppo.PPOConfig(num_envs=64), total_steps=1_000_000)
    state, metrics = jax.jit(trainer.train)(jax.random.PRNGKey(0), ppo.HParams(ent_coef=0.01))

    ppo.run_sweep(ppo.SweepConfig(task="point_reach", ent_coefs=(0.0, 0.01), seeds=4, out=...))
"""

from ppo.config import HParams, PPOConfig, stack_hparams, validate_config, validate_hparams
from ppo.evaluate import Policy, evaluate, evaluate_grid
from ppo.evaluate import load as load_policy
from ppo.evaluate import save as save_policy
from ppo.losses import gae, ppo_loss
from ppo.networks import Networks, PolicyParams, make_networks
from ppo.normalization import RunningStats
from ppo.sweep import (
    Grid, PreparedSweep, SweepConfig, SweepResult, TaskOptions, build_grid, prepare_sweep, run_keys, run_sweep,
    summarize,
)
from ppo.train import Rollout, Trainer, TrainState, make_train

__all__ = [
    "Grid",
    "HParams",
    "Networks",
    "PPOConfig",
    "Policy",
    "PolicyParams",
    "PreparedSweep",
    "Rollout",
    "RunningStats",
    "SweepConfig",
    "SweepResult",
    "TaskOptions",
    "TrainState",
    "Trainer",
    "build_grid",
    "evaluate",
    "evaluate_grid",
    "gae",
    "load_policy",
    "make_networks",
    "make_train",
    "ppo_loss",
    "prepare_sweep",
    "run_keys",
    "run_sweep",
    "save_policy",
    "stack_hparams",
    "summarize",
    "validate_config",
    "validate_hparams",
]
