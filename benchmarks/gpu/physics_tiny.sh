# The second call cut to about 3 minutes, for a lease nearly spent (carry .w3 after stage.sh twice): warp's env
# step beside its bare physics for 1 and 6 cubes at 8192 envs, and MJX-JAX's env step of the 6-cube scene.
source benchmarks/gpu/setup.sh
timeout 100 python3 benchmarks/env_throughput.py --tasks extraction_distractors_a,reach_random_cube --backends warp \
  --modes env,physics --envs 8192 --repeats 2 --physics-budget 2000000 --no-playground --ref-threads none --json $R/env_warp.json 2>&1 | grep -v "^Module\|^  *Devices\|^     \"" | tail -12
pack
timeout 70 python3 benchmarks/env_throughput.py --tasks extraction_distractors_a --backends mjx --modes env \
  --envs 8192 --repeats 2 --physics-budget 2000000 --no-playground --ref-threads none --json $R/env_mjx.json 2>&1 | tail -4
pack
