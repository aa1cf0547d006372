"""scripts/clear_clutter.py: a run killed at random moments (SIGKILL) and resumed each time ends as
the uninterrupted run on the same machine does; a resume of another run's folder, a folder held by
another process and a damaged file are refused with the field, folder or file named; edge cases of
its settings and of its summary."""

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from atomicio import CorruptFileError
from atomicio import lock
from clutter import experiment as ex

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCRIPT = os.path.join(ROOT, "scripts", "clear_clutter.py")
HARNESS = os.path.join(ROOT, "tests", "scripts", "kill_resume.py")
# 20 steps in all (both learners, two repetitions): 10 kills take about 15 of them
ARGS = ["--steps", "5", "--repetitions", "2"]
CFG = ex.Config(steps=5, repetitions=2)
KILLS = 10


def _env(cache):
  # one compile cache for every run of the module: a resumed run loads what the first compiled
  return dict(os.environ, PYTHONPATH=ROOT, CLUTTER_RL_COMPILE_CACHE=str(cache),
              JAX_COMPILATION_CACHE_DIR=str(cache), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
  """An uninterrupted run of ARGS, and the median wall time of one of its steps."""
  root = tmp_path_factory.mktemp("clutter")
  proc = subprocess.Popen([sys.executable, SCRIPT, *ARGS, "--out", str(root / "ref")],
                          env=_env(root / "cache"), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True)
  stamps = [time.monotonic() for line in proc.stdout if " t " in line]  # a line per step saved
  assert proc.wait(timeout=900) == 0, proc.stderr.read()[-2000:]
  return root, float(np.median(np.diff(stamps)))


def _files(folder):
  """Every array of the run's .npz files and the run's JSON files, by name."""
  out = {}
  for name in sorted(os.listdir(folder)):
    path = os.path.join(folder, name)
    if name.endswith(".npz"):
      with np.load(path) as f:
        out.update({f"{name}/{k}": f[k] for k in f.files})
    elif name.endswith(".json"):
      with open(path) as f:
        out[name] = json.load(f)
  return out


def _timing_free(summary):
  return {k: {k2: v2 for k2, v2 in v.items() if k2 not in ("mean_decision_s", "mean_learn_s")}
          if isinstance(v, dict) else v for k, v in summary.items()}


def assert_same_run(a, b):
  """The two folders hold the same run: every array (logs, states, agents) and the summary equal,
  but for the timings of the process."""
  fa, fb = _files(a), _files(b)
  assert sorted(fa) == sorted(fb)
  for name, value in fa.items():
    if name.split("/")[-1] in ex.TIMING_KEYS:
      continue
    if name == "summary.json":
      assert _timing_free(value) == _timing_free(fb[name])
    elif name.endswith(".json"):
      assert value == fb[name], name
    else:
      np.testing.assert_array_equal(value, fb[name], err_msg=name)


def test_run_killed_at_random_moments_ends_as_the_uninterrupted_run(reference, rng):
  """Issue 35 item 2: KILLS kills (SIGKILL, a random delay after a saved step), each resumed with
  --resume; the end holds the same logs, world states, agents and summary as the uninterrupted
  run. Failed before the executor saved the state of before its last physics step (the resumed
  step's depth image was rendered from body poses one physics step later than the uninterrupted
  run's, so its ARI and then its actions came out otherwise)."""
  root, step_s = reference
  out = root / f"killed_{rng.integers(1 << 30)}"
  proc = subprocess.run([sys.executable, HARNESS, str(out), str(rng.integers(1 << 30)), str(KILLS),
                         str(step_s), "--", *ARGS], env=_env(root / "cache"), capture_output=True,
                        text=True, timeout=1800)
  assert proc.returncode == 0, proc.stderr[-3000:]
  report = json.loads(proc.stdout.splitlines()[-1])
  assert len(report["delays"]) == KILLS and report["exit_status"] == 0, (report, proc.stderr[-3000:])
  assert_same_run(root / "ref", out)
  with np.load(out / "model_0.npz") as f:  # every process's first step compiled, and says so
    assert f["cold"][0] and f["cold"].sum() >= 2


@pytest.mark.slow
def test_a_kill_between_the_world_and_the_agent_write_resumes_the_step(reference, tmp_path,
                                                                        monkeypatch, rng):
  """The one moment when the two files of a repetition disagree (the world's file holds one step
  more than the agent's): the resume cuts that step and runs it again, and the repetition ends as
  the uninterrupted one."""
  root, _ = reference
  learner, rep = str(rng.choice(list(CFG.learners))), int(rng.integers(CFG.repetitions))
  step = int(rng.integers(CFG.steps))
  write, calls = ex.write_npz, []

  def write_then_die(path, arrays):
    write(path, arrays)
    calls.append(path)
    if len(calls) == step + 1:
      raise KeyboardInterrupt  # after the world's write of `step`, before the agent's
  monkeypatch.setattr(ex, "write_npz", write_then_die)
  with pytest.raises(KeyboardInterrupt):
    ex.run_repetition(learner, rep, CFG, str(tmp_path))
  monkeypatch.setattr(ex, "write_npz", write)
  with np.load(tmp_path / f"{learner}_{rep}.npz") as f:
    assert len(f["reward"]) == step + 1  # the world's file is the step ahead
  agent = tmp_path / f"{learner}_{rep}.agent.npz"
  if step:
    with np.load(agent) as f:
      assert json.loads(str(f["meta"]))["t"] == step
  else:  # the agent's first save comes after the first step
    assert not agent.exists()
  ex.run_repetition(learner, rep, CFG, str(tmp_path))
  ref = _files(root / "ref")
  for name, value in _files(tmp_path).items():
    if name.split("/")[-1] not in ex.TIMING_KEYS:
      np.testing.assert_array_equal(value, ref[name], err_msg=name)


def _copy(reference, tmp_path):
  out = tmp_path / "run"
  shutil.copytree(reference[0] / "ref", out)
  return out


@pytest.mark.parametrize("field, value", [("scene", "corridor"), ("scene", "pile"),
                                          ("steps", 6), ("repetitions", 3),
                                          ("learners", ("model",)), ("gamma", 0.6),
                                          ("cv_rule", "one_se"), ("pile_objects", 5),
                                          ("cv_target", "optimal"), ("retune_every", 0),
                                          ("eps", (0.1, 0.02)), ("depth_noise", False),
                                          ("reset_jitter", (0.0, 0.0)),
                                          ("abandon_blocked", False)])
def test_resume_with_another_setting_is_refused_naming_it(reference, tmp_path, field, value):
  """Issue 35 item 3: a resume with another value of any setting is refused before anything runs,
  naming the setting and both values (paper -> corridor continued silently; paper -> pile raised
  a bare TypeError from mj_setState). The run's config.json records every setting and its summary
  the scene."""
  out = _copy(reference, tmp_path)
  with open(out / "config.json") as f:
    assert json.load(f) == ex.config_record(CFG)
  with open(out / "summary.json") as f:
    assert json.load(f)["scene"] == CFG.scene
  before = _files(out)
  other = dataclasses.replace(CFG, **{field: value})
  old, new = ex.config_record(CFG)[field], ex.config_record(other)[field]
  with pytest.raises(ValueError, match=re.escape(f"{field} = {old!r}, not {new!r}")):
    ex.run(other, str(out), resume=True)
  after = _files(out)
  assert sorted(after) == sorted(before)  # nothing written


def test_a_setting_the_record_lacks_counts_as_its_default(reference, tmp_path):
  """A config.json written before a setting existed: the setting's default is what that run used."""
  out = _copy(reference, tmp_path)
  with open(out / "config.json") as f:
    record = json.load(f)
  del record["pile_objects"]
  with open(out / "config.json", "w") as f:
    json.dump(record, f)
  with pytest.raises(ValueError, match=r"pile_objects = 4, not 7"):
    ex.run(dataclasses.replace(CFG, pile_objects=7), str(out), resume=True)
  summary = ex.run(CFG, str(out), resume=True)  # all done: the summary again
  assert summary["scene"] == "paper" and summary["model"]["repetitions"] == 2


def test_a_record_without_issue_36s_settings_was_run_in_the_world_before_it(reference, tmp_path):
  """A config.json written before the sensor noise, the jittered reset, the abandoned grasp and
  the paper's target were settings: that run had none of them (`experiment.BEFORE_36`), and a
  resume with today's defaults is refused naming each."""
  out = _copy(reference, tmp_path)
  with open(out / "config.json") as f:
    record = json.load(f)
  for name in ex.BEFORE_36:
    del record[name]
  with open(out / "config.json", "w") as f:
    json.dump(record, f)
  with pytest.raises(ValueError) as e:
    ex.run(CFG, str(out), resume=True)
  before = ex.config_record(ex.Config(**ex.BEFORE_36))
  for name in ex.BEFORE_36:
    assert f"{name} = {before[name]!r}, not {ex.config_record(CFG)[name]!r}" in str(e.value)


def test_a_run_without_its_settings_is_refused(reference, tmp_path):
  out = _copy(reference, tmp_path)
  os.unlink(out / "config.json")
  with pytest.raises(ValueError, match=r"holds a run but no config.json"):
    ex.run(CFG, str(out), resume=True)


def test_a_folder_held_by_another_process_is_refused_naming_it(tmp_path):
  """Issue 35 item 4: one process per folder; the refusal names the folder and the holder. A held
  folder is refused within one process too, and is free again once its holder is gone."""
  out = tmp_path / "run"
  out.mkdir()
  holder = subprocess.Popen(
      [sys.executable, "-c", "import sys, time; from atomicio import lock; lock.hold(sys.argv[1]); "
       "print('held', flush=True); time.sleep(600)", str(out)],
      env=dict(os.environ, PYTHONPATH=ROOT), stdout=subprocess.PIPE, text=True)
  try:
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(lock.FolderInUseError, match=rf"{out} is in use by another process \(pid {holder.pid} "):
      ex.run(ex.Config(steps=1, repetitions=1), str(out))
    with pytest.raises(lock.FolderInUseError, match=str(out)):
      ex.run_repetition("model", 0, ex.Config(steps=1, repetitions=1), str(out))
  finally:
    holder.kill()
    holder.wait()
  assert os.listdir(out) == [lock.LOCK_NAME]  # nothing of a run written
  with lock.hold(out):
    with pytest.raises(lock.FolderInUseError):
      ex.run(ex.Config(steps=1, repetitions=1), str(out))
  lock.hold(out).release()


def _truncate(path, rng):
  data = path.read_bytes()
  path.write_bytes(data[: int(rng.integers(1, len(data)))])


def _garble(path, rng):
  data = bytearray(path.read_bytes())
  at = int(rng.integers(len(data) // 4, 3 * len(data) // 4))  # within an array's bytes
  data[at] ^= 0xFF
  path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", [_truncate, _garble])
@pytest.mark.parametrize("kind", ["world", "agent"])
def test_a_damaged_file_is_refused_naming_it_and_what_to_do(reference, tmp_path, rng, damage, kind):
  """Issue 35 item 5: a truncated or garbled world or agent file of a repetition is an error naming
  the file and the remedy (delete that repetition's two files), not a bare BadZipFile."""
  out = _copy(reference, tmp_path)
  learner, rep = str(rng.choice(list(CFG.learners))), int(rng.integers(CFG.repetitions))
  name = f"{learner}_{rep}{'.agent' if kind == 'agent' else ''}.npz"
  damage(out / name, rng)
  with pytest.raises(CorruptFileError) as e:
    ex.run(CFG, str(out), resume=True)
  message = str(e.value)
  assert message.startswith(str(out / name)), message
  assert f"Delete {out / f'{learner}_{rep}.npz'} and {out / f'{learner}_{rep}.agent.npz'}" in message


@pytest.mark.slow
def test_deleting_a_damaged_repetition_reruns_it_as_before(reference, tmp_path, rng):
  """The remedy that the error gives: the repetition's two files deleted, --resume runs it again
  from its start, to the same end."""
  out = _copy(reference, tmp_path)
  learner, rep = str(rng.choice(list(CFG.learners))), int(rng.integers(CFG.repetitions))
  _truncate(out / f"{learner}_{rep}.npz", rng)
  with pytest.raises(CorruptFileError):
    ex.run(CFG, str(out), resume=True)
  for suffix in (".npz", ".agent.npz"):
    os.unlink(out / f"{learner}_{rep}{suffix}")
  ex.run(CFG, str(out), resume=True)
  assert_same_run(reference[0] / "ref", out)


@pytest.mark.slow
def test_one_step_run_writes_its_summary(tmp_path):
  env = dict(os.environ, PYTHONPATH=ROOT)
  proc = subprocess.run([sys.executable, SCRIPT, "--steps", "1", "--repetitions", "1",
                         "--learners", "model", "--out", str(tmp_path)], env=env,
                        capture_output=True, text=True, timeout=600)
  assert proc.returncode == 0, proc.stderr[-2000:]
  with open(tmp_path / "summary.json") as f:
    summary = json.load(f)
  assert summary["model"]["mean_decision_s"] is None
  assert len(summary["model"]["total_reward"]) == 1


@pytest.mark.parametrize("flags, field", [(["--steps", "0"], "steps"),
                                          (["--repetitions", "0"], "repetitions"),
                                          (["--learners", "cover_tree"], "learners"),
                                          (["--gamma", "1.0"], "gamma"),
                                          (["--cv-rule", "1se"], "cv_rule"),
                                          (["--cv-target", "bellman"], "cv_target"),
                                          (["--retune-every", "-1"], "retune_every"),
                                          (["--eps", "0.1", "-0.2"], "eps"),
                                          (["--reset-jitter", "0.005", "-1"], "reset_jitter")])
def test_bad_settings_are_refused_naming_the_field(tmp_path, flags, field):
  proc = subprocess.run([sys.executable, SCRIPT, *flags, "--out", str(tmp_path / "out")],
                        env=dict(os.environ, PYTHONPATH=ROOT), capture_output=True, text=True,
                        timeout=300)
  assert proc.returncode != 0
  assert f"{field} must" in proc.stderr, proc.stderr[-2000:]
  assert not (tmp_path / "out").exists() or not os.listdir(tmp_path / "out")
