"""The chunked sweep driver: its files, resuming a killed run, refusing to clobber or mix runs."""

import dataclasses
import json

import numpy as np
import pytest

import ppo
from event_reader import read_scalars
from ppo import checkpoint, event_log

CFG = ppo.SweepConfig(
    task="point_reach",
    ent_coefs=(0.0, 0.01),
    clip_ranges=(0.2,),
    learning_rates=(1e-3,),
    seeds=2,
    total_steps=4 * 8 * 40,
    updates_per_chunk=2,
    task_options='{"episode_length": 20}',
    ppo=ppo.PPOConfig(num_envs=8, n_steps=40, n_epochs=2, num_minibatches=4),
)


class Killed(Exception):
  pass


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
  """Two chunks straight through."""
  out = tmp_path_factory.mktemp("straight")
  result = ppo.run_sweep(dataclasses.replace(CFG, out=out, eval_episodes=64), progress=False)
  return out, result


def test_outputs(straight):
  out, result = straight
  for name in ("config.json", "metrics.npz", "summary.json", "best_policy.msgpack", "curves.png", "checkpoint.npz"):
    assert (out / name).stat().st_size > 0, name
  with np.load(out / "metrics.npz") as m:
    for key in ("charts/env_steps", "charts/episode_return", "charts/success_rate", "charts/episode_length",
                "losses/policy_loss", "losses/value_loss", "losses/entropy_loss", "losses/approx_kl",
                "losses/clip_fraction", "charts/sps"):
      assert m[key].shape == (2, 2, 4), key
    np.testing.assert_array_equal(m["ent_coef"], [0.0, 0.01])
    np.testing.assert_array_equal(m["seed"], [0, 1])
    np.testing.assert_array_equal(m["charts/env_steps"][0, 0], [320, 640, 960, 1280])
  summary = json.loads((out / "summary.json").read_text())
  assert len(summary) == 4
  assert {"ent_coef", "clip_range", "seed", "final_success_rate", "final_return"} <= set(summary[0])
  assert [(e["ent_coef"], e["seed"]) for e in summary] == [(0.0, 0), (0.0, 1), (0.01, 0), (0.01, 1)]
  config = json.loads((out / "config.json").read_text())
  assert config["schedule"]["num_updates"] == 4 and config["schedule"]["num_chunks"] == 2
  assert result.summary == summary
  for entry in summary:
    assert 0.0 <= entry["eval_success_rate"] <= 1.0 and entry["eval_episodes"] == 64


def assert_events_match_metrics(out):
  """Every run's TensorBoard scalars are the metrics.npz values at `charts/env_steps`."""
  with np.load(out / "metrics.npz") as m:
    metrics = {k: m[k] for k in m.files}
  for c, label in enumerate(metrics["label"]):
    for s, seed in enumerate(metrics["seed"]):
      scalars = read_scalars(event_log.run_dir(out, str(label), int(seed)))
      assert {"charts/success_rate", "charts/episode_return", "losses/approx_kl",
              "losses/explained_variance", "charts/sps"} <= set(scalars)
      steps = metrics["charts/env_steps"][c, s]
      for tag, logged in scalars.items():
        want = metrics[tag][c, s]
        finite = np.isfinite(want)
        assert sorted(logged) == sorted(steps[finite].tolist()), tag
        np.testing.assert_allclose([logged[int(t)] for t in steps[finite]], want[finite], rtol=1e-6,
                                   err_msg=tag)


def test_tensorboard_events_match_metrics(straight):
  out, _ = straight
  assert_events_match_metrics(out)
  assert len(list((out / "tensorboard").iterdir())) == 2  # one directory per configuration


def test_best_policy_evaluates(straight):
  out, result = straight
  policy = ppo.load_policy(out / "best_policy.msgpack")
  best = max(result.summary, key=lambda e: (e["final_success_rate"], e["final_return"]))
  assert policy.meta["seed"] == best["seed"] and policy.meta["ent_coef"] == best["ent_coef"]
  import jax  # noqa: PLC0415

  evaluation = ppo.evaluate(policy.make_env(), policy, jax.random.PRNGKey(0), num_episodes=16)
  assert 0.0 <= evaluation["success_rate"] <= 1.0
  assert 0 < evaluation["mean_length"] <= 20


