# Third or fourth GPU call (after .w3, which also holds Playground and the mesh-free Menagerie Panda): our warp env step beside
# Playground's PandaPickCube on MJX-JAX and MuJoCo Warp in the same process (pg_ratio), 8192 and 32768
# envs (about 3.5 minutes); then, with GRID_TASKS set, the thesis grid of those tasks on warp (issue #19).
source benchmarks/gpu/setup.sh
timeout 200 python3 benchmarks/env_throughput.py --tasks reach_random_cube,extraction_distractors_a --backends warp \
  --modes env --envs 8192,32768 --repeats 2 --physics-budget 4000000 --playground-impls jax,warp \
  --playground-envs 8192,32768 --ref-threads none --json $R/env_playground.json 2>&1 | grep -v "^Module" | tail -16
pack
[ -n "$GRID_TASKS" ] && timeout ${GRID_LIMIT:-330} python3 scripts/curriculum.py --tasks ${GRID_TASKS:-extraction_distractors_a extraction_distractors_b} \
  --total-steps ${GRID_STEPS:-2000000} --train-seconds ${GRID_TRAIN:-110} --num-envs 256 --updates-per-chunk 2 \
  --eval-episodes 256 --task-options '{"backend": "warp", "attach": true}' --out $RUNS --results $R/results 2>&1 | tail -12
pack
