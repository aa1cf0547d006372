# Issue #37's PPO at scale (a call after the third of a lease: Warp staged): one PPO run at 8192, 16384,
# 32768 and 65536 envs on warp (learning included: 10-step rollouts, 4 epochs of 8 minibatches, 2 updates a
# timed chunk, best of 2), each beside the same env's bare physics in the same process (vs_physics = PPO env
# steps/s over bare-physics env steps/s), compile apart, memory per env (XLA's memory analysis of the
# chunk, and the device's peak). One task a call, one process per env count (an out-of-memory at 65536
# leaves the smaller rows):
#   TASK=reach_random_cube bash benchmarks/gpu/scale.sh          # 1 cube, ~5 min
#   TASK=extraction_distractors_a bash benchmarks/gpu/scale.sh   # 6 cubes, ~7 min
source benchmarks/gpu/setup.sh
TASK=${TASK:-reach_random_cube}
for n in ${ENVS:-8192 16384 32768 65536}; do
  left=$(( ${LIMIT:-580} - SECONDS )); [ $left -gt 30 ] || { echo "scale.sh: no time left for $n envs"; break; }
  timeout $left python3 benchmarks/ppo_throughput.py --task $TASK \
    --task-options "{\"backend\": \"${BACKEND:-warp}\", \"attach\": true}" --configs 1 --envs $n \
    --n-steps ${NSTEPS:-10} --n-epochs ${EPOCHS:-4} --num-minibatches ${MB:-8} --updates 2 --repeats 2 \
    --physics --json $R/scale_${TASK}_$n.json 2>&1 | grep -v "^Module\|^Warp \|^  *Devices\|^     \"" | tail -4
  echo "$TASK $n envs rc=${PIPESTATUS[0]} at ${SECONDS} s"
  pack
done
pack
save_warpcache
