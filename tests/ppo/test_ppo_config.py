"""Bad configurations are a clear ValueError naming the field, raised before anything compiles."""

import dataclasses
import math

import jax
import numpy as np
import pytest

import mjx_envs
import ppo
from ppo.train import schedule


@pytest.fixture()
def env():
  return mjx_envs.make("point_reach")


def _no_compile(monkeypatch):
  def fail(*args, **kwargs):
    raise AssertionError("compiled before validating")

  monkeypatch.setattr(jax, "jit", fail)


def test_minibatches_that_do_not_divide_the_batch(env, monkeypatch):
  _no_compile(monkeypatch)
  with pytest.raises(ValueError, match=r"num_minibatches=7 does not divide .* 4 \* 250 = 1000"):
    ppo.make_train(env, ppo.PPOConfig(num_envs=4, num_minibatches=7), total_steps=1000)


@pytest.mark.parametrize(
    "field, value",
    [("num_envs", 0), ("n_epochs", 0), ("num_minibatches", 0), ("n_steps", 0), ("hidden_sizes", ()),
     ("activation", "gelu")],
)
def test_bad_static_fields(env, field, value):
  with pytest.raises(ValueError, match=field):
    ppo.make_train(env, dataclasses.replace(ppo.PPOConfig(num_envs=4, num_minibatches=4), **{field: value}))


def test_empty_grid(tmp_path, monkeypatch):
  _no_compile(monkeypatch)
  with pytest.raises(ValueError, match="ent_coefs is empty"):
    ppo.run_sweep(ppo.SweepConfig(ent_coefs=(), out=tmp_path / "x"), progress=False)
  assert not (tmp_path / "x").exists()
  with pytest.raises(ValueError, match="grid is empty"):
    ppo.stack_hparams([])


@pytest.mark.parametrize(
    "overrides, field",
    [({"clip_ranges": (0.2, -0.1)}, "clip_range"), ({"learning_rates": (0.0,)}, "learning_rate"),
     ({"ent_coefs": (-0.01,)}, "ent_coef"), ({"hparams": ppo.HParams(gamma=1.5)}, "gamma"),
     ({"hparams": ppo.HParams(gae_lambda=-0.1)}, "gae_lambda"),
     ({"hparams": ppo.HParams(clip_range_vf=-1.0)}, "clip_range_vf"),
     ({"hparams": ppo.HParams(max_grad_norm=0.0)}, "max_grad_norm"),
     ({"seeds": 0}, "seeds"), ({"task_options": [1]}, "task_options"),
     ({"task_options": '{"episode_length": 20}'}, "task_options")],
)
def test_bad_swept_values(tmp_path, monkeypatch, overrides, field):
  _no_compile(monkeypatch)
  with pytest.raises(ValueError, match=rf"^{field} must be"):
    ppo.run_sweep(ppo.SweepConfig(out=tmp_path / "x", **overrides), progress=False)
  assert not (tmp_path / "x").exists()


def test_task_options_are_a_mapping_and_json_only_on_the_command_line():
  import tyro

  cfg = tyro.cli(ppo.SweepConfig, args=["--task-options", '{"episode_length": 20, "success_radius": 0.2}'])
  assert cfg.task_options == {"episode_length": 20, "success_radius": 0.2}
  assert tyro.cli(ppo.SweepConfig, args=[]).task_options == {}
  with pytest.raises(ValueError, match="task options must be a JSON object"):
    mjx_envs.options.from_json("[1]")
  with pytest.raises(ValueError, match="task options is not valid JSON"):
    mjx_envs.options.from_json("{episode_length: 20}")
  # The run's identity keeps the JSON text it held when task_options was a string, so those runs resume.
  record = ppo.sweep.run_identity(ppo.SweepConfig(task_options={"episode_length": 20}), {"episode_length": 20})
  assert record["sweep"]["task_options"] == '{"episode_length": 20}'
  assert record["task_config"]["episode_length"] == 20


