# Device call for issue #6: the thesis grid (ent {0, 0.005, 0.01} x clip {0.1, 0.2} x 3 seeds) of each task in
# $TASKS, one after another with the next task compiling while the current one trains. Run:
#   TASKS="grasp_extraction slide_cube_to_target" TRAIN=150 LIMIT=560 bash benchmarks/gpu/curriculum_grid.sh
source benchmarks/gpu/setup.sh
timeout ${LIMIT:-280} python3 scripts/curriculum.py --tasks ${TASKS:-grasp_extraction} \
  --total-steps 1000000 --train-seconds ${TRAIN:-150} --num-envs 128 --updates-per-chunk 2 --eval-episodes 256 \
  --task-options '{"attach": true}' --out $RUNS --results $R/results 2>&1 | grep -v warp
pack
