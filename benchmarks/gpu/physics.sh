# Third GPU call (carry .w3; MuJoCo and MuJoCo Warp complete after it): issue #16's table, our side. Env steps/s of
# the full env step beside the task's bare physics, warp at 2048-32768 envs and MJX-JAX at 8192, for 1, 3
# and 6 cubes and object_isolation; then PPO training on warp. About 9 minutes.
source benchmarks/gpu/setup.sh
T=reach_random_cube,remove_from_zone,extraction_distractors_a,object_isolation
timeout 230 python3 benchmarks/env_throughput.py --tasks $T --backends warp --modes env,physics \
  --envs 2048,8192,32768 --repeats 2 --physics-budget 3000000 --no-playground --ref-threads none --json $R/env_warp.json 2>&1 | grep -v "^Module\|^  *Devices\|^     \"" | tail -40
pack
timeout 150 python3 benchmarks/env_throughput.py --tasks extraction_distractors_a,reach_random_cube --backends mjx \
  --modes env,physics --envs 8192 --repeats 2 --physics-budget 3000000 --no-playground --ref-threads none --json $R/env_mjx.json 2>&1 | tail -8
pack
for t in reach_random_cube extraction_distractors_a; do
  timeout 70 python3 benchmarks/ppo_throughput.py --task $t --task-options '{"backend": "warp", "attach": true}' --configs 1 \
    --num-envs 8192 --n-steps 10 --n-epochs 8 --num-minibatches 32 --updates 4 --repeats 2 --json $R/ppo_warp_$t.json 2>&1 | tail -4
  pack
done