def test_sweep_hyperparameters_come_from_one_hparams():
  """The grid is `hparams` with the swept values replaced; a swept field left None is hparams' value."""
  cfg = ppo.SweepConfig(ent_coefs=(0.0, 0.01), hparams=ppo.HParams(clip_range=0.1, gamma=0.9, reward_scale=0.01))
  grid = ppo.build_grid(cfg)
  assert grid.configs == [{"ent_coef": 0.0, "clip_range": 0.1, "learning_rate": 3e-4},
                          {"ent_coef": 0.01, "clip_range": 0.1, "learning_rate": 3e-4}]
  np.testing.assert_allclose(grid.hparams.gamma, [0.9, 0.9])
  np.testing.assert_allclose(grid.hparams.reward_scale, [0.01, 0.01])
  assert grid.labels == ["ent_coef=0", "ent_coef=0.01"]
  with pytest.raises(ValueError, match=r"ent_coef=0.01 and ent_coefs=\(0.0, 0.02\) are both given"):
    ppo.build_grid(ppo.SweepConfig(ent_coefs=(0.0, 0.02), hparams=ppo.HParams(ent_coef=0.01)))


def test_identity_record_keeps_its_layout():
  """Nesting HParams leaves the identity record (and so the hash of runs checkpointed before) as it was:
  the swept values resolved, the other hyperparameters flat, clip_range_vf None for no clipping."""
  cfg = ppo.SweepConfig(ent_coefs=(0.0, 0.01), hparams=ppo.HParams(reward_scale=0.01))
  sweep = ppo.sweep.run_identity(cfg, {})["sweep"]
  want = {"task": "point_reach", "ent_coefs": [0.0, 0.01], "clip_ranges": [0.2], "learning_rates": [3e-4],
          "seeds": 1, "first_seed": 0, "total_steps": 2_000_000, "updates_per_chunk": 5, "eval_episodes": 0,
          "task_options": "{}", "init_policy": None, "gamma": 0.99, "gae_lambda": 0.95, "vf_coef": 0.5,
          "max_grad_norm": 0.5, "clip_range_vf": None, "log_std_init": 0.0, "reward_scale": 0.01}
  assert {k: v for k, v in sweep.items() if k != "ppo"} == want
  assert sweep["ppo"]["num_envs"] == 256


def test_validate_hparams_accepts_defaults_and_rejects_nan():
  ppo.validate_hparams(ppo.HParams())
  with pytest.raises(ValueError, match="ent_coef"):
    ppo.validate_hparams(ppo.HParams(ent_coef=math.nan))


def test_schedule_covers_total_steps_with_equal_chunks():
  assert schedule(1000, 100, None) == (10, 1)
  assert schedule(1001, 100, 4) == (4, 3)  # 11 updates needed -> 3 chunks of 4
  assert schedule(9700, 100, 10) == (10, 10)  # 97 needed -> 10 chunks of 10
  per_chunk, chunks = schedule(9700, 100, 30)  # 97 needed -> 4 chunks of 25
  assert (per_chunk, chunks) == (25, 4) and per_chunk * chunks >= 97
  with pytest.raises(ValueError, match="total_steps"):
    schedule(0, 100, None)
  with pytest.raises(ValueError, match="updates_per_chunk"):
    schedule(100, 100, 0)


def test_total_steps_rounded_up_says_so(env):
  """A total_steps that is no whole number of chunks was rounded up without a word (issue 17, item 11)."""
  config = ppo.PPOConfig(num_envs=8, n_steps=40, num_minibatches=4)
  with pytest.warns(UserWarning, match=r"total_steps=100 is rounded up to 320 env steps per run"):
    trainer = ppo.make_train(env, config, total_steps=100)
  assert trainer.total_steps == 320
  with pytest.warns(UserWarning, match=r"total_steps=1000 is rounded up to 1280 .* 2 chunk\(s\) of 2 update"):
    ppo.make_train(env, config, total_steps=1000, updates_per_chunk=2)
  import warnings  # pylint: disable=import-outside-toplevel

  with warnings.catch_warnings():
    warnings.simplefilter("error")
    assert ppo.make_train(env, config, total_steps=960, updates_per_chunk=3).total_steps == 960