def test_killed_run_resumes_to_the_same_result(straight, tmp_path):
  out_straight, _ = straight
  cfg = dataclasses.replace(CFG, out=tmp_path)

  def kill_after_first_chunk(chunks_done):
    if chunks_done == 1:
      raise Killed

  with pytest.raises(Killed):
    ppo.run_sweep(cfg, progress=False, on_chunk=kill_after_first_chunk)
  assert not (tmp_path / "summary.json").exists()
  with np.load(tmp_path / "metrics.npz") as m:
    assert m["charts/env_steps"].shape == (2, 2, 2)  # the first chunk is on disk

  with pytest.raises(FileExistsError, match="--resume"):
    ppo.run_sweep(cfg, progress=False)
  with pytest.raises(ValueError, match="ent_coefs"):
    ppo.run_sweep(dataclasses.replace(cfg, resume=True, ent_coefs=(0.0, 0.02)), progress=False)

  chunks_run = []
  ppo.run_sweep(dataclasses.replace(cfg, resume=True), progress=False, on_chunk=chunks_run.append)
  assert chunks_run == [2]  # only the missing chunk ran
  with np.load(tmp_path / "metrics.npz") as resumed, np.load(out_straight / "metrics.npz") as uninterrupted:
    for key in uninterrupted.files:
      if key != "charts/sps" and key != "label":
        np.testing.assert_allclose(resumed[key], uninterrupted[key], atol=1e-6, rtol=0, err_msg=key)
  with np.load(tmp_path / "checkpoint.npz") as resumed, np.load(out_straight / "checkpoint.npz") as uninterrupted:
    for key in uninterrupted.files:
      if key.startswith("state/"):
        np.testing.assert_allclose(resumed[key], uninterrupted[key], atol=1e-6, rtol=0, err_msg=key)
  assert_events_match_metrics(tmp_path)  # the event files of both sessions, purged as TensorBoard does


def test_train_seconds_stops_early_and_resume_completes(straight, tmp_path):
  out_straight, _ = straight
  cfg = dataclasses.replace(CFG, out=tmp_path, train_seconds=1e-9)  # crossed by the first chunk
  result = ppo.run_sweep(cfg, progress=False)
  steps_per_chunk = CFG.updates_per_chunk * CFG.ppo.num_envs * CFG.ppo.n_steps
  assert result.metrics["charts/env_steps"].shape == (2, 2, CFG.updates_per_chunk)
  assert (result.metrics["charts/env_steps"][..., -1] == steps_per_chunk).all()
  assert len(json.loads((tmp_path / "summary.json").read_text())) == 4
  meta, _, _ = checkpoint.load_policy(tmp_path / "best_policy.msgpack")
  assert meta["env_steps"] == steps_per_chunk  # the steps done, not the ones planned

  chunks_run = []
  ppo.run_sweep(dataclasses.replace(cfg, resume=True, train_seconds=0.0), progress=False,
                on_chunk=chunks_run.append)
  assert chunks_run == [2]
  with np.load(tmp_path / "metrics.npz") as resumed, np.load(out_straight / "metrics.npz") as uninterrupted:
    for key in uninterrupted.files:
      if key != "charts/sps" and key != "label":
        np.testing.assert_allclose(resumed[key], uninterrupted[key], atol=1e-6, rtol=0, err_msg=key)


def test_negative_train_seconds_is_rejected(tmp_path):
  with pytest.raises(ValueError, match="train_seconds"):
    ppo.run_sweep(dataclasses.replace(CFG, out=tmp_path, train_seconds=-1.0), progress=False)


def test_sweep_prepared_in_a_thread_while_another_trains_equals_one_compiled_inline(tmp_path):
  """`prepare_sweep` compiles from shapes alone, so a sweep compiled in a background thread while another
  sweep trains (as scripts/curriculum.py pipelines tasks) trains exactly as one compiled inline."""
  import concurrent.futures  # pylint: disable=import-outside-toplevel

  cfg = dataclasses.replace(CFG, eval_episodes=16)
  other = dataclasses.replace(CFG, out=tmp_path / "other", ppo=dataclasses.replace(CFG.ppo, num_envs=4))
  inline = ppo.run_sweep(dataclasses.replace(cfg, out=tmp_path / "inline"), progress=False)
  background = dataclasses.replace(cfg, out=tmp_path / "background")
  with concurrent.futures.ThreadPoolExecutor(1) as pool:
    job = pool.submit(ppo.prepare_sweep, background)
    ppo.run_sweep(other, progress=False)
    prepared = job.result()
  assert prepared.compile_seconds > 0
  with pytest.raises(ValueError, match="another sweep"):
    ppo.run_sweep(dataclasses.replace(other, out=tmp_path / "x"), progress=False, prepared=prepared)
  result = ppo.run_sweep(background, progress=False, prepared=prepared)
  for key, value in inline.metrics.items():
    if key != "charts/sps":
      np.testing.assert_array_equal(result.metrics[key], value, err_msg=key)
  assert [e["eval_success_rate"] for e in result.summary] == [e["eval_success_rate"] for e in inline.summary]
  assert [e["eval_return"] for e in result.summary] == [e["eval_return"] for e in inline.summary]
