"""The chunked sweep driver: its files, resuming a killed run, refusing to clobber or mix runs."""

import dataclasses
import errno
import json
import os
import pathlib
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest

import ppo
from event_reader import read_scalars
from ppo import checkpoint, event_log, run_dir

ROOT = pathlib.Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))

CFG = ppo.SweepConfig(
    task="point_reach",
    ent_coefs=(0.0, 0.01),
    clip_ranges=(0.2,),
    learning_rates=(1e-3,),
    seeds=2,
    total_steps=4 * 8 * 40,
    updates_per_chunk=2,
    task_options={"episode_length": 20},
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
  with zipfile.ZipFile(out / "metrics.npz") as z:  # the finished run's, as results keep it: deflated
    assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_DEFLATED}
  with zipfile.ZipFile(out / "checkpoint.npz") as z:  # rewritten each chunk: stored
    assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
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


def _no_program(monkeypatch):
  """Building or compiling the sweep's programs fails the test: what is checked must come first."""
  from ppo import sweep  # pylint: disable=import-outside-toplevel

  def fail(*args, **kwargs):
    raise AssertionError("built the programs before checking the output folder")

  monkeypatch.setattr(sweep, "_program", fail)


def test_resume_of_another_runs_checkpoint_is_refused(straight, tmp_path):
  """Issue 17, item 1: sweep B (other entropy coefficients) wrote config.json while sweep A's checkpoint was
  in the folder; B's --resume compared only with config.json, and reported A's returns under B's labels.
  The checkpoint holds its run's identity record: a resume of other settings, or of a checkpoint further
  along than the run, is refused."""
  out_straight, _ = straight
  out = tmp_path / "x"
  shutil.copytree(out_straight, out)  # run A, finished (with eval_episodes=64)
  a = dataclasses.replace(CFG, out=out, eval_episodes=64, resume=True)
  b = dataclasses.replace(a, ent_coefs=(0.0, 0.02), total_steps=2 * CFG.total_steps)
  record = json.loads((out / "config.json").read_text())
  record["sweep"].update(ent_coefs=list(b.ent_coefs), total_steps=b.total_steps)  # what B's start wrote
  (out / "config.json").write_text(json.dumps(record))
  with pytest.raises(ValueError, match=r"another run.*sweep\.ent_coefs: \[0\.0, 0\.01\] there, \[0\.0, 0\.02\] "
                                       r"here.*sweep\.total_steps: 1280 there, 2560 here"):
    ppo.run_sweep(b, progress=False)
  with pytest.raises(ValueError, match=r"task_config\.episode_length: 20 there, 21 here"):
    ppo.run_sweep(dataclasses.replace(a, task_options={"episode_length": 21}), progress=False)
  assert json.loads((out / "summary.json").read_text()) == json.loads((out_straight / "summary.json").read_text())

  # A checkpoint of this very run's record, but more chunks done than the run has.
  header = checkpoint.read_header(out / "checkpoint.npz")
  with np.load(out / "checkpoint.npz") as data:
    arrays = {k: data[k] for k in data.files}
  arrays["chunks_done"] = np.asarray(header.chunks_done + 1)
  checkpoint.write_npz(out / "checkpoint.npz", arrays)
  with pytest.raises(ValueError, match=r"further along \(3 chunks done\) than this run has chunks \(2\)"):
    ppo.run_sweep(a, progress=False)


