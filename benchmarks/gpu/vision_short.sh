# A fourth GPU call where the lease allows (warp staged by the calls before): issue #21's GPU numbers,
# images/s at batch 1024 (64 and 128 px) beside mjx.ray and one MJX step, and PPO env steps/s with the CNN
# at 64 x 64 on warp. About 5 minutes.
source benchmarks/gpu/setup.sh
timeout 150 python3 benchmarks/render_throughput.py --json $R/render.json --methods ours,ours-poses-given,mjx.ray,mjx-step 2>&1 | tail -12
pack
timeout 140 python3 benchmarks/ppo_throughput.py --task vision_extraction_any --network cnn --task-options '{"backend": "warp"}' \
  --configs 1 --num-envs 1024 --n-steps 10 --n-epochs 4 --num-minibatches 8 --updates 2 --repeats 2 --json $R/ppo_cnn.json 2>&1 | tail -4
pack
