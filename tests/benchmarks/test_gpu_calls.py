"""benchmarks/gpu/: what one device call leaves behind must not break the next call of the lease.

The device machine keeps /tmp between the calls of a lease. A run folder that holds a run refuses a
second one (ppo.run_dir), so two calls that trained the same task into one fixed folder failed at the
second call's start (seen on an H200: the second object_isolation grid of a lease).
"""

import glob
import os
import shutil
import subprocess
import tarfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GPU = os.path.join(ROOT, "benchmarks", "gpu")


def _device_call(workdir, gpu_tmp, out, script, timeout=120, **env):
  """`script` after setup.sh, as a device call runs it (/tmp at `gpu_tmp`, $OUT at `out`, `env` added);
  its stdout lines."""
  script = f"source benchmarks/gpu/setup.sh >/dev/null 2>&1; {script}"
  env = dict(os.environ, GPU_TMP=str(gpu_tmp), OUT=str(out), **env)
  proc = subprocess.run(["bash", "-c", script], cwd=workdir, env=env, capture_output=True, text=True,
                        timeout=timeout, check=True)
  return proc.stdout.strip().splitlines()


def _call(workdir, gpu_tmp, out, task):
  """One device call, as far as setup.sh goes: stage (nothing here), then a run under $RUNS."""
  script = f"mkdir -p $RUNS/{task}; echo '{{}}' > $RUNS/{task}/config.json; " \
           f"echo x > $RUNS/{task}/checkpoint.msgpack; pack; echo $RUNS"
  return _device_call(workdir, gpu_tmp, out, script)[-1]


@pytest.mark.skipif(shutil.which("bash") is None, reason="the device calls are bash scripts")
def test_each_call_runs_in_its_own_folder_and_packs_only_its_runs(tmp_path):
  work = tmp_path / "tree"
  (work / "benchmarks" / "gpu").mkdir(parents=True)
  shutil.copy(os.path.join(GPU, "setup.sh"), work / "benchmarks" / "gpu")
  gpu_tmp = tmp_path / "machine_tmp"
  outs = [tmp_path / "out1", tmp_path / "out2"]
  for out in outs:
    out.mkdir()
  runs = [_call(work, gpu_tmp, outs[0], "object_isolation"), _call(work, gpu_tmp, outs[1], "object_isolation")]
  assert runs[0] != runs[1] and all(r.startswith(str(gpu_tmp / "runs")) for r in runs)
  for out in outs:  # each call's results hold its own run's small files, never a checkpoint
    with tarfile.open(out / "results.tgz") as tgz:
      inner = tgz.extractfile("r/runs.tar")
      with tarfile.open(fileobj=inner) as tar:
        assert sorted(tar.getnames()) == ["./object_isolation/config.json"]


def test_no_device_script_trains_into_a_fixed_folder():
  for path in glob.glob(os.path.join(GPU, "*.sh")):
    text = open(path, encoding="utf-8").read()
    assert "--out /tmp/" not in text, f"{os.path.basename(path)}: --out must be under this call's $RUNS"


def _kernel_cache_call(workdir, gpu_tmp, out, then=""):
  """One device call's setup.sh, then `then`; returns the WARP_CACHE_PATH it exported."""
  return _device_call(workdir, gpu_tmp, out, f"echo cache=$WARP_CACHE_PATH; {then}")[0]