def test_a_folder_held_by_another_process_is_refused_before_compiling(tmp_path, monkeypatch):
  """Issue 17, items 1 and 8: a second process on the same --out is refused at once (the lock is taken
  before anything compiles), naming the holder; the lock dies with its process."""
  out = tmp_path / "x"
  cfg = dataclasses.replace(CFG, out=out)
  holder = subprocess.Popen(
      [sys.executable, "-c", "import sys, time; sys.path.insert(0, '.'); from ppo import run_dir; "
       "run_dir.claim(__import__('pathlib').Path(sys.argv[1]), False, {}, 1); print('held', flush=True); "
       "time.sleep(600)", str(out)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE, text=True)
  try:
    assert holder.stdout.readline().strip() == "held"
    _no_program(monkeypatch)
    with pytest.raises(run_dir.OutputInUseError, match=rf"in use by another process \(pid {holder.pid} on"):
      ppo.run_sweep(cfg, progress=False)
    assert not (out / "config.json").exists()
  finally:
    holder.kill()
    holder.wait()
  run_dir.claim(out, False, {}, 1).release()  # free again once the holder is gone (kill -9 included)
  claimed = run_dir.claim(out, False, {}, 1)
  with pytest.raises(run_dir.OutputInUseError):  # within one process, too
    run_dir.claim(out, False, {}, 1)
  claimed.release()


def test_output_folder_checks_come_before_compiling(straight, tmp_path, monkeypatch):
  """Issue 17, item 8: a forgotten --resume, a file, an unwritable folder cost the whole compile first."""
  out_straight, _ = straight
  _no_program(monkeypatch)
  with pytest.raises(FileExistsError, match="--resume"):
    ppo.run_sweep(dataclasses.replace(CFG, out=out_straight), progress=False)
  a_file = tmp_path / "a_file"
  a_file.write_text("not a folder")
  with pytest.raises(NotADirectoryError, match="is a file"):
    ppo.run_sweep(dataclasses.replace(CFG, out=a_file), progress=False)
  read_only = tmp_path / "read_only"
  read_only.mkdir()
  read_only.chmod(0o555)
  if os.geteuid() == 0:  # root writes anywhere: refuse the lock file as a read-only folder would
    real_open = os.open

    def refuse(path, *args, **kwargs):
      if str(path).startswith(str(read_only)):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))
      return real_open(path, *args, **kwargs)

    monkeypatch.setattr(os, "open", refuse)
  with pytest.raises(PermissionError, match=r"cannot be written \(Permission denied\)"):
    ppo.run_sweep(dataclasses.replace(CFG, out=read_only / "run"), progress=False)
  with pytest.raises(PermissionError, match=r"cannot be written"):
    ppo.run_sweep(dataclasses.replace(CFG, out=read_only), progress=False)


KILL_AFTER_CHUNK = r"""
import dataclasses, os, pathlib, sys
import mjx_envs
mjx_envs.configure_cpu()
sys.path.insert(0, "tests/ppo")
import ppo
from test_ppo_sweep import CFG
cfg = dataclasses.replace(CFG, out=pathlib.Path(sys.argv[1]), updates_per_chunk=1)
def kill(chunks_done):
  if chunks_done == 2:
    os._exit(9)  # as kill -9: no finally, no atexit, no buffer flushed
ppo.run_sweep(cfg, progress=False, on_chunk=kill)
"""


def test_tensorboard_events_survive_a_kill_and_equal_an_uninterrupted_run_after_resume(straight, tmp_path):
  """Issue 17, item 2: after a kill, 14-19 of 20 points per series were left, for good (tensorboardX's queue
  was not flushed, the checkpoint was written before the events, a resume logged only what followed it).
  Killed after 2 of 4 chunks: the events hold at least the checkpoint's points; resumed: exactly the
  points of the uninterrupted run."""
  out_straight, _ = straight
  out = tmp_path / "killed"
  killed = subprocess.run([sys.executable, "-c", KILL_AFTER_CHUNK, str(out)], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=600)
  assert killed.returncode == 9, killed.stderr[-3000:]
  with np.load(out / "checkpoint.npz") as data:
    assert int(data["chunks_done"]) == 2
    saved = {k[len("metrics/"):]: data[k] for k in data.files if k.startswith("metrics/")}
  for c, label in enumerate(["ent_coef=0", "ent_coef=0.01"]):
    for s, seed in enumerate([0, 1]):
      scalars = read_scalars(event_log.run_dir(out, label, seed))
      for tag, values in saved.items():
        if tag != "charts/env_steps":
          steps = saved["charts/env_steps"][c, s][np.isfinite(values[c, s])]
          assert set(steps.tolist()) <= set(scalars.get(tag, {})), (label, seed, tag)

  ppo.run_sweep(dataclasses.replace(CFG, out=out, updates_per_chunk=1, resume=True), progress=False)
  assert_events_match_metrics(out)
  with np.load(out / "metrics.npz") as m:
    steps = m["charts/env_steps"]
  np.testing.assert_array_equal(steps[0, 0], [320, 640, 960, 1280])
  for c, label in enumerate(["ent_coef=0", "ent_coef=0.01"]):
    for seed in (0, 1):
      resumed = read_scalars(event_log.run_dir(out, label, seed))
      uninterrupted = read_scalars(event_log.run_dir(out_straight, label, seed))
      assert sorted(resumed) == sorted(uninterrupted)
      for tag, values in uninterrupted.items():
        assert sorted(resumed[tag]) == sorted(values), tag  # the same points, none lost, none doubled
        if tag != "charts/sps":
          np.testing.assert_allclose([resumed[tag][t] for t in sorted(values)], [values[t] for t in sorted(values)],
                                     rtol=1e-5, atol=1e-6, err_msg=tag)


