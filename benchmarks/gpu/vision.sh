# Device call for issue #7: both vision tasks trained (pipelined compile), then rendering throughput at
# batch 1024, 64 and 128 px. About 9 minutes. Run: bash benchmarks/gpu/vision.sh (carry .whl).
source benchmarks/gpu/setup.sh
timeout 430 python3 scripts/curriculum.py --tasks vision_extraction_any vision_extraction_grasp --network cnn \
  --seeds 1 --ent-coefs 0 --clip-ranges 0.2 --total-steps 5000000 --train-seconds 120 --num-envs 512 \
  --num-minibatches 8 --n-epochs 4 --updates-per-chunk 5 --eval-episodes 200 --out $RUNS --results $R/results 2>&1 | grep -v warp
pack
timeout 140 python3 benchmarks/render_throughput.py --json $R/render.json --methods ours,ours-poses-given,mjx.ray,mjx-step,mj_multiRay 2>&1 | grep -v warp | tail -20
pack
