# GPU call for issue #38, vision at the thesis's 64 x 64 on one GPU in at most LIMIT seconds (default 560). Parts in
# this order, each only where the time left allows (PARTS picks them, default "render train share isolation"):
#   render    benchmarks/render_throughput.py: images/s at batch 8192 and 1024, 64 and 128 px, depth / rgb /
#             segmentation / all three, ours beside MuJoCo Warp's batch renderer and mjx.ray; RENDER s (default
#             75), its rows written as they come, so a cut run keeps what it measured
#   train     vision_extraction_any then vision_extraction_grasp at 64 x 64 with the CNN: the 36 x 36 GPU grid's
#             best configuration (ent 0.005, clip 0.2) x 3 seeds in one program, 256 envs per run, 16 minibatches,
#             `attach` on (as that grid), up to STEPS env steps per run (default 1 M) or TRAIN s of training per
#             task (default 100), then deterministic success on 256 fresh episodes per run; rows and curves
#   share     benchmarks/render_share.py: the share of a training step spent rendering, the training's program
#             (3 runs x 256 envs, n_steps 50) timed with and without the image; needs SHARE_MIN s (default 150)
#   isolation vision_object_isolation (rgb + depth), the same settings with --log-std-init -1 (as object_isolation's
#             rows), whatever time is left; needs ISO_MIN s (default 200)
# On warp where it is staged, else MJX-JAX. Run: bash benchmarks/gpu/vision64.sh (e.g. PARTS="train" TRAIN=150).
# IMAGE, ENVS, SEEDS, MB, EVAL, BATCH and SIZES shrink it for a check on the CPU (tests/benchmarks/test_vision64.py).
source benchmarks/gpu/setup.sh
LIMIT=${LIMIT:-560}; PARTS=${PARTS:-render train share isolation}; IMAGE=${IMAGE:-64}; ENVS=${ENVS:-256}
B=mjx; python3 -c "import warp" 2>/dev/null && B=warp
left() { echo $(( LIMIT - SECONDS )); }
want() { case " $PARTS " in *" $1 "*) [ $(left) -ge $2 ] || { echo "$1 skipped: $(left) s left"; false; } ;; *) false ;; esac; }
quiet() { grep -v "^Module\|^Warp \|^  *Devices\|^     \"\|iterations limit\|To disable the print\|Kernel cache\|^  *\"c\(pu\|uda\)"; }
OPTS="\"backend\": \"$B\", \"attach\": true, \"image_size\": [$IMAGE, $IMAGE]"
train() {  # tasks, seconds of training per task, seconds for the whole command, extra curriculum.py options
  timeout $3 python3 scripts/curriculum.py --tasks $1 --network cnn --ent-coefs 0.005 --clip-ranges 0.2 \
    --seeds ${SEEDS:-3} --total-steps ${STEPS:-1000000} --train-seconds $2 --time-budget $(( $3 - 20 )) \
    --num-envs $ENVS --num-minibatches ${MB:-16} --updates-per-chunk 2 --eval-episodes ${EVAL:-256} \
    --task-options "{$OPTS}" --out $RUNS/$B --results $R/results $4 2>&1 | quiet | tail -30
  return ${PIPESTATUS[0]}
}
echo "vision64: backend $B, parts: $PARTS, limit $LIMIT s"
autopack 30
if want render 60; then
  timeout ${RENDER:-75} python3 benchmarks/render_throughput.py --batch ${BATCH:-8192,1024} --sizes ${SIZES:-64,128} \
    --methods ours,warp,mjx.ray --channels depth,rgb,segmentation,all --json $R/render.json 2>&1 | quiet | tail -60
fi
if want train 200; then
  train "vision_extraction_any vision_extraction_grasp" ${TRAIN:-100} $(( $(left) - 10 )) || echo "train rc=$?"
fi
if want share ${SHARE_MIN:-150}; then
  timeout $(( $(left) - 10 )) python3 benchmarks/render_share.py --task-options "{$OPTS}" --runs ${SEEDS:-3} \
    --num-envs $ENVS --n-steps 50 --num-minibatches ${MB:-16} --json $R/render_share.json 2>&1 | quiet | tail -6
fi
if want isolation ${ISO_MIN:-200}; then
  train vision_object_isolation $(( $(left) - 120 )) $(( $(left) - 10 )) "--log-std-init -1" || echo "isolation rc=$?"
fi
stop_autopack; pack
save_warpcache
echo "vision64 done at $SECONDS s"