def _damaged_copies(path: pathlib.Path, tmp_path: pathlib.Path, rng) -> dict[str, pathlib.Path]:
  """Copies of `path` damaged as files are: truncated at a random point, noise, and for an .npz bytes
  flipped inside its largest array and an object array saved with pickling; for msgpack, bytes appended."""
  data = path.read_bytes()
  copies = {"truncated": data[:int(rng.integers(1, len(data) - 1))], "noise": rng.bytes(len(data))}
  if path.suffix == ".npz":
    with zipfile.ZipFile(path) as z:
      member = max(z.infolist(), key=lambda i: i.compress_size)
    start = member.header_offset + 30 + len(member.filename.encode()) + len(member.extra)
    flipped = bytearray(data)
    for i in rng.integers(start, start + member.compress_size, 4):
      flipped[i] ^= 0xFF
    copies["flipped"] = bytes(flipped)
  else:
    copies["appended"] = data + rng.bytes(16)
  out = {}
  for name, content in copies.items():
    out[name] = tmp_path / f"{name}_{path.name}"
    out[name].write_bytes(content)
  if path.suffix == ".npz":
    out["pickled"] = tmp_path / f"pickled_{path.name}"
    with open(out["pickled"], "wb") as f:
      np.savez(f, chunks_done=np.array([{"a": 1}], dtype=object), **{"state/00000": np.zeros(3)})
  return out


def _assert_clear(error: Exception, path: pathlib.Path, advice: str) -> None:
  message = str(error)
  assert str(path) in message and advice in message, message
  assert "allow_pickle" not in message  # numpy's hint to unpickle is wrong for our files


def test_damaged_files_are_named_with_what_to_do(straight, tmp_path, monkeypatch):
  """Issue 17, item 7: a BadZipFile without the path, numpy's allow_pickle hint, msgpack's ExtraData."""
  out_straight, _ = straight
  rng = np.random.default_rng()
  _no_program(monkeypatch)  # a damaged checkpoint is found before anything compiles
  for kind, path in _damaged_copies(out_straight / "checkpoint.npz", tmp_path, rng).items():
    out = tmp_path / f"run_{kind}"
    shutil.copytree(out_straight, out)
    shutil.copy(path, out / "checkpoint.npz")
    with pytest.raises(checkpoint.CorruptFileError) as e:
      ppo.run_sweep(dataclasses.replace(CFG, out=out, eval_episodes=64, resume=True), progress=False)
    _assert_clear(e.value, out / "checkpoint.npz", "delete it")
  for kind, path in _damaged_copies(out_straight / "metrics.npz", tmp_path, rng).items():
    with pytest.raises(checkpoint.CorruptFileError) as e:
      checkpoint.load_metrics(path)
    _assert_clear(e.value, path, "--resume")
  for kind, path in _damaged_copies(out_straight / "best_policy.msgpack", tmp_path, rng).items():
    with pytest.raises(checkpoint.CorruptFileError) as e:
      ppo.load_policy(path)
    _assert_clear(e.value, path, "--resume")
  assert checkpoint.load_metrics(out_straight / "metrics.npz")["charts/env_steps"].shape == (2, 2, 4)
