# Issue #37's speedrun table (a call after the third of a lease: Warp staged): scripts/speedrun.py on warp,
# one run per task until its deterministic success on 256 fresh episodes reaches the target (0.95; 0.60 for
# object_isolation), each task launched twice: "first" with an empty JAX compile cache (the tracked Warp
# kernel cache unpacked, as a user's machine has it after setup), then "warm" with the cache the first
# filled. Summaries (speedrun.json) and final policies (best_policy.msgpack) come back in results.tgz.
#   TASKS="reach_random_cube grasp_random_cube" bash benchmarks/gpu/speedrun.sh               # ~5 min
#   TASKS="grasp_extraction" bash benchmarks/gpu/speedrun.sh                                 # ~5 min
#   TASKS="extraction_distractors_b" bash benchmarks/gpu/speedrun.sh                         # ~8 min
#   TASKS="object_isolation" bash benchmarks/gpu/speedrun.sh                                 # ~9 min
# Settings for wall-clock (ENVS, NSTEPS, EPOCHS, MB override them): 4096 envs x 32 steps = 131 k samples an
# update, 16 minibatches of 8 k, 5 epochs (the thesis grids' 256 envs x 5 episodes and 10 epochs spend
# most of a GPU's time in the learner for few envs; many envs and short rollouts keep the physics busy,
# as ManiSkill's 4096-env PPO speedrun does); reward_scale 0.01 and the tasks' options as the curriculum.
# Each run is capped by env steps (CAP) and by TRAIN seconds of training, so a task that does not reach
# its target still ends inside the call (CAP, TRAIN override the table's). CHECK: chunks (of 2 updates)
# between checks, 2 by default: a check is one episode of 256 envs, on a GPU about as long as a chunk of
# 4096 (both bound by the step's latency), so checking every chunk would double the time.
# BACKEND: warp (mjx where Warp is not staged).
source benchmarks/gpu/setup.sh
TASKS=${TASKS:-reach_random_cube grasp_random_cube}
export CLUTTER_RL_COMPILE_CACHE=$(mktemp -d $G/jaxcache.XXXX)  # empty: the first launch compiles
settings() {  # task -> "target cap train extra flags"
  case $1 in
    reach_random_cube) echo "0.95 4000000 60" ;;
    grasp_random_cube) echo "0.95 10000000 100" ;;
    grasp_extraction) echo "0.95 10000000 120" ;;
    extraction_distractors_b) echo "0.95 20000000 200" ;;
    object_isolation) echo "0.60 40000000 230 --log-std-init -1" ;;
    *) echo "speedrun.sh: no settings for task $1" >&2; return 1 ;;
  esac
}
for task in $TASKS; do
  s=$(settings $task) || continue
  set -- $s; target=$1 cap=${CAP:-$2} train=${TRAIN:-$3}; shift 3
  for launch in first warm; do
    out=$RUNS/speedrun/${task}_$launch
    left=$(( ${LIMIT:-580} - SECONDS )); [ $left -gt 30 ] || { echo "speedrun.sh: no time left for $task $launch"; break 2; }
    timeout $left python3 scripts/speedrun.py --task $task \
      --task-options "{\"backend\": \"${BACKEND:-warp}\", \"attach\": true}" --target-success $target \
      --total-steps $cap --train-seconds $train --num-envs ${ENVS:-4096} --n-steps ${NSTEPS:-32} \
      --n-epochs ${EPOCHS:-5} --num-minibatches ${MB:-16} --updates-per-chunk 2 --check-every ${CHECK:-2} \
      --reward-scale 0.01 --eval-episodes 256 --out $out "$@" 2>&1 \
      | grep -v "^Module\|^Warp \|^  *Devices\|^     \"\|iterations limit\|To disable the print" | tail -6
    echo "$task $launch rc=${PIPESTATUS[0]} at ${SECONDS} s"
    mkdir -p $R/speedrun/${task}_$launch
    cp $out/speedrun.json $out/best_policy.msgpack $out/config.json $R/speedrun/${task}_$launch/ 2>/dev/null
    pack
  done
done
du -sh $CLUTTER_RL_COMPILE_CACHE; ls $CLUTTER_RL_COMPILE_CACHE | sed 's/-[0-9a-f]*-cache$//' | sort | uniq -c
pack
save_warpcache
