"""benchmarks/gpu/vision64.sh runs every part on the CPU at a tiny size (slow: minutes of compiles), so that the
GPU call does not fail on a typo: the render rows, both vision tasks' rows, the render share and the
isolation task's row come back in results.tgz."""

import json
import os
import shutil
import subprocess
import sys
import tarfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

TINY = dict(LIMIT="3000", IMAGE="36", ENVS="2", SEEDS="1", MB="1", EVAL="2", BATCH="2", SIZES="12", STEPS="200",
            TRAIN="5", RENDER="900", SHARE_MIN="0", ISO_MIN="0")


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("bash") is None, reason="a bash script")
def test_every_part_runs_at_a_tiny_size_on_the_cpu(tmp_path):
  out, gpu_tmp = tmp_path / "out", tmp_path / "machine_tmp"
  out.mkdir()
  path = os.pathsep.join([os.path.dirname(sys.executable), os.environ.get("PATH", "")])  # python3: this venv's
  env = dict(os.environ, PATH=path, GPU_TMP=str(gpu_tmp), OUT=str(out), **TINY)
  proc = subprocess.run(["bash", "benchmarks/gpu/vision64.sh"], cwd=ROOT, env=env, capture_output=True, text=True,
                        timeout=3000)
  assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
  assert "skipped:" not in proc.stdout and "rc=" not in proc.stdout, proc.stdout[-3000:]
  with tarfile.open(out / "results.tgz") as tgz:
    files = {m.name: m for m in tgz.getmembers()}
    read = lambda name: json.loads(tgz.extractfile(files[name]).read())
    render = read("r/render.json")
    assert {(r["method"], r["channel"]) for r in render["rows"]} >= {("ours", "all"), ("mjx.ray", "depth+id")}
    for task in ("vision_extraction_any", "vision_extraction_grasp", "vision_object_isolation"):
      row = read(f"r/results/{task}.json")
      assert row["task_options"]["image_size"] == [36, 36] and row["network"] == "cnn"
      assert 0.0 <= row["best"]["eval_success_mean"] <= 1.0
    share = read("r/render_share.json")
    assert share["image_shape"] == [36, 36, 5] and share["render_share"] < 1.0
