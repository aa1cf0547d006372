# The second call cut to about 6 minutes, for a lease with little time left (carry .w3 after stage.sh twice):
# warp env step beside bare physics for 1 and 6 cubes and object_isolation, MJX-JAX's env step of the
# 6-cube scene, and PPO training on warp of a 6-cube task.
source benchmarks/gpu/setup.sh
timeout 125 python3 benchmarks/env_throughput.py --tasks reach_random_cube,extraction_distractors_a,object_isolation --backends warp \
  --modes env,physics --envs 8192,32768 --repeats 2 --physics-budget 2000000 --no-playground --ref-threads none --json $R/env_warp.json 2>&1 | grep -v "^Module\|^  *Devices\|^     \"" | tail -24
pack
timeout 85 python3 benchmarks/env_throughput.py --tasks extraction_distractors_a --backends mjx --modes env \
  --envs 8192 --repeats 2 --physics-budget 3000000 --no-playground --ref-threads none --json $R/env_mjx.json 2>&1 | tail -4
pack
timeout 75 python3 benchmarks/ppo_throughput.py --task extraction_distractors_a --task-options '{"backend": "warp", "attach": true}' --configs 1 \
  --num-envs 8192 --n-steps 10 --n-epochs 8 --num-minibatches 32 --updates 4 --repeats 2 --json $R/ppo_warp.json 2>&1 | tail -4
pack
