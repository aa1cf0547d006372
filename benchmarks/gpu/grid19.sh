# GPU calls for issue #19 (benchmarks/README.md, "Device calls": Warp is complete from the third call of a
# lease on, MJX-JAX before). The thesis grid (ent {0, 0.005, 0.01} x clip {0.1, 0.2} x 3 seeds, one
# program per task; on MJX-JAX the next task compiles while this one trains) of each task in $TASKS on warp, 256
# envs per run, `attach` on. Formation A starts from grasp_extraction's CPU policy (results/cpu/issue19/
# source, as its CPU rows in docs/results.md); B, random and isolation from scratch, where B learns and from
# that policy does not (docs/tasks.md). MJX-JAX where warp is not staged (the first two calls of a lease).
#   TASKS="extraction_distractors_b" TRAIN=330 LIMIT=585 bash benchmarks/gpu/grid19.sh
# One task per call: on warp curriculum.py compiles the tasks in turn (a compile beside a CUDA graph
# capture broke one), so a second task in the call would not overlap; A's grid took 258 s on an H200.
# MB: minibatches per PPO epoch (default 16); 8 halves the 128-env CPU rows' gradient steps at 256 envs, and
# with 8 two seeds of three of each grasp-area task never found the grasp; MB=8 reproduces those grids.
# STEPS: env steps per run (default 2 M, the thesis's budget).
# EXTRA adds curriculum.py options (isolation: EXTRA="--log-std-init -1", as its CPU rows).
# TOPTS adds task options to the JSON (vision: TOPTS='"image_size": [36, 36]' EXTRA="--network cnn").
# TRAIN counts training only: setup and the first compile took ~150 s on MJX-JAX (slide, H100), and the
# evaluation comes after training, so keep TRAIN <= LIMIT - 200 (TRAIN=170 LIMIT=280 was cut before it).
source benchmarks/gpu/setup.sh
SRC=results/cpu/issue19/source/grasp_extraction_policy.msgpack
TASKS=${TASKS:-extraction_distractors_a extraction_distractors_b}
case " $TASKS " in  # --init-from may name only tasks of --tasks
  *" extraction_distractors_a "*) INIT="{\"extraction_distractors_a\": \"$SRC\"}" ;;
  *) INIT="{}" ;;
esac
grid() {  # backend, seconds left for the whole command
  timeout $2 python3 scripts/curriculum.py --tasks $TASKS --init-from "$INIT" --total-steps ${STEPS:-2000000} \
    --train-seconds ${TRAIN:-190} --time-budget $(( $2 - 25 )) --num-envs ${ENVS:-256} --num-minibatches ${MB:-16} --updates-per-chunk 2 \
    --eval-episodes 256 --task-options "{\"backend\": \"$1\", \"attach\": true${TOPTS:+, $TOPTS}}" --out $RUNS/$1 \
    --results $R/results $EXTRA 2>&1 | grep -v "^Module\|^Warp \|^  *Devices\|^     \"\|iterations limit\|To disable the print" | tail -40
  return ${PIPESTATUS[0]}
}
autopack 30
if python3 -c "import warp" 2>/dev/null; then
  grid warp $(( ${LIMIT:-570} - SECONDS )) || echo "warp grid rc=$?"  # no fallback: its partial rows were never grid rows
else
  echo "no warp: MJX-JAX"; grid mjx $(( ${LIMIT:-570} - SECONDS ))
fi
stop_autopack; pack
save_warpcache  # after the results: a cut call loses the cache, never the grid