@pytest.mark.skipif(shutil.which("bash") is None or shutil.which("xz") is None, reason="bash and xz")
def test_the_trees_warp_kernel_cache_is_unpacked_whole_or_not_at_all_and_brought_back(tmp_path):
  blob = os.urandom(4096)  # a kernel module's file, of fresh content
  module = f"wp_mod_{os.urandom(4).hex()}"
  (tmp_path / "built" / "warpcache" / "1.20.1" / module).mkdir(parents=True)
  (tmp_path / "built" / "warpcache" / "1.20.1" / module / "kernel.sm90.cubin").write_bytes(blob)
  archive = tmp_path / "warpcache.tar.xz"
  subprocess.run(["tar", "cJf", str(archive), "-C", str(tmp_path / "built"), "warpcache"], check=True)
  whole = archive.read_bytes()
  for case, payload in (("whole", whole), ("cut", whole[: len(whole) // 2])):
    work = tmp_path / case / "tree"
    (work / "benchmarks" / "gpu").mkdir(parents=True)
    shutil.copy(os.path.join(GPU, "setup.sh"), work / "benchmarks" / "gpu")
    (work / "benchmarks" / "gpu" / "warpcache.tar.xz").write_bytes(payload)  # travels with the tree
    gpu_tmp, out = tmp_path / case / "machine_tmp", tmp_path / case / "out"
    out.mkdir()
    cache = gpu_tmp / "warpcache"
    assert _kernel_cache_call(work, gpu_tmp, out, then="save_warpcache") == f"cache={cache}"
    assert [p.name for p in gpu_tmp.iterdir() if p.name.startswith("warpcache.")] == []  # no temp left
    if case == "whole":
      assert (cache / "1.20.1" / module / "kernel.sm90.cubin").read_bytes() == blob
      with tarfile.open(out / "warpcache.tar.xz") as tar:  # what save_warpcache brings back
        assert tar.extractfile(f"warpcache/1.20.1/{module}/kernel.sm90.cubin").read() == blob
      (cache / "built_here").write_text("x")  # a later call keeps what this machine built since
      _kernel_cache_call(work, gpu_tmp, out)
      assert (cache / "built_here").exists()
    else:  # a cut archive leaves no cache (Warp builds its kernels) and nothing to bring back
      assert not cache.exists() and not (out / "warpcache.tar.xz").exists()


@pytest.mark.skipif(not os.path.exists(os.path.join(GPU, "warpcache.tar.xz")), reason="no kernel cache shipped")
def test_the_shipped_warp_kernel_cache_is_a_whole_archive_of_one_cache_folder():
  with tarfile.open(os.path.join(GPU, "warpcache.tar.xz")) as tar:  # reads to the end: a cut one raises
    names = tar.getnames()
  assert names and all(n == "warpcache" or n.startswith("warpcache/") for n in names)
  assert any(n.endswith(".cubin") for n in names)


def _results(out):
  """{name: bytes} of the files under r/ in a call's results.tgz."""
  with tarfile.open(out / "results.tgz") as tgz:
    return {m.name: tgz.extractfile(m).read() for m in tgz.getmembers() if m.isfile()}


# The python3 of a device call is the image's; here the venv's, so that the scripts' CPU-runnable parts run.
VENV_PATH = os.pathsep.join([os.path.join(ROOT, ".venv", "bin"), os.environ.get("PATH", "")])


@pytest.mark.skipif(shutil.which("bash") is None, reason="the device calls are bash scripts")
def test_speedrun_call_runs_each_task_twice_and_brings_back_summaries_and_policies(tmp_path):
  import json  # pylint: disable=import-outside-toplevel

  out = tmp_path / "out"
  out.mkdir()
  # the native backend, tiny: one chunk a launch (CAP = 8 envs x 4 steps x 2 updates), the target not reached
  lines = _device_call(ROOT, tmp_path / "machine_tmp", out, "bash benchmarks/gpu/speedrun.sh", timeout=1500,
                       PATH=VENV_PATH, TASKS="reach_random_cube", BACKEND="native", ENVS="8", NSTEPS="4",
                       EPOCHS="1", MB="2", CAP="64", TRAIN="0", LIMIT="1400")
  assert any("reach_random_cube first rc=0" in l for l in lines), lines
  assert any("reach_random_cube warm rc=0" in l for l in lines), lines
  files = _results(out)
  for launch in ("first", "warm"):
    record = json.loads(files[f"r/speedrun/reach_random_cube_{launch}/speedrun.json"])
    assert record["env_steps"] == 64 and not record["reached"] and record["num_envs"] == 8
    assert record["compile_cache"] and record["compile_cache"].startswith(str(tmp_path / "machine_tmp"))
    assert files[f"r/speedrun/reach_random_cube_{launch}/best_policy.msgpack"]


@pytest.mark.skipif(shutil.which("bash") is None, reason="the device calls are bash scripts")
def test_scale_call_brings_back_ppo_beside_bare_physics_rows(tmp_path):
  import json  # pylint: disable=import-outside-toplevel

  out = tmp_path / "out"
  out.mkdir()
  lines = _device_call(ROOT, tmp_path / "machine_tmp", out, "bash benchmarks/gpu/scale.sh", timeout=1500,
                       PATH=VENV_PATH, TASK="reach_random_cube", BACKEND="native", ENVS="8", NSTEPS="4",
                       EPOCHS="1", MB="2", LIMIT="1400", CLUTTER_RL_COMPILE_CACHE="off")
  assert any("reach_random_cube 8 envs rc=0" in l for l in lines), lines
  row, = json.loads(_results(out)["r/scale_reach_random_cube_8.json"])["rows"]
  assert row["num_envs"] == 8 and row["n_steps"] == 4 and row["n_epochs"] == 1 and row["num_minibatches"] == 2
  assert row["vs_physics"] == pytest.approx(row["steps_per_s"] / row["physics_env_steps_per_s"])
  assert row["physics_steps_per_s"] == pytest.approx(10 * row["physics_env_steps_per_s"])  # 10 substeps
  assert row["chunk_bytes_per_env"] > 0
