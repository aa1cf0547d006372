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


def _device_call(workdir, gpu_tmp, out, script):
  """`script` after setup.sh, as a device call runs it (/tmp at `gpu_tmp`, $OUT at `out`); its stdout lines."""
  script = f"source benchmarks/gpu/setup.sh >/dev/null 2>&1; {script}"
  env = dict(os.environ, GPU_TMP=str(gpu_tmp), OUT=str(out))
  proc = subprocess.run(["bash", "-c", script], cwd=workdir, env=env, capture_output=True, text=True,
                        timeout=120, check=True)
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
